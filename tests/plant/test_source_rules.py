"""The plant's source rules: open until the first engagement, then the controller that
engaged and the allowed systems only; refusals counted and announced, rate-limited."""

from __future__ import annotations

from plant_sim.source_rules import ANNOUNCE_ANY_EVERY_S, ANNOUNCE_EVERY_S, Source, SourceRules

CONTROLLER = Source(0, ("127.0.0.1", 14540), 1, 191)


def test_open_until_engaged_then_only_the_controller_and_allowed_systems() -> None:
    rules = SourceRules(allowed_systems=(255,))
    stranger = Source(0, ("127.0.0.1", 40000), 1, 191)  # the controller's ids, another port
    assert rules.allows(stranger) and rules.allows(CONTROLLER)
    assert rules.engaged_by(CONTROLLER)
    assert not rules.engaged_by(stranger)  # the first engagement names the controller
    assert rules.controller == CONTROLLER
    assert rules.allows(CONTROLLER)
    assert not rules.allows(stranger)
    assert not rules.allows(Source(1, ("127.0.0.1", 14540), 1, 191))  # same address, other link
    assert not rules.allows(Source(0, ("127.0.0.1", 14540), 2, 191))  # same address, other id
    assert rules.allows(Source(1, ("10.0.0.9", 14550), 255, 190))  # --allow-sysid 255
    assert rules.allows(None)  # no message being handled (the autopilot's own rules)
    serial = SourceRules()
    serial.engaged_by(Source(0, None, 1, 191))
    assert serial.allows(Source(0, None, 1, 191)) and not serial.allows(Source(0, None, 7, 1))


def test_refusals_are_counted_and_announced_rate_limited() -> None:
    rules = SourceRules()
    rules.engaged_by(CONTROLLER)
    a = Source(0, ("127.0.0.1", 40000), 1, 191)
    b = Source(0, ("127.0.0.1", 40001), 9, 1)
    assert rules.refuse(a, "setpoint", 0.0)  # announced at once
    assert not rules.refuse(a, "setpoint", 0.1)  # not again so soon
    assert not rules.refuse(b, "mode change", 0.2)  # nor another source within the global gap
    assert rules.refuse(b, "mode change", ANNOUNCE_ANY_EVERY_S + 0.2)
    assert not rules.refuse(a, "arm/disarm", ANNOUNCE_EVERY_S - 0.1)
    assert rules.refuse(a, "arm/disarm", ANNOUNCE_EVERY_S + 0.1)
    assert dict(rules.refused) == {"setpoint": 2, "mode change": 2, "arm/disarm": 2}
    assert rules.refused_total == 6
    assert rules.strangers == [a.describe(), b.describe()]
    assert a.describe() == "system 1/191 at 127.0.0.1:40000"


def test_a_flood_of_invented_senders_is_counted_not_announced_one_by_one() -> None:
    rules = SourceRules()
    rules.engaged_by(CONTROLLER)
    announced = sum(
        rules.refuse(Source(0, ("127.0.0.1", 30000 + k), k % 250 + 2, 1), "setpoint", k * 0.01)
        for k in range(1000)
    )
    assert announced == 20  # 10 s of flood: at most one announcement per ANNOUNCE_ANY_EVERY_S
    assert rules.refused_total == 1000 and len(rules.strangers) == 16
