"""Configs from TOML presets: read a file, build a frozen dataclass from a table, strictly.

Every area keeps its settings in frozen dataclasses; presets are TOML files with one table per
area (``[maps]``, ``[env]``, ...), in ``src/plumetrace/presets/`` for the named ones. This module
is the generic part:

    data = load_toml("my.toml")                    # or load_preset("maps_paper")
    env = build_dataclass(EnvConfig, section(data, "env"), where="env")

``build_dataclass`` refuses unknown keys (naming the key and the allowed ones) and values of the
wrong type (by the type of the field's default), then lets the dataclass check the values. Lists
become tuples and nested tables become nested dataclasses. ``dumps_toml`` writes a resolved
config back (plain tables, scalars and lists; tomli-w does the writing), so a run folder can hold the
exact settings.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from plumetrace.errors import PlumetraceError, check

PRESETS_DIR = Path(__file__).parent / "presets"


# ----------------------------------------------------------------------------- reading TOML


def load_toml(path: str | Path) -> dict:
    """The tables of a TOML file; a missing or malformed file is a PlumetraceError."""
    path = Path(path)
    check(path.is_file(), f"config file {str(path)!r} does not exist")
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise PlumetraceError(f"config file {str(path)!r} is not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PlumetraceError(f"config file {str(path)!r} cannot be read: {exc}") from None


def preset_names() -> list[str]:
    """Names of the bundled presets (file stems in plumetrace/presets/)."""
    return sorted(p.stem for p in PRESETS_DIR.glob("*.toml"))


def resolve_preset(name_or_path: str | Path) -> Path:
    """A path as given if it is a file, else the bundled preset of that name."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    bundled = PRESETS_DIR / f"{name_or_path}.toml"
    check(
        bundled.is_file(),
        f"config {str(name_or_path)!r} is neither a file nor a preset (presets: {', '.join(preset_names()) or 'none'})",
    )
    return bundled


def load_preset(name_or_path: str | Path) -> dict:
    """load_toml of a file path or of a bundled preset name."""
    return load_toml(resolve_preset(name_or_path))


def section(data: Mapping, name: str, required: bool = True) -> dict:
    """Table ``name`` of parsed TOML data ({} when absent and not required)."""
    if name not in data:
        check(not required, f"config has no [{name}] table (tables: {', '.join(data) or 'none'})")
        return {}
    table = data[name]
    check(isinstance(table, Mapping), f"config key {name!r} must be a table, got {table!r}")
    return dict(table)


# ----------------------------------------------------------------------------- building dataclasses


def _default_of(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def _coerce(value: Any, like: Any, name: str) -> Any:
    """value converted to the kind of ``like`` (the field's default), or a PlumetraceError."""
    if like is None or like is dataclasses.MISSING:
        return value
    if dataclasses.is_dataclass(like):
        check(isinstance(value, Mapping), f"{name} must be a table, got {value!r}")
        return build_dataclass(type(like), value, where=name)
    if isinstance(like, bool):
        check(isinstance(value, (bool, np.bool_)), f"{name} = {value!r} must be true or false")
        return bool(value)
    if isinstance(like, (int, np.integer)):
        check(
            isinstance(value, (int, np.integer)) and not isinstance(value, bool),
            f"{name} = {value!r} must be an integer",
        )
        return int(value)
    if isinstance(like, float):
        check(
            isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool),
            f"{name} = {value!r} must be a number",
        )
        return float(value)
    if isinstance(like, str):
        check(isinstance(value, str), f"{name} = {value!r} must be a string")
        return value
    if isinstance(like, tuple):
        check(isinstance(value, (list, tuple)), f"{name} = {value!r} must be a list")
        item = like[0] if like else None
        return tuple(_coerce(v, item, f"{name}[{i}]") for i, v in enumerate(value))
    return value


def build_dataclass(cls, data: Mapping, where: str = ""):
    """An instance of dataclass ``cls`` from a mapping: unknown keys and wrong types refused.

    Missing keys take the dataclass defaults; the dataclass's own __post_init__ checks values.
    ``where`` prefixes key names in messages (e.g. "maps.grid").
    """
    check(isinstance(data, Mapping), f"{where or cls.__name__} must be a table, got {data!r}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    prefix = f"{where}." if where else ""
    for key in data:
        check(key in fields, f"unknown config key {prefix}{key!s} (allowed: {', '.join(fields)})")
    kwargs = {key: _coerce(value, _default_of(fields[key]), f"{prefix}{key}") for key, value in data.items()}
    try:
        return cls(**kwargs)
    except TypeError as exc:  # a required field without default is missing
        raise PlumetraceError(f"{where or cls.__name__}: {exc}") from None


def check_finite(obj, where: str) -> None:
    """Every float field of dataclass ``obj`` is a finite number (nan and inf pass range checks);
    ``where`` names the table in the one-line error (e.g. "train")."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if f.type == "float" and isinstance(value, float):
            check(math.isfinite(value), f"{where} {f.name}={value!r} must be a finite number")


def check_at_least(obj, where: str, at_least: Mapping[int, tuple[str, ...]]) -> None:
    """The integer fields of dataclass ``obj`` named in ``at_least[low]`` are integers >= ``low``."""
    for low, names in at_least.items():
        for name in names:
            value = getattr(obj, name)
            check(isinstance(value, int) and value >= low, f"{where} {name}={value!r} must be an integer >= {low}")


def to_plain(obj: Any) -> Any:
    """Dataclasses -> dicts, tuples -> lists, NumPy scalars -> Python: ready for TOML or JSON."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {str(k): to_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_plain(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


# ----------------------------------------------------------------------------- writing TOML


def _drop_none(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _drop_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [_drop_none(v) for v in value]
    return value


def dumps_toml(data: Mapping, _table: str = "") -> str:
    """TOML text of nested dicts of scalars and lists (dataclasses allowed); None values dropped.
    Written by tomli-w, so any key (spaces, dots, quotes) comes out quoted as TOML needs.
    ``_table`` nests the whole document under that dotted table name."""
    import tomli_w

    plain = _drop_none(to_plain(data))
    check(isinstance(plain, dict), f"cannot write {data!r} ({type(data).__name__}) to TOML: not a table")
    for part in reversed([p for p in _table.split(".") if p]):
        plain = {part: plain}
    try:
        return tomli_w.dumps(plain)
    except TypeError as exc:
        raise PlumetraceError(f"cannot write to TOML: {exc}") from None
