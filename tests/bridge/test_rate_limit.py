"""The shared rate limiter of repeated warnings (mavlink_bridge/rate_limit.py)."""

from __future__ import annotations

import pytest

from mavlink_bridge.rate_limit import RateLimitedSay, kind_of


class Clock:
    def __init__(self) -> None:
        self.t_s = 0.0

    def __call__(self) -> float:
        return self.t_s


def test_numbers_do_not_make_a_new_kind() -> None:
    assert kind_of("no telemetry for 0.52 s at t=12.34 s") == kind_of(
        "no telemetry for 0.71 s at t=13.00 s"
    )
    assert kind_of("no telemetry for 0.52 s") != kind_of("load sensor lost")


def test_a_warning_every_cycle_is_said_once_per_interval_with_the_count() -> None:
    said: list[str] = []
    clock = Clock()
    say = RateLimitedSay(said.append, every_s=5.0, clock_s=clock)
    for k in range(143 * 2):  # 143 lines in 5 s, as the issue measured, for 10 s
        clock.t_s = k * 5.0 / 143
        say(f"warning: no telemetry for {0.5 + k * 0.01:.2f} s")
    assert len(said) == 2  # at t = 0 and at the first call at or after t = 5 s
    assert said[0] == "warning: no telemetry for 0.50 s"
    assert "[repeated 142 more times in the last 5 s]" in said[1]
    assert say.count("warning: no telemetry for 9.99 s") == 286
    assert say.suppressed_total() == 142  # since the second line, not yet reported


def test_kinds_are_limited_separately_and_a_named_kind_groups_texts() -> None:
    said: list[str] = []
    clock = Clock()
    say = RateLimitedSay(said.append, every_s=1.0, clock_s=clock)
    assert say("load sensor lost") and say("stale state") and not say("load sensor lost")
    assert say("disk full: a", kind="disk") and not say("disk full: b", kind="disk")
    clock.t_s = 1.0
    assert say("disk full: c", kind="disk")
    assert said == ["load sensor lost", "stale state", "disk full: a",
                    "disk full: c [repeated 1 more times in the last 1 s]"]  # fmt: skip


def test_hold_delays_the_first_line_of_a_kind() -> None:
    said: list[str] = []
    clock = Clock()
    say = RateLimitedSay(said.append, every_s=10.0, clock_s=clock)
    say.hold("reminder")
    assert not say("still failing", kind="reminder")
    clock.t_s = 10.0
    assert say("still failing", kind="reminder")
    assert said == ["still failing [repeated 1 more times in the last 10 s]"]


def test_the_interval_must_be_positive() -> None:
    with pytest.raises(ValueError, match="every_s"):
        RateLimitedSay(print, every_s=0.0)
