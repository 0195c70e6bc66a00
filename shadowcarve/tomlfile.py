"""Reading TOML files (sidecars, fit configs) with one-line errors."""

from __future__ import annotations

import sys
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def read_toml(path, error: type[Exception]) -> dict:
    """The TOML table in ``path``; a syntax error raises ``error("PATH: what")``."""
    try:
        return tomllib.loads(Path(path).read_text())
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: {exc}") from None
