"""A fit's configuration as TOML: merging overrides into it with every value checked
against its field's type and range, and reading and writing it."""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path

import tomli_w

from ..errors import ShadowcarveError
from ..tomlfile import read_toml
from .config import FitConfig


def difference(cfg: FitConfig, base: FitConfig) -> dict:
    """The settings where ``cfg`` differs from ``base``, as ``{"table.key": value}``."""
    def flat(d, prefix=""):
        out = {}
        for key, value in d.items():
            if isinstance(value, dict):
                out.update(flat(value, f"{prefix}{key}."))
            else:
                out[f"{prefix}{key}"] = value
        return out

    a, b = flat(to_dict(cfg)), flat(to_dict(base))
    return {k: v for k, v in a.items() if b.get(k) != v}


def _check_value(name: str, value, kind, meta) -> object:
    """``value`` converted to ``kind`` (int -> float allowed), or a ValueError naming it."""
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if kind in (int, float, str, bool) and (type(value) is not kind):
        raise ValueError(f"{name} must be {kind.__name__}, not {type(value).__name__} "
                         f"{value!r}")
    if meta.get("choices") is not None and value not in meta["choices"]:
        raise ValueError(f"{name} must be one of {list(meta['choices'])}, not {value!r}")
    if meta.get("lo") is not None and value < meta["lo"]:
        raise ValueError(f"{name} must be >= {meta['lo']}, not {value!r}")
    if meta.get("hi") is not None and value > meta["hi"]:
        raise ValueError(f"{name} must be <= {meta['hi']}, not {value!r}")
    return value


def _from_dict(cls, data, where: str):
    """Build a dataclass from a dict: unknown keys, wrong types and values out of range
    are one-line errors naming the key."""
    if not isinstance(data, dict):
        raise ValueError(f"{where} must be a table, not {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(data) - set(names)
    if unknown:
        raise ValueError(f"unknown key(s) {sorted(unknown)} in {where}; known: {sorted(names)}")
    values = {}
    for key, value in data.items():
        kind, name = hints[key], f"{where}.{key}" if where else key
        if dataclasses.is_dataclass(kind):
            values[key] = _from_dict(kind, value, name)
        elif typing.get_origin(kind) is tuple and dataclasses.is_dataclass(typing.get_args(kind)[0]):
            if not isinstance(value, (list, tuple)):
                raise ValueError(f"{name} must be a list of tables")
            item = typing.get_args(kind)[0]
            values[key] = tuple(_from_dict(item, s, f"{name}[{i}]") for i, s in enumerate(value))
        elif key == "bounds":
            values[key] = _check_bounds(name, value)
        else:
            values[key] = _check_value(name, value, kind, names[key].metadata)
    missing = [f.name for f in dataclasses.fields(cls) if f.name not in values
               and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    if missing:
        raise ValueError(f"{where} needs {missing}")
    return cls(**values)


def _check_bounds(name: str, value):
    """``value`` as checked ``Bounds`` lists (the dataset's own rule), or a ValueError."""
    if value is None:
        return None
    from ..elements import Bounds

    if isinstance(value, (list, tuple)) and any(
            isinstance(x, bool) for c in value if isinstance(c, (list, tuple)) for x in c):
        raise ValueError(f"{name} must hold numbers, not booleans")
    try:
        return Bounds.from_json(value).to_json()
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be [[xmin, ymin, zmin], [xmax, ymax, zmax]] with "
                         f"min < max ({exc})") from None


def merge(base: FitConfig, overrides: dict, where: str) -> FitConfig:
    """``base`` with the (nested) keys of ``overrides`` replaced; checked."""
    merged = to_dict(base)
    for other in ("compact_stages", "several_lights_stages", "several_lights_thin_stages"):
        if "stages" in overrides and other not in overrides:
            merged[other] = []  # a schedule of one's own replaces every schedule
    if "several_lights_stages" in overrides and "several_lights_thin_stages" not in overrides:
        merged["several_lights_thin_stages"] = []
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
    try:
        cfg = _from_dict(FitConfig, merged, "")
        if cfg.method in ("auto", "fit") and not cfg.stages:
            raise ValueError("a fit needs at least one stage")
        return cfg
    except (TypeError, ValueError) as exc:
        raise ShadowcarveError(f"{where}: {exc}") from None


def to_dict(cfg) -> dict:
    """Plain dict of a config (TOML-ready: no None values)."""
    def clean(x):
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items() if v is not None}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        return x

    return clean(dataclasses.asdict(cfg))


def load_toml(path) -> dict:
    if not Path(path).is_file():
        raise ShadowcarveError(f"config file {path} does not exist")
    return read_toml(path, ShadowcarveError)


def save_toml(cfg: FitConfig, path) -> None:
    Path(path).write_text(tomli_w.dumps(to_dict(cfg)))
