"""Finding a libLLVM that Dr.Jit 1.5 can use, and failing clearly without one."""

import pytest

from shadowcarve.backend import find_libllvm, init, llvm_major_version, resolve_libllvm
from shadowcarve.errors import BackendError


@pytest.mark.parametrize("path, major", [
    ("/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1", 19),
    ("/usr/lib/x86_64-linux-gnu/libLLVM-15.so.1", 15),
    ("/usr/lib/llvm-18/lib/libLLVM.so", 18),
    ("/opt/lib/libLLVM.dylib", None),
])
def test_version_from_path(path, major):
    assert llvm_major_version(path) == major


def test_newest_suitable_library_wins(tmp_path):
    for name in ("libLLVM-15.so.1", "libLLVM.so.17.0", "libLLVM.so.19.1", "libLLVM-14.so"):
        (tmp_path / name).write_bytes(b"")
    assert find_libllvm((str(tmp_path / "libLLVM*"),)) == str(tmp_path / "libLLVM.so.19.1")


def test_only_old_llvm_fails_with_the_fix(tmp_path):
    (tmp_path / "libLLVM-15.so.1").write_bytes(b"")
    with pytest.raises(BackendError, match="apt-get install libllvm19") as err:
        resolve_libllvm(environ={}, search_globs=(str(tmp_path / "libLLVM*"),))
    assert "\n" not in str(err.value)


def test_user_path_is_honoured(tmp_path):
    lib = tmp_path / "libLLVM-custom.so"
    lib.write_bytes(b"")
    assert resolve_libllvm({"DRJIT_LIBLLVM_PATH": str(lib)}, search_globs=()) == str(lib)


def test_user_path_missing_or_too_old(tmp_path):
    with pytest.raises(BackendError, match="does not exist"):
        resolve_libllvm({"DRJIT_LIBLLVM_PATH": str(tmp_path / "nope.so")}, search_globs=())
    old = tmp_path / "libLLVM-15.so"
    old.write_bytes(b"")
    with pytest.raises(BackendError, match="LLVM 15"):
        resolve_libllvm({"DRJIT_LIBLLVM_PATH": str(old)}, search_globs=())


def test_unknown_device():
    with pytest.raises(BackendError, match="unknown device"):
        init("tpu")


def test_cpu_variant_survives_fmaximum():
    """The operation that aborts Dr.Jit under LLVM 15 works with the library we picked."""
    import drjit as dr
    import mitsuba as mi

    assert mi.variant() == "llvm_ad_rgb"
    assert dr.maximum(mi.Float([1.0, -2.0]), 0.0).numpy().tolist() == [1.0, 0.0]
