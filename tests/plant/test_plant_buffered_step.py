"""The plant's chunk called through numpy buffers equals the previous, converting call.

`PlantPhysics` runs a control period's physics steps as one CasADi Function (`mapaccum` of the
model's RK4 step). It used to call it with numpy arrays converted to CasADi matrices and back
(`fn(x0, u, d_in, d_out)` then `.full()`); it now calls the same Function through a
`FunctionBuffer` (`plant_sim.buffered_call.BufferedCall`). The same evaluation, so the
trajectory must be the same bit for bit, not just within round-off.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from plant_sim.buffered_call import BufferedCall
from plant_sim.physics import NXP, PlantPhysics
from slung_load_model import Params, load_scenario


class ConvertingPlant:
    """The previous stepping, kept as the reference: the chunk Function called with numpy
    arguments (CasADi converts them to matrices), the results converted back with `.full()`,
    the disturbance rows built with `np.tile`."""

    def __init__(self, plant: PlantPhysics) -> None:
        self.plant = plant  # its parameters, scenario and state at construction
        self.xp = plant._xp.copy()
        self.steps = 0

    def advance_steps(self, n: int, theta_cmd_rad: float, thrust_cmd_n: float) -> None:
        p = self.plant
        t = (self.steps + np.arange(n + 1, dtype=np.float64)) * p.dt_s
        d = np.tile(p._base_disturbance, (n + 1, 1))
        for start, end in p._gust_windows:
            for i in np.nonzero((t >= start) & (t <= end))[0]:
                d[i] = p.scenario.disturbance.at(float(t[i]))
        d = d.T
        u = np.repeat(np.array([[theta_cmd_rad], [thrust_cmd_n]]), n, axis=1)
        fn = p._fn.chunk(n).function  # the Function the plant calls through its buffers
        traj_dm, ys_dm = fn(self.xp, u, d[:, :n], d[:, 1:])
        self.traj, self.ys = traj_dm.full(), ys_dm.full()
        self.xp = self.traj[:, -1].copy()
        self.steps += n


def _commands(k: int) -> tuple[float, float]:
    """A pitch and thrust sequence that swings the load and saturates the rotors at times."""
    return 0.6 * math.sin(k / 9.0) * math.cos(k / 23.0), 49.05 + 25.0 * math.sin(k / 5.0)


@pytest.mark.parametrize("scenario_name", ["damping", "disturbance"])
def test_buffered_plant_equals_the_converting_call_over_a_flight(
    params: Params, scenario_name: str
) -> None:
    """30 s of 50 Hz control periods (20 physics steps each), plus uneven chunks: the state,
    the outputs (thrust, tension, rotor speeds) and the disturbance equal bit for bit."""
    scenario = load_scenario(scenario_name)  # "disturbance": gusts inside the flight
    plant = PlantPhysics(params, scenario)
    reference = ConvertingPlant(plant)
    periods = [20] * 1500 + [7, 13, 1, 250, 3]
    for k, n in enumerate(periods):
        cmd = _commands(k)
        plant.advance_steps(n, *cmd)
        reference.advance_steps(n, *cmd)
        truth = plant.truth()
        assert np.array_equal(truth.state, reference.xp[:6]), f"period {k}"
        assert truth.theta_rad == reference.xp[6]
        y = reference.ys[:, -1]
        assert (truth.thrust_n, truth.tension_n) == (y[0], y[1])
        assert truth.rotor_speeds_rad_s == tuple(y[2:6])
    assert plant.steps == reference.steps == 30_000 + 274
    assert abs(plant.truth().phi_rad) > 0.01  # the flight did swing the load


def test_buffered_chunk_keeps_the_decimated_truth_samples(params: Params) -> None:
    """With truth samples on (the plant process's ground-truth log), every sample of the
    buffered plant is the converting call's column at that step."""
    scenario = load_scenario("damping")
    plant = PlantPhysics(params, scenario, truth_rate_hz=250.0)
    reference = ConvertingPlant(plant)
    samples = []
    for k in range(100):
        cmd = _commands(k)
        plant.advance_steps(20, *cmd)
        reference.advance_steps(20, *cmd)
        got = plant.drain_samples()
        steps = [20 * k + c for c in (4, 8, 12, 16, 20)]
        assert [s.t_s for s in got] == pytest.approx([i * 1e-3 for i in steps])
        for s, col in zip(got, (3, 7, 11, 15, 19), strict=True):
            assert np.array_equal(s.state, reference.traj[:6, col])
            assert s.thrust_n == reference.ys[0, col]
        samples += got
    assert len(samples) == 500


def test_buffered_call_equals_the_function_and_returns_fresh_arrays() -> None:
    x = ca.SX.sym("x", 3)
    m = ca.SX.sym("m", 2, 4)
    outs = [ca.sin(x) * ca.sum1(ca.vec(m)), m * x[0] + 1.0, ca.mtimes(m.T, x[:2])]
    fn = ca.Function("f", [x, m], outs)
    call = BufferedCall(fn)
    rng = np.random.default_rng(3)
    first = None
    for _ in range(20):
        xv, mv = rng.normal(size=3), rng.normal(size=(2, 4))
        got = call(xv, mv)
        want = [r.full() for r in fn(xv, mv)]
        assert [g.shape for g in got] == [(3, 1), (2, 4), (4, 1)]
        for g, w in zip(got, want, strict=True):
            assert np.array_equal(g, w)
        if first is None:
            first = (got, [w.copy() for w in want])
    assert first is not None  # a later call does not overwrite an earlier result
    for g, w in zip(*first, strict=True):
        assert np.array_equal(g, w)


def test_buffered_call_refuses_wrong_arguments_and_sparse_functions() -> None:
    x = ca.SX.sym("x", 2)
    call = BufferedCall(ca.Function("f", [x], [2.0 * x]))
    with pytest.raises(TypeError, match="1 arguments, got 2"):
        call(np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError):
        call(np.zeros(3))  # the wrong size never reaches the Function
    sparse = ca.Function("g", [x], [ca.diag(x)])  # a 2x2 output with 2 non-zeros
    with pytest.raises(ValueError, match="output 0 is not dense"):
        BufferedCall(sparse)


def test_plant_chunks_are_buffered(params: Params) -> None:
    """What the plant calls is a BufferedCall of a (NXP x n) trajectory Function."""
    plant = PlantPhysics(params, load_scenario("hover"))
    chunk = plant._fn.chunk(20)
    assert isinstance(chunk, BufferedCall)
    assert chunk.function.size_out(0) == (NXP, 20)
