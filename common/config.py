"""Service configuration as data: TOML tables loaded into frozen dataclasses, validated once.

A service declares ``@dataclass(frozen=True) class PlannerConfig`` with typed, unit-suffixed
fields and defaults. `load_config(PlannerConfig, table, "planner")` checks every key (unknown
keys and wrong types are errors naming ``planner.key``), builds nested dataclasses from
sub-tables, then runs the class's ``__post_init__``, where range checks raise `ConfigError`
(use the checkers below: `require_positive(self, "planner", "time_limit_s", ...)`,
`require_non_negative`, `require_negative`, `require_finite`, `require_one_of`, and `require` for anything else). A
bad value is an error at start-up, never a strange run.

A class may name keys it renamed, ``RENAMED: ClassVar[dict[str, str]] = {"old": "new"}``: an old
key is refused with a message saying what to write instead. A field whose metadata holds
``TABLES_OF`` (a function: algorithm name -> its parameter dataclass, or None) collects the
sub-tables named after registered algorithms (``[controller.rpp]``), each loaded into that
algorithm's own dataclass (errors name ``controller.rpp.key``); `algorithm_tables` completes
them in ``__post_init__``.

``--config FILE`` on any service names a TOML file; the service reads the table named after
itself (``[planner]``), so one stack profile carries every service's settings.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any, TypeVar

C = TypeVar("C")

TABLES_OF = "tables_of"
"""Field metadata key: a function giving every registered algorithm's parameter class by name
(None for an algorithm without parameters of its own)."""
ParamsOf = Callable[[], Mapping[str, "type | None"]]


class ConfigError(ValueError):
    """A configuration value that is missing, unknown, of the wrong type or out of range."""


def require(condition: bool, key: str, message: str) -> None:
    """Raise ConfigError(f"{key}: {message}") unless condition holds (for __post_init__)."""
    if not condition:
        raise ConfigError(f"{key}: {message}")


def _number(cfg: Any, where: str, name: str) -> float:
    value = getattr(cfg, name)
    require(isinstance(value, int | float) and math.isfinite(value), f"{where}.{name}",
            f"must be finite, got {value!r}")
    return float(value)


def require_finite(cfg: Any, where: str, *names: str) -> None:
    """Each field `names` of dataclass `cfg` is a finite number (errors name ``where.name``)."""
    for name in names:
        _number(cfg, where, name)


def require_positive(cfg: Any, where: str, *names: str) -> None:
    """Each field `names` of dataclass `cfg` is a finite number > 0."""
    for name in names:
        value = _number(cfg, where, name)
        require(value > 0, f"{where}.{name}", f"must be > 0, got {getattr(cfg, name)}")


def require_non_negative(cfg: Any, where: str, *names: str) -> None:
    """Each field `names` of dataclass `cfg` is a finite number >= 0."""
    for name in names:
        value = _number(cfg, where, name)
        require(value >= 0, f"{where}.{name}", f"must be >= 0, got {getattr(cfg, name)}")


def require_negative(cfg: Any, where: str, *names: str) -> None:
    """Each field `names` of dataclass `cfg` is a finite number < 0."""
    for name in names:
        value = _number(cfg, where, name)
        require(value < 0, f"{where}.{name}", f"must be < 0, got {getattr(cfg, name)}")


def require_one_of(cfg: Any, where: str, name: str, choices: Iterable[Any]) -> None:
    """Field `name` of dataclass `cfg` is one of `choices`."""
    options = tuple(choices)
    value = getattr(cfg, name)
    require(value in options, f"{where}.{name}",
            f"must be one of {', '.join(repr(c) for c in options)}, got {value!r}")


def read_toml(path: str | Path) -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"config file {path}: not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path}: {exc}") from None


def _coerce(key: str, hint: Any, value: Any) -> Any:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType")):
        args = typing.get_args(hint)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(key, arg, value)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{key}: invalid value {value!r}")
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a table, got {type(value).__name__}")
        return load_config(hint, value, key)
    if hint is float:
        if type(value) in (int, float):
            return float(value)
        raise ConfigError(f"{key}: expected a number, got {type(value).__name__} {value!r}")
    if hint is bool:
        if type(value) is bool:
            return value
        raise ConfigError(f"{key}: expected true or false, got {value!r}")
    if hint is int:
        if type(value) is int:
            return value
        raise ConfigError(f"{key}: expected an integer, got {value!r}")
    if hint is str:
        if type(value) is str:
            return value
        raise ConfigError(f"{key}: expected a string, got {value!r}")
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected an array, got {value!r}")
        args = typing.get_args(hint)
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(f"{key}[{i}]", args[0], v) for i, v in enumerate(value))
        if origin is tuple:
            if len(args) != len(value):
                raise ConfigError(f"{key}: expected {len(args)} values, got {len(value)}")
            return tuple(_coerce(f"{key}[{i}]", a, v) for i, (a, v) in enumerate(zip(args, value)))
        return [_coerce(f"{key}[{i}]", args[0], v) for i, v in enumerate(value)] if args else list(value)
    if origin is dict or hint is dict or hint is Any:
        return value
    return value


def load_config(cls: type[C], table: dict[str, Any] | None, where: str,
                injected: dict[str, Any] | None = None) -> C:
    """Build dataclass `cls` from a TOML table; errors name ``where.key``.

    `injected` holds values the loader sets itself for fields of those names (the robot model,
    which lives in its own ``[robot]`` table); the table may not set them.
    """
    table = dict(table or {})
    hints = typing.get_type_hints(cls)
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    names = {f.name for f in dataclasses.fields(cls)}
    given = {k: v for k, v in (injected or {}).items() if k in names}
    for key in sorted(set(table) & set(given)):
        raise ConfigError(f"{where}.{key}: not configurable here; it comes from the [{key}] "
                          "table of the profile")
    for f in dataclasses.fields(cls):
        params_of: ParamsOf | None = f.metadata.get(TABLES_OF)
        if params_of is not None and f.name not in given:
            classes = params_of()
            tables = {key: _algorithm_table(where, key, classes[key], table.pop(key))
                      for key in sorted(set(table) & set(classes))}
            if f.name in table:
                raise ConfigError(f"{where}.{f.name}: not a key; write each algorithm's "
                                  f"parameters in its own table [{where}.<algorithm>]")
            if tables:
                table[f.name] = tables
            for key in sorted(set(table) - names):
                owners = [n for n, c in classes.items() if c is not None
                          and key in {g.name for g in dataclasses.fields(c)}]
                if owners:
                    raise ConfigError(f"{where}.{key}: a parameter of the {where} algorithm "
                                      f"{owners[0]!r}: set it under [{where}.{owners[0]}]")
    renamed: dict[str, str] = getattr(cls, "RENAMED", {})
    for key in sorted(set(table) & set(renamed) - names):
        raise ConfigError(f"{where}.{key}: renamed {where}.{renamed[key]}; write "
                          f"`{renamed[key]} = ...` under [{where}]")
    unknown = sorted(set(table) - names)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; "
                          f"known: {', '.join(sorted(names - set(given)))}")
    kwargs = {name: _coerce(f"{where}.{name}", hints[name], value)
              for name, value in table.items()}
    kwargs.update(given)
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except TypeError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _algorithm_table(where: str, name: str, params: type | None, value: Any) -> Any:
    if params is None:
        raise ConfigError(f"{where}.{name}: the {where} algorithm {name!r} has no parameters "
                          "of its own")
    if not isinstance(value, dict):
        raise ConfigError(f"{where}.{name}: expected a table [{where}.{name}], got "
                          f"{type(value).__name__}")
    return load_config(params, value, f"{where}.{name}")


def algorithm_tables(where: str, selected: str, tables: Mapping[str, Any],
                     params_of: ParamsOf) -> Mapping[str, Any]:
    """The algorithms' own parameter tables (read-only), with the selected algorithm's
    defaults added when the profile gave none; each must be of its algorithm's class."""
    classes = params_of()
    out = dict(tables)
    for name, value in out.items():
        cls = classes.get(name)
        require(cls is not None and isinstance(value, cls), f"{where}.{name}",
                f"expected the parameters of the registered {where} algorithm {name!r}"
                + (f" ({cls.__name__})" if cls is not None else "") + f", got {value!r}")
    cls = classes.get(selected)
    if cls is not None and selected not in out:
        out[selected] = cls()
    return MappingProxyType(out)


def load_service_config(cls: type[C], service: str, path: str | Path | None,
                        overrides: dict[str, Any] | None = None,
                        injected: dict[str, Any] | None = None) -> C:
    """The `[service]` table of TOML file `path` (empty when absent), with overrides on top;
    `injected` as in `load_config`."""
    table: dict[str, Any] = {}
    if path:
        data = read_toml(path)
        section = data.get(service, {})
        if not isinstance(section, dict):
            raise ConfigError(f"{path}: [{service}] must be a table")
        table.update(section)
    for key, value in (overrides or {}).items():
        if value is not None:
            table[key] = value
    return load_config(cls, table, service, injected)
