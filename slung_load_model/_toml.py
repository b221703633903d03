"""Strict TOML-to-dataclass loading shared by parameters and scenarios."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from .errors import ConfigError

T = TypeVar("T")


def read_toml(path: Path) -> dict[str, Any]:
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, not a TOML file") from None
    except UnicodeDecodeError as exc:  # TOML is UTF-8 (tomllib decodes the bytes itself)
        raise ConfigError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot be read: {exc.strerror or exc}") from None


def check_keys(where: str, table: Mapping[str, Any], allowed: set[str], required: set[str]) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(
            f"{where}: unknown key(s) {', '.join(repr(k) for k in unknown)}; "
            f"allowed keys are: {', '.join(sorted(allowed))}"
        )
    missing = sorted(required - set(table))
    if missing:
        raise ConfigError(f"{where}: missing required key(s) {', '.join(missing)}")


def number(where: str, key: str, value: Any, lo: float, hi: float, *, integer: bool = False) -> Any:
    """Check a finite number in [lo, hi] (integers where asked) and return it."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{where}.{key}: expected a number, got {value!r}")
    if integer and not isinstance(value, int):
        raise ConfigError(f"{where}.{key}: expected an integer, got {value!r}")
    if not math.isfinite(value) or not lo <= value <= hi:
        raise ConfigError(f"{where}.{key} = {value!r} is out of range; allowed [{lo}, {hi}]")
    return int(value) if integer else float(value)


def load_table(
    cls: type[T], where: str, table: Any, ranges: Mapping[str, tuple[float, float]]
) -> T:
    """Build frozen dataclass `cls` from `table`; every numeric field must have a range."""
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: expected a table, got {type(table).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    required = {
        n
        for n, f in fields.items()
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    }
    check_keys(where, table, set(fields), required)
    values: dict[str, Any] = {}
    for key, value in table.items():
        ftype = str(fields[key].type)
        if ftype == "bool":
            if not isinstance(value, bool):
                raise ConfigError(f"{where}.{key}: expected true or false, got {value!r}")
            values[key] = value
        elif ftype.startswith("tuple"):
            lo, hi = ranges[key]
            if not isinstance(value, list | tuple):
                raise ConfigError(f"{where}.{key}: expected a list of numbers, got {value!r}")
            values[key] = tuple(
                number(where, f"{key}[{i}]", v, lo, hi) for i, v in enumerate(value)
            )
        else:
            lo, hi = ranges[key]
            values[key] = number(where, key, value, lo, hi, integer=ftype == "int")
    try:
        return cls(**values)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
