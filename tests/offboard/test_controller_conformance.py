"""Every controller in CONTROLLER_NAMES through the `offboard.controller_api` contract, on
both packaged configurations: Table I ("paper") and the tuned one ("tuned")."""

from __future__ import annotations

import math

import numpy as np
import pytest
from controller_support import compiled_controller
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from offboard.controller_api import (
    Command,
    Controller,
    ControlOutput,
    Diagnostics,
    FallbackKind,
    Reference,
    SolveStatus,
)
from offboard.controllers import CONTROLLER_NAMES, input_bounds, make_controller
from slung_load_model import NU, NX, PARAM_PRESETS, FloatArray, Params, load_params, state

pytestmark = pytest.mark.slow  # the first use compiles the NMPC (~10-20 s, then cached)


@pytest.fixture(scope="module", params=sorted(PARAM_PRESETS))
def params(request: pytest.FixtureRequest) -> Params:
    """Overrides the session's Table I parameters: every test runs on each preset."""
    return load_params(request.param)


def controller(name: str, params: Params) -> Controller:
    if name == "lqr":
        return make_controller("lqr", params)
    preset = next(n for n in PARAM_PRESETS if load_params(n) == params)
    return compiled_controller(name, preset)


def assert_bounded(params: Params, out: ControlOutput) -> None:
    u_min, u_max = input_bounds(params)
    u = out.command.as_array()
    assert np.all(np.isfinite(u))
    assert np.all(u >= u_min) and np.all(u <= u_max)


def assert_diagnostics_types(params: Params, d: Diagnostics) -> None:
    assert isinstance(d.status, SolveStatus)
    assert isinstance(d.fallback, FallbackKind)
    assert isinstance(d.solve_time_s, float) and d.solve_time_s >= 0.0
    assert isinstance(d.iterations, int) and d.iterations >= 0
    assert isinstance(d.failures_total, int) and d.failures_total >= 0
    assert isinstance(d.cost, float)
    assert isinstance(d.message, str)
    n = params.mpc.horizon_steps
    if d.predicted_states is not None:
        assert d.predicted_states.shape == (n + 1, NX)
    if d.predicted_inputs is not None:
        assert d.predicted_inputs.shape == (n, NU)
    if d.status is SolveStatus.OK:
        assert d.fallback is FallbackKind.NONE


STATES = [
    state(),
    state(phi_rad=math.radians(30.0)),
    state(x_m=1.0, z_m=-0.5, phi_rad=math.radians(-45.0), omega_rad_s=0.5),
]


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_satisfies_protocol_and_returns_bounded_commands(name: str, params: Params) -> None:
    ctrl = controller(name, params)
    assert isinstance(ctrl, Controller)
    assert ctrl.name == name
    ref = Reference.hover_at(params)
    for i, x in enumerate(STATES):
        out = ctrl.step(0.02 * i, x, ref)
        assert isinstance(out, ControlOutput) and isinstance(out.command, Command)
        assert out.diagnostics.status is SolveStatus.OK, out.diagnostics.message
        assert_bounded(params, out)
        assert_diagnostics_types(params, out.diagnostics)


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
@pytest.mark.parametrize("where", ["state", "reference_state", "reference_input", "time"])
def test_never_raises_on_nan(name: str, where: str, params: Params) -> None:
    ctrl = controller(name, params)
    x, ref, t = state(phi_rad=0.3), Reference.hover_at(params), 0.0
    if where == "state":
        x = state(phi_rad=math.nan)
    elif where == "reference_state":
        ref = Reference(state=state(x_m=math.nan), input=ref.input)
    elif where == "reference_input":
        ref = Reference(state=ref.state, input=np.array([0.0, math.nan]))
    else:
        t = math.nan
    if where == "time" and name == "lqr":
        pytest.skip("the LQR does not use time")
    out = ctrl.step(t, x, ref)
    assert out.diagnostics.status is SolveStatus.NAN
    assert out.diagnostics.fallback is not FallbackKind.NONE
    assert out.diagnostics.failures_total == 1
    assert_bounded(params, out)
    assert_diagnostics_types(params, out.diagnostics)


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_never_raises_on_malformed_state(name: str, params: Params) -> None:
    ctrl = controller(name, params)
    out = ctrl.step(0.0, np.zeros(3), Reference.hover_at(params))
    assert out.diagnostics.status is not SolveStatus.OK
    assert_bounded(params, out)


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_reset_clears_failures_and_warm_start(name: str, params: Params) -> None:
    ctrl = controller(name, params)
    ref = Reference.hover_at(params)
    x = state(phi_rad=math.radians(40.0))
    first = ctrl.step(0.0, x, ref)
    ctrl.step(0.02, state(phi_rad=math.nan), ref)
    ctrl.step(0.04, state(x_m=0.5, phi_rad=-0.2), ref)
    ctrl.reset()
    again = ctrl.step(0.0, x, ref)
    assert again.diagnostics.failures_total == 0
    # Same state, same time, no warm start: the same computation, so the same command.
    np.testing.assert_allclose(again.command.as_array(), first.command.as_array(), rtol=1e-12)


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
@settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    x=st.tuples(
        st.floats(-5, 5),
        st.floats(-3, 3),
        st.floats(-3, 3),
        st.floats(-3, 3),
        st.floats(-1.4, 1.4),
        st.floats(-3, 3),
    )
)
def test_bounded_command_for_any_finite_state(
    name: str, x: tuple[float, ...], params: Params
) -> None:
    ctrl = controller(name, params)
    xv: FloatArray = np.array(x)
    out = ctrl.step(0.0, xv, Reference.hover_at(params))
    assert_bounded(params, out)
    assert_diagnostics_types(params, out.diagnostics)
