"""The ground and the slack line in 3-D (`plant_sim.contact3d`, `plant_sim.plant3d`).

Tolerances from the physics: the jerk's balances hold to rounding (1e-12); a vehicle flying
alone at a constant thrust has a constant acceleration, which RK4 integrates exactly (to
rounding, 1e-9 over a second); in the x-z plane the 3-D rules are the planar ones.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant_sim.contact import Contact, taut_jerk
from plant_sim.contact3d import (
    becomes_taut3,
    line_direction3,
    load_velocity3,
    on_ground3,
    taut_jerk3,
    touchdown3,
)
from plant_sim.plant3d import Plant3d
from slung_load_model import default_params, load_scenario
from slung_load_model.layout3d import S3, state3

PARAMS = default_params()
PHYS = PARAMS.physics
BIG_M, SMALL_M, CABLE = PHYS.vehicle_mass_kg, PHYS.load_mass_kg, PHYS.cable_length_m
G = PHYS.gravity_m_s2


def _v(x: np.ndarray) -> np.ndarray:
    return np.asarray(x[S3.VX : S3.VZ + 1], dtype=float)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_jerk_conserves_momentum_along_the_line(seed: int) -> None:
    rng = np.random.default_rng(seed)
    load = np.array([0.3, -0.2, 0.0])
    e = rng.normal(size=3)
    e[2] = -abs(e[2]) - 0.3  # the load below the vehicle
    e /= np.linalg.norm(e)
    r = load - (CABLE + 1e-9) * e  # just beyond a line length
    v = rng.normal(size=3) - 2.0 * e  # moving away from the load
    before = state3(tuple(r), tuple(v))
    assert becomes_taut3(before, load, CABLE)
    after = taut_jerk3(before, load, PHYS)
    e_line = line_direction3(r, load)
    v_after, u_after = _v(after), load_velocity3(after, CABLE)
    # momentum along the line: M v.e (the load was at rest) = M v'.e + m u'.e
    assert BIG_M * v_after @ e_line + SMALL_M * u_after @ e_line == pytest.approx(
        BIG_M * v @ e_line, abs=1e-12
    )
    assert (u_after - v_after) @ e_line == pytest.approx(0.0, abs=1e-12)  # inelastic
    across = u_after - (u_after @ e_line) * e_line
    np.testing.assert_allclose(across, 0.0, atol=1e-12)  # across the line it stays at rest
    q, qd = after[S3.QX : S3.QZ + 1], after[S3.QDX : S3.QDZ + 1]
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)
    assert q @ qd == pytest.approx(0.0, abs=1e-12)  # a valid S3 state
    # across the line the vehicle keeps its velocity: the impulse acts along the line only
    np.testing.assert_allclose(
        v_after - (v_after @ e_line) * e_line, v - (v @ e_line) * e_line, atol=1e-12
    )


def test_in_the_x_z_plane_the_jerk_is_the_planar_one() -> None:
    load = np.array([0.5, 0.0, 0.0])
    phi = 0.4
    r = load - CABLE * np.array([math.sin(phi), 0.0, -math.cos(phi)])
    v = np.array([-0.6, 0.0, 1.2])
    after3 = taut_jerk3(state3(tuple(r), tuple(v)), load, PHYS)
    planar = taut_jerk(np.array([r[0], r[2], v[0], v[2], 0.0, 0.0]), (0.5, 0.0), PHYS)
    np.testing.assert_allclose(_v(after3)[[0, 2]], planar[2:4], atol=1e-12)
    q = after3[S3.QX : S3.QZ + 1]
    assert math.atan2(q[0], -q[2]) == pytest.approx(planar[4], abs=1e-12)
    qd_planar = planar[5] * np.array([math.cos(planar[4]), 0.0, math.sin(planar[4])])
    np.testing.assert_allclose(after3[S3.QDX : S3.QDZ + 1], qd_planar, atol=1e-12)
    assert after3[S3.Y] == 0.0 and after3[S3.VY] == 0.0


def test_touchdown_and_landing_rules() -> None:
    hanging_low = state3((0.0, 0.0, CABLE - 0.01), (0.0, 0.0, -0.2))
    assert touchdown3(hanging_low, CABLE)
    assert not touchdown3(state3((0.0, 0.0, CABLE - 0.01), (0.0, 0.0, 0.2)), CABLE)
    assert on_ground3(state3((1.0, 2.0, -0.001), (0.0, 0.0, -0.1)))
    assert not on_ground3(state3((1.0, 2.0, 0.2), (0.0, 0.0, -0.1)))


def _ground_plant() -> Plant3d:
    return Plant3d(PARAMS, load_scenario("hover"), ground_start=True)


def test_landed_nothing_moves_and_the_load_rests() -> None:
    plant = _ground_plant()
    idle = (0.0, 0.0, 0.0, 0.9 * BIG_M * G)  # below the vehicle's own weight
    plant.advance(1.0, idle)
    t = plant.truth()
    assert t.contact is Contact.LANDED and plant.steps == round(PARAMS.inner_loop.physics_rate_hz)
    np.testing.assert_array_equal(t.exact_state[:6], 0.0)
    assert t.load_m == (0.0, 0.0, 0.0) and t.tension_n == 0.0


def test_lift_off_alone_then_the_jerk_lifts_the_load() -> None:
    """Thrust above the vehicle's weight: it climbs alone at (T - M g) / M while the load
    rests; a line length up the line snaps taut and the vertical speed drops to M / (M + m) of
    what it was (momentum along the vertical line)."""
    plant = _ground_plant()
    thrust = 1.2 * (BIG_M + SMALL_M) * G
    cmd = (0.0, 0.0, 0.0, thrust)
    accel = thrust / BIG_M - G
    plant.advance_steps(1, cmd)  # lift-off is decided at the step boundary
    assert plant.truth().contact is Contact.SLACK
    climbed_from_s = plant.t_s
    for _ in range(5000):
        z_before = plant.truth().exact_state[S3.Z]
        plant.advance_steps(1, cmd)
        t = plant.truth()
        if t.contact is Contact.TAUT:
            break
        tau = plant.t_s - climbed_from_s
        assert t.exact_state[S3.VZ] == pytest.approx(accel * tau, abs=1e-9)
        assert t.load_m == (0.0, 0.0, 0.0) and t.tension_n == 0.0
    assert t.contact is Contact.TAUT and plant.jerks == 1
    assert z_before < CABLE <= t.exact_state[S3.Z]
    v_before = accel * (plant.t_s - climbed_from_s)  # the step's own integration, then the jerk
    assert t.exact_state[S3.VZ] == pytest.approx(BIG_M / (BIG_M + SMALL_M) * v_before, abs=1e-9)
    np.testing.assert_allclose(t.load_direction, (0.0, 0.0, -1.0), atol=1e-12)  # below it


def test_the_load_touches_down_then_the_vehicle_lands_level() -> None:
    plant = _ground_plant()
    plant.advance(2.0, (0.0, 0.0, 0.0, 1.2 * (BIG_M + SMALL_M) * G))  # up, load lifted
    assert plant.truth().contact is Contact.TAUT
    sink = (0.0, 0.0, 0.0, 0.8 * (BIG_M + SMALL_M) * G)
    seen = []
    for _ in range(1500):  # at most 30 s: it is down in a few
        plant.advance(0.02, sink)
        t = plant.truth()
        if not seen or seen[-1] is not t.contact:
            seen.append(t.contact)
        if t.contact is Contact.LANDED:
            break
    assert seen == [Contact.TAUT, Contact.SLACK, Contact.LANDED]
    t = plant.truth()
    assert t.exact_state[S3.Z] == 0.0 and np.all(t.exact_state[S3.VX : S3.VZ + 1] == 0.0)
    assert t.roll_rad == pytest.approx(0.0, abs=1e-12)
    assert t.theta_rad == pytest.approx(0.0, abs=1e-12)
    assert t.load_m[2] == 0.0  # resting where it touched down
