"""Model mismatch as an input: the plant's parameters beside the controller's.

Every closed-loop tool takes the controller's `--params FILE` and, for the plant alone,

    --plant-params FILE                       the plant's parameter file (default: the controller's)
    --plant-set SECTION.KEY=VALUE             override one plant parameter (repeatable), e.g.
                                              --plant-set physics.load_mass_kg=1.3

Overrides are applied after the file and validated with the parameter file's own ranges (an
unknown key or a value out of range is a configuration error naming it). VALUE is a TOML value
(`1.3`, `true`, `[10.0, 10.0, 1e-9, 1e-9, 25.0, 1e-9]`). `params_to_toml` writes a parameter
set back as a file, which is how the two-process runner hands overrides to the plant process.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from slung_load_model import ConfigError, Params, load_params


@dataclasses.dataclass(frozen=True)
class Override:
    """One `SECTION.KEY=VALUE` override."""

    section: str
    key: str
    value: Any

    @property
    def text(self) -> str:
        return f"{self.section}.{self.key}={_toml_value(self.value)}"


def parse_override(text: str) -> Override:
    """`physics.load_mass_kg=1.3` -> Override; ConfigError if it does not have that shape."""
    name, sep, raw = text.partition("=")
    section, dot, key = name.strip().partition(".")
    if not sep or not dot or not section or not key or not raw.strip():
        raise ConfigError(
            f"--plant-set {text!r}: expected SECTION.KEY=VALUE, e.g. physics.load_mass_kg=1.3"
        )
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        raise ConfigError(f"--plant-set {text!r}: {raw.strip()!r} is not a number, "
                          "true/false or a [list]") from None  # fmt: skip
    return Override(section, key.strip(), value)


def apply_overrides(params: Params, overrides: Sequence[Override]) -> Params:
    """`params` with each override applied, validated by `Params.replace` (the file's ranges)."""
    for o in overrides:
        section = getattr(params, o.section, None)
        if o.section not in _SECTIONS or section is None:
            raise ConfigError(
                f"--plant-set {o.text}: unknown section {o.section!r}; "
                f"one of {', '.join(_SECTIONS)}"
            )
        value = list(o.value) if isinstance(o.value, list) else o.value
        try:
            params = params.replace(**{o.section: {o.key: value}})
        except ConfigError as exc:
            raise ConfigError(f"--plant-set {o.text}: {exc}") from None
    return params


_SECTIONS = tuple(f.name for f in dataclasses.fields(Params))


def plant_params(
    controller_params: Params, plant_file: str | None, overrides: Sequence[str]
) -> Params:
    """The plant's parameters: `plant_file` (default: the controller's set) plus overrides."""
    base = load_params(plant_file) if plant_file is not None else controller_params
    return apply_overrides(base, [parse_override(t) for t in overrides])


def add_plant_arguments(parser: argparse.ArgumentParser, *, calibration: bool = True) -> None:
    """The mismatch options, the same in every tool."""
    parser.add_argument(
        "--plant-params",
        metavar="FILE",
        help="the plant's parameter file (default: the controller's --params): a plant that "
        "differs from what the controller predicts",
    )
    parser.add_argument(
        "--plant-set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override one plant parameter after --plant-params, validated with the file's "
        "ranges (repeatable), e.g. --plant-set physics.load_mass_kg=1.3",
    )
    if calibration:
        parser.add_argument(
            "--uncalibrated-hover",
            action="store_true",
            help="the autopilot's hover throttle is set for the controller's (nominal) mass, "
            "so thrust commands reach the plant in newtons as the controller meant them. By "
            "default it is right for the plant (MPC_THR_HOVER calibrated): the normalised "
            "thrust scales to the plant's own hover thrust, and a heavier vehicle looks "
            "nominal in the vertical (docs/campaigns.md)",
        )


def differences(controller: Params, plant: Params) -> list[str]:
    """`section.key: controller -> plant` for every parameter that differs."""
    out = []
    for name in _SECTIONS:
        a, b = (
            dataclasses.asdict(getattr(controller, name)),
            dataclasses.asdict(getattr(plant, name)),
        )
        out += [f"{name}.{k}: {a[k]} -> {b[k]}" for k in a if a[k] != b[k]]
    return out


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        if isinstance(v, float) and not math.isfinite(v):
            raise ConfigError(f"cannot write {v!r} to TOML")
        return repr(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise ConfigError(f"cannot write {type(v).__name__} {v!r} to TOML")


def params_to_toml(params: Params) -> str:
    """A parameter file that `load_params` reads back to an equal `Params`."""
    lines = ["# written by tools/plant_params.py (the plant's parameters, overrides applied)"]
    for name in _SECTIONS:
        lines.append(f"\n[{name}]")
        for key, value in dataclasses.asdict(getattr(params, name)).items():
            lines.append(f"{key} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


def write_params(params: Params, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(params_to_toml(params))
    return path
