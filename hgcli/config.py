"""Stage configuration: frozen dataclasses, loaded from TOML, unknown keys rejected.

A config file has one table per stage (``[register]``, ``[guide]``, ...). Each stage owns
its dataclass (e.g. ``hgcli.registration.config.RegisterConfig``) and reads its section
with :func:`section_from_mapping`, which checks every key and type and names the key that
is wrong. The effective configuration a stage ran with is written next to its result
(:func:`config_to_dict`).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

from hgcli.errors import ConfigError

T = TypeVar("T")

STAGES = ("ingest", "simulate", "register", "guide", "export", "replay", "run")


def load_config_file(path: Path | str | None) -> dict[str, dict[str, Any]]:
    """The sections of a config file ({} without a file); unknown sections are errors."""
    if path is None:
        return {}
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"config file {p} not found") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"config file {p}: {err}") from None
    unknown = sorted(set(data) - set(STAGES))
    if unknown:
        raise ConfigError(f"config file {p}: unknown section [{unknown[0]}] "
                          f"(sections: {', '.join(STAGES)})")
    for name, sec in data.items():
        if not isinstance(sec, dict):
            raise ConfigError(f"config file {p}: {name} must be a table [{name}]")
    return data


def _coerce(value: Any, hint: Any, where: str) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (types.UnionType, typing.Union):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, where)
            except ConfigError as err:
                errors.append(str(err))
        raise ConfigError(errors[0] if errors else f"{where}: invalid value {value!r}")
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"{where}: {value!r} is not one of "
                              f"{', '.join(repr(a) for a in args)}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(_coerce(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args,
                                                                                   strict=True)))
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table")
        return section_from_mapping(hint, value, where)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected a whole number, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{where}: expected a finite number, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    return value


def section_from_mapping(cls: type[T], data: dict[str, Any], section: str) -> T:
    """Build the frozen dataclass ``cls`` from a mapping, checking every key and type."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls} is not a dataclass")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"[{section}] has no key {unknown[0]!r} "
                          f"(known: {', '.join(sorted(fields))})")
    hints = typing.get_type_hints(cls)
    values = {k: _coerce(v, hints[k], f"[{section}] {k}") for k, v in data.items()}
    instance = cls(**values)
    validate = getattr(instance, "validate", None)
    if callable(validate):
        validate()
    return instance


def replace_checked(cfg: T, section: str, **overrides: Any) -> T:
    """``cfg`` with overrides (None values ignored), type-checked like a file's keys."""
    given = {k: v for k, v in overrides.items() if v is not None}
    if not given:
        return cfg
    merged = {**config_to_dict(cfg), **given}
    return section_from_mapping(type(cfg), merged, section)


def config_to_dict(cfg: Any) -> dict[str, Any]:
    """Plain dict (TOML/JSON-ready) of a config dataclass."""
    out: dict[str, Any] = dataclasses.asdict(cfg)
    return {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}


def load_section(cls: type[T], path: Path | str | None, section: str) -> T:
    """A stage's config from a file's section (defaults when absent)."""
    return section_from_mapping(cls, load_config_file(path).get(section, {}), section)
