"""Where a campaign flight's CPU time goes (`python tools/campaign.py ... --profile N`).

Flies samples in this process, without Dask, exactly as a worker does (`fly_sample`, the
worker's controller reused), after one warm-up flight (sample 0: the plant's functions built,
the solver's library loaded), and splits each flight's CPU time (`time.process_time`) into:

- `controller step`: the controller's `step` (the solve and what the controller does around it);
- `plant physics`: `PlantPhysics.advance` and `truth` (the 1 kHz RK4 with the inner PID);
- `wire`: the MAVLink encoders and decoders of the closed loop (`WireRoundTrip`);
- `flight setup`: building the plant and the wire and resetting the controller, per flight;
- `metrics`: the summary of the flight;
- `loop and record`: the rest (the closed loop's own Python, drawing the sample, the record).

The split is measured by wrapping those methods of their classes for the duration of the
profile (restored after); the wrappers' own cost (~1 us per call, a few thousand calls per
flight) lands in the parts they wrap. Also measured: building a fresh controller, which in a
Dask worker happens once (the compiled solver loaded from the on-disk cache).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from plant_sim.physics import PlantPhysics

if TYPE_CHECKING or __package__:  # imported as tools.<name> (console scripts)
    from .campaign_sample import CampaignConfig, build_controller, fly_sample, worker_controller
    from .closed_loop import ClosedLoopResult
    from .wire_roundtrip import WireRoundTrip
else:  # run as a script (python tools/<name>.py) or imported by the tests
    from campaign_sample import CampaignConfig, build_controller, fly_sample, worker_controller
    from closed_loop import ClosedLoopResult
    from wire_roundtrip import WireRoundTrip

PARTS = (
    "controller step",
    "plant physics",
    "wire",
    "flight setup",
    "metrics",
    "loop and record",
)


@dataclass(frozen=True)
class FlightCost:
    """One profiled flight: its CPU time, split into `PARTS` (seconds)."""

    index: int
    cpu_s: float
    parts_s: dict[str, float]
    settle_s: float | None  # the flight's settle time (the profile flew the real flight)


@dataclass(frozen=True)
class CampaignProfile:
    controller_build_s: float  # CPU of building a fresh controller (a worker does it once)
    flights: tuple[FlightCost, ...]

    def mean_part_s(self, part: str) -> float:
        return sum(f.parts_s[part] for f in self.flights) / len(self.flights)

    @property
    def mean_cpu_s(self) -> float:
        return sum(f.cpu_s for f in self.flights) / len(self.flights)


@contextmanager
def _timed_methods(
    targets: Sequence[tuple[type, str, str]], acc: dict[str, float]
) -> Iterator[None]:
    """Wrap `owner.name` for each (owner, name, part): its CPU time adds to acc[part]."""
    saved: list[tuple[type, str, Any]] = []

    def timed(fn: Callable[..., Any], part: str) -> Callable[..., Any]:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            c0 = time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                acc[part] += time.process_time() - c0

        return wrapper

    try:
        for owner, name, part in targets:
            original = owner.__dict__[name]  # only methods the class itself defines
            saved.append((owner, name, original))
            setattr(owner, name, timed(original, part))
        yield
    finally:
        for owner, name, original in reversed(saved):
            setattr(owner, name, original)


def profile_flights(config: CampaignConfig, indices: Sequence[int]) -> CampaignProfile:
    """Fly `indices` (after a warm-up flight of sample 0) and split each one's CPU time."""
    if not indices:
        raise ValueError("profile at least one flight")
    c0 = time.process_time()
    build_controller(config)
    build_s = time.process_time() - c0
    controller_type = type(worker_controller(config))
    fly_sample(config, 0)  # warm-up: not profiled
    targets: list[tuple[type, str, str]] = [
        (controller_type, "step", "controller step"),
        (controller_type, "reset", "flight setup"),
        (PlantPhysics, "advance", "plant physics"),
        (PlantPhysics, "truth", "plant physics"),
        (PlantPhysics, "__init__", "flight setup"),
        (WireRoundTrip, "telemetry", "wire"),
        (WireRoundTrip, "command", "wire"),
        (WireRoundTrip, "__init__", "flight setup"),
        (ClosedLoopResult, "summary", "metrics"),
    ]
    # a method the controller class inherits is wrapped where it is defined
    targets = [(_definer(owner, name), name, part) for owner, name, part in targets]
    flights = []
    for i in indices:
        acc = dict.fromkeys(PARTS, 0.0)
        with _timed_methods(targets, acc):
            record = fly_sample(config, i)
        if record["status"] != "ok":
            raise RuntimeError(f"sample {i}: {record.get('error')}")
        cpu = float(record["cpu_s"])
        acc["loop and record"] = max(0.0, cpu - sum(acc.values()))
        flights.append(FlightCost(i, cpu, acc, record["metrics"]["settle_5deg_s"]))
    return CampaignProfile(build_s, tuple(flights))


def _definer(cls: type, name: str) -> type:
    for klass in cls.__mro__:
        if name in klass.__dict__:
            return klass
    raise AttributeError(f"{cls.__name__} has no {name}")


def format_profile(profile: CampaignProfile, workers: int, samples: int) -> str:
    mean = profile.mean_cpu_s
    lines = [
        f"profile: {len(profile.flights)} flight(s) in this process (after a warm-up flight), "
        f"CPU per flight {mean:.3f} s "
        f"({', '.join(f'#{f.index} {f.cpu_s:.3f}' for f in profile.flights)})",
        f"  {'part':<18} {'CPU per flight':>14} {'share':>7}",
    ]
    for part in PARTS:
        v = profile.mean_part_s(part)
        lines.append(f"  {part:<18} {v:>12.3f} s {100.0 * v / mean:>6.1f} %")
    lines.append(
        f"  a fresh controller (once per worker, the solver from the on-disk cache): "
        f"{profile.controller_build_s:.3f} s"
    )
    lines.append(
        f"  {samples} such flights over {workers} idle cores: "
        f"{samples * mean / workers:.0f} s of CPU per core; the controller step alone "
        f"{samples * profile.mean_part_s('controller step') / workers:.0f} s"
    )
    return "\n".join(lines)
