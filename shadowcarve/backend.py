"""The one place that picks the Dr.Jit/Mitsuba variant.

Dr.Jit 1.5 needs LLVM >= 17 for its CPU backend: with Debian's default LLVM 15
it aborts the whole process on ``dr.maximum`` ("Cannot select: fmaximum"). So
before Dr.Jit first touches LLVM we look for a suitable ``libLLVM`` and point
``DRJIT_LIBLLVM_PATH`` at it. A path the user already set is honoured as is.
"""

from __future__ import annotations

import glob
import os
import re
from dataclasses import dataclass
from pathlib import Path

from .errors import BackendError

#: Oldest LLVM major version that works with Dr.Jit 1.5.
MIN_LLVM_MAJOR = 17

#: Where Debian, Ubuntu, Fedora and Homebrew put versioned LLVM libraries.
DEFAULT_SEARCH_GLOBS = (
    "/usr/lib/x86_64-linux-gnu/libLLVM.so.*",
    "/usr/lib/x86_64-linux-gnu/libLLVM-*.so*",
    "/usr/lib/aarch64-linux-gnu/libLLVM.so.*",
    "/usr/lib/aarch64-linux-gnu/libLLVM-*.so*",
    "/usr/lib/llvm-*/lib/libLLVM.so*",
    "/usr/lib/llvm-*/lib/libLLVM-*.so*",
    "/usr/lib64/libLLVM.so.*",
    "/usr/lib64/libLLVM-*.so*",
    "/opt/homebrew/opt/llvm/lib/libLLVM.dylib",
    "/usr/local/opt/llvm/lib/libLLVM.dylib",
)

LLVM_FIX = "apt-get install libllvm19 (or set DRJIT_LIBLLVM_PATH to a libLLVM >= 17)"

VARIANTS = {"cpu": "llvm_ad_rgb", "cuda": "cuda_ad_rgb"}

_VERSION_PATTERNS = (
    re.compile(r"libLLVM\.so\.(\d+)"),  # Debian: libLLVM.so.19.1
    re.compile(r"libLLVM-(\d+)"),  # libLLVM-19.so, libLLVM-19.1.7.so
    re.compile(r"llvm-(\d+)/"),  # /usr/lib/llvm-19/lib/libLLVM.so
)


def llvm_major_version(path: str) -> int | None:
    """Major LLVM version encoded in a library path, or ``None`` if unknown."""
    for pattern in _VERSION_PATTERNS:
        match = pattern.search(path)
        if match:
            return int(match.group(1))
    return None


def find_libllvm(search_globs: tuple[str, ...] = DEFAULT_SEARCH_GLOBS) -> str | None:
    """Newest libLLVM with major version >= :data:`MIN_LLVM_MAJOR`.

    Parameters
    ----------
    search_globs
        Glob patterns to search, in order of preference for equal versions.

    Returns
    -------
    str or None
        Path of the newest suitable library, ``None`` if there is none.
    """
    found: list[tuple[int, int, str]] = []
    for order, pattern in enumerate(search_globs):
        for path in sorted(glob.glob(pattern)):
            major = llvm_major_version(path)
            if major is not None and major >= MIN_LLVM_MAJOR and Path(path).is_file():
                found.append((major, -order, path))
    if not found:
        return None
    return max(found)[2]


def resolve_libllvm(environ: dict[str, str] | None = None,
                    search_globs: tuple[str, ...] = DEFAULT_SEARCH_GLOBS) -> str:
    """The libLLVM path Dr.Jit should load.

    ``DRJIT_LIBLLVM_PATH`` wins when set (it must exist); otherwise the newest
    suitable library from :func:`find_libllvm`.

    Raises
    ------
    BackendError
        With a one-line message naming the fix when nothing suitable exists.
    """
    environ = os.environ if environ is None else environ
    user_path = environ.get("DRJIT_LIBLLVM_PATH")
    if user_path:
        if not Path(user_path).is_file():
            raise BackendError(f"DRJIT_LIBLLVM_PATH={user_path} does not exist; fix: {LLVM_FIX}")
        major = llvm_major_version(user_path)
        if major is not None and major < MIN_LLVM_MAJOR:
            raise BackendError(f"DRJIT_LIBLLVM_PATH points at LLVM {major}, Dr.Jit 1.5 needs "
                               f">= {MIN_LLVM_MAJOR}; fix: {LLVM_FIX}")
        return user_path
    path = find_libllvm(search_globs)
    if path is None:
        raise BackendError(f"no libLLVM >= {MIN_LLVM_MAJOR} found for Dr.Jit's CPU backend; "
                           f"fix: {LLVM_FIX}")
    return path


@dataclass(frozen=True)
class BackendInfo:
    """What :func:`init` selected."""

    variant: str
    """Mitsuba variant name, e.g. ``llvm_ad_rgb``."""
    device: str
    """``cpu`` or ``cuda``."""
    libllvm: str | None
    """The libLLVM in use (``None`` for CUDA)."""


def init(device: str = "cpu") -> BackendInfo:
    """Select the Mitsuba variant for ``device`` and make sure it works.

    Parameters
    ----------
    device
        ``"cpu"`` (``llvm_ad_rgb``, the default) or ``"cuda"`` (``cuda_ad_rgb``).

    Returns
    -------
    BackendInfo
        The variant that is now active.

    Raises
    ------
    BackendError
        If the device is unknown, no suitable libLLVM exists, or no GPU is present.
    """
    if device not in VARIANTS:
        raise BackendError(f"unknown device {device!r}; choose one of {sorted(VARIANTS)}")
    libllvm = None
    if device == "cpu":
        libllvm = resolve_libllvm()
        # Dr.Jit reads this when it first initialises its LLVM backend, which
        # happens below at the earliest; setting it later would have no effect.
        os.environ["DRJIT_LIBLLVM_PATH"] = libllvm

    import drjit as dr
    import mitsuba as mi

    variant = VARIANTS[device]
    backend = dr.JitBackend.LLVM if device == "cpu" else dr.JitBackend.CUDA
    if variant not in mi.variants():
        raise BackendError(f"this Mitsuba build has no {variant} variant")
    if not dr.has_backend(backend):
        what = "libLLVM at " + str(libllvm) if device == "cpu" else "CUDA GPU and driver"
        raise BackendError(f"Dr.Jit cannot start its {device} backend (needs a {what})")
    if mi.variant() != variant:
        mi.set_variant(variant)
    return BackendInfo(variant=variant, device=device, libllvm=libllvm)
