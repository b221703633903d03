"""The online cable-length estimate (`adaptation.py`) and the NMPC that predicts with it.

The estimator is fed states of the EXACT model (the plant's dynamics), integrated at 1 ms
with RK4 and sampled at 50 Hz as the controller sees them, for a cable other than the nominal
one. Tolerances: without noise, the truncation of the central differences (relative error
(w dt)^2 / 6 for a harmonic of frequency w); with noise, four standard errors of the least
squares estimate computed from the noise and the data, plus that truncation bound.
"""

from __future__ import annotations

import hashlib
import math

import casadi as ca
import numpy as np
import pytest

from offboard.controller_api import Reference
from offboard.controllers import (
    ControllerOptionError,
    PredictiveController,
    make_controller,
    make_controller3d,
)
from offboard.controllers.adaptation import CableEstimatorSettings, CableLengthEstimator
from offboard.controllers.ocp import Ocp, build_ocp
from slung_load_model import FloatArray, ModelKind, Params, S, build_model, rk4_step

DT_S = 0.02  # the controller's period (50 Hz)
TRUE_CABLE_M = 1.95  # +30 % on the nominal 1.5 m
# The pinned serialized NLPs of Table I (sha256), recorded before the cable parameter
# existed: with adaptation off the problem must stay the paper's, bit for bit (the compiled
# library's cache key is this serialization too).
PAPER_NLP_SHA256 = {
    ModelKind.SIMPLIFIED: "b0cf68d6eaa112787904c8a314859acf3834caf164664f7344b41617b0aaae89",
    ModelKind.NO_LOAD: "d11b8cd7e6ba08a999b3864c7fa80d737dafc16bf60ec1f1629982916e6881b8",
}


def swing_flight(params: Params, cable_m: float, seconds: float) -> tuple[FloatArray, FloatArray]:
    """(t, states) at 50 Hz of the EXACT model with a `cable_m` cable: the load released at
    40 deg, the vehicle pitched back and forth (0.1 rad at 0.7 Hz) at hover thrust."""
    physics = params.replace(physics={"cable_length_m": cable_m}).physics
    step = rk4_step(build_model(ModelKind.EXACT, physics).f, 0.001, 1)
    x = np.zeros(6)
    x[S.PHI] = math.radians(40.0)
    n = round(seconds / DT_S)
    ts, xs = np.arange(n + 1) * DT_S, np.zeros((n + 1, 6))
    xs[0] = x
    for k in range(n):
        for i in range(20):
            t = k * DT_S + i * 0.001
            u = [0.1 * math.sin(2 * math.pi * 0.7 * t), physics.hover_thrust_n]
            x = np.asarray(step(x, u, np.zeros(3))).reshape(6)
        xs[k + 1] = x
    return ts, xs


def truncation_bound(params: Params, cable_m: float, harmonic: int = 1) -> float:
    """Relative error of a central difference over 2 dt of a harmonic of the coupled swing's
    frequency w = sqrt(g (M + m) / (M l)): (k w dt)^2 / 6 for the k-th harmonic. The
    open-loop swing is nearly harmonic (k = 1); in closed loop the NMPC's pitch commands put
    faster content into the vehicle's acceleration (k = 3 as the bound)."""
    ph = params.physics
    w = math.sqrt(ph.gravity_m_s2 * ph.total_mass_kg / (ph.vehicle_mass_kg * cable_m))
    return (harmonic * w * DT_S) ** 2 / 6


def test_estimate_converges_on_the_true_cable_without_noise(params: Params) -> None:
    ts, xs = swing_flight(params, TRUE_CABLE_M, 4.0)
    est = CableLengthEstimator(params.physics)
    assert est.estimate_m == params.physics.cable_length_m  # starts from the nominal
    for t, x in zip(ts, xs, strict=True):
        l_hat = est.update(float(t), x)
    assert est.updates > 100
    assert abs(l_hat - TRUE_CABLE_M) / TRUE_CABLE_M <= truncation_bound(params, TRUE_CABLE_M)


def test_estimate_with_noise_is_within_its_standard_error(params: Params) -> None:
    sigma_v, sigma_om = 0.002, 0.002  # m/s, rad/s on each sample
    ts, xs = swing_flight(params, TRUE_CABLE_M, 6.0)
    rng = np.random.default_rng(7)
    noisy = xs.copy()
    noisy[:, S.VX] += rng.normal(0, sigma_v, len(ts))
    noisy[:, S.VZ] += rng.normal(0, sigma_v, len(ts))
    noisy[:, S.OMEGA] += rng.normal(0, sigma_om, len(ts))
    est = CableLengthEstimator(params.physics, CableEstimatorSettings(forgetting=1.0))
    for t, x in zip(ts, noisy, strict=True):
        l_hat = est.update(float(t), x)
    # Least squares on theta = 1/l: residual e = n_y - theta n_h, with n_y the differenced
    # omega's noise (sigma_om sqrt(2) / 2dt) and n_h the differenced velocities' (one axis
    # each, weighted by cos / sin phi: at most sigma_v sqrt(2) / 2dt). Its standard error over
    # the samples used, sqrt(sum h^2 var e) / sum h^2, bounds the one of correlated
    # differences too (they partly cancel).
    g = params.physics.gravity_m_s2
    phi = xs[1:-1, S.PHI]
    ax = (xs[2:, S.VX] - xs[:-2, S.VX]) / (2 * DT_S)
    az = (xs[2:, S.VZ] - xs[:-2, S.VZ]) / (2 * DT_S)
    h = -((g + az) * np.sin(phi) + ax * np.cos(phi))
    h = h[np.abs(h) >= est.settings.min_regressor_m_s2]
    theta = 1 / TRUE_CABLE_M
    var_e = (sigma_om * math.sqrt(2) / (2 * DT_S)) ** 2 + (
        theta * sigma_v * math.sqrt(2) / (2 * DT_S)
    ) ** 2
    se_theta = math.sqrt(np.sum(h**2) * var_e) / np.sum(h**2)
    relative_tol = 4 * se_theta / theta + truncation_bound(params, TRUE_CABLE_M, harmonic=3)
    assert abs(l_hat - TRUE_CABLE_M) / TRUE_CABLE_M <= relative_tol
    assert relative_tol < 0.05  # the test means something: a 30 % error is far outside


def test_estimate_holds_at_rest_and_ignores_bad_samples(params: Params) -> None:
    est = CableLengthEstimator(params.physics)
    hanging = np.zeros(6)
    for k in range(100):
        est.update(k * DT_S, hanging)
    assert est.updates == 0 and est.estimate_m == params.physics.cable_length_m
    est.update(2.1, np.full(6, np.nan))
    assert est.estimate_m == params.physics.cable_length_m
    ts, xs = swing_flight(params, TRUE_CABLE_M, 1.0)
    for t, x in zip(ts, xs, strict=True):
        est.update(float(t), x)
    assert est.updates > 0 and est.estimate_m > 1.8
    est.reset()
    assert est.updates == 0 and est.estimate_m == params.physics.cable_length_m


# --- the OCP with the cable as a parameter ---------------------------------------------------
def nlp_digest(ocp: Ocp) -> str:
    f = ca.Function("nlp", [ocp.nlp["x"], ocp.nlp["p"]], [ocp.nlp["f"], ocp.nlp["g"]])
    return hashlib.sha256(f.serialize().encode()).hexdigest()


@pytest.mark.parametrize("kind", [ModelKind.SIMPLIFIED, ModelKind.NO_LOAD])
def test_table_one_nlp_is_unchanged_without_adaptation(params: Params, kind: ModelKind) -> None:
    assert nlp_digest(build_ocp(kind, params)) == PAPER_NLP_SHA256[kind]


def test_cable_parameter_at_the_nominal_length_is_the_nominal_problem() -> None:
    from slung_load_model import load_params

    tuned = load_params("tuned")  # both soft bounds on: the x bound's scaling is exercised
    plain = build_ocp(ModelKind.SIMPLIFIED, tuned)
    adapt = build_ocp(ModelKind.SIMPLIFIED, tuned, cable_parameter=True)
    assert adapt.cable_parameter and adapt.n_w == plain.n_w and adapt.n_g == plain.n_g
    rng = np.random.default_rng(3)
    w = rng.normal(0, 0.3, plain.n_w)
    x0 = np.append(rng.normal(0, 0.3, 6), 0.05)
    ref, u_ref = np.zeros(6), np.array([0.0, tuned.physics.hover_thrust_n])
    p_plain = Ocp.parameters(x0, ref, u_ref)
    nominal = tuned.physics.cable_length_m
    fg = [ca.Function("fg", [o.nlp["x"], o.nlp["p"]], [o.nlp["f"], o.nlp["g"]])
          for o in (plain, adapt)]  # fmt: skip
    f0, g0 = (np.asarray(v, dtype=float).ravel() for v in fg[0](w, p_plain))
    f1, g1 = (
        np.asarray(v, dtype=float).ravel()
        for v in fg[1](w, Ocp.parameters(x0, ref, u_ref, None, nominal))
    )
    assert f1 == pytest.approx(f0, rel=1e-12)
    np.testing.assert_allclose(g1, g0, rtol=1e-12, atol=1e-12)
    # another length changes the prediction (the swing rows) and the x bound's rows
    _, g2 = (
        np.asarray(v, dtype=float).ravel()
        for v in fg[1](w, Ocp.parameters(x0, ref, u_ref, None, 1.3 * nominal))
    )
    assert np.max(np.abs(g2 - g0)) > 1e-3


def test_nmpc_learns_the_cable_in_closed_loop_and_resets(params: Params) -> None:
    """A Table I NMPC with adaptation on the EXACT plant with a +30 % cable: after 2 s of the
    75 deg damping swing it predicts with the true length (within the truncation bound)."""
    nmpc = make_controller("nmpc", params, adapt_cable=True)
    assert isinstance(nmpc, PredictiveController)
    physics = params.replace(physics={"cable_length_m": TRUE_CABLE_M}).physics
    plant = rk4_step(build_model(ModelKind.EXACT, physics).f, 0.005, 1)
    x = np.zeros(6)
    x[S.PHI] = math.radians(75.0)
    ref = Reference.hover_at(params)
    for k in range(100):
        out = nmpc.step(k * DT_S, x, ref)
        for _ in range(4):
            x = np.asarray(plant(x, [out.command.theta_rad, out.command.thrust_n], np.zeros(3)))
            x = x.reshape(6)
    assert out.diagnostics.failures_total == 0
    assert abs(nmpc.cable_length_m - TRUE_CABLE_M) / TRUE_CABLE_M <= truncation_bound(
        params, TRUE_CABLE_M, harmonic=3
    )
    nmpc.reset()
    assert nmpc.cable_length_m == params.physics.cable_length_m


def test_adaptation_is_an_nmpc_option_only(params: Params) -> None:
    with pytest.raises(ControllerOptionError, match="adapt_cable"):
        make_controller("mpc", params, adapt_cable=True, compiled=False)
    with pytest.raises(ControllerOptionError, match="adapt_cable"):
        make_controller3d("nmpc3d", params, adapt_cable=True, compiled=False)
    with pytest.raises(ControllerOptionError, match="adapt_cable"):
        make_controller("nmpc", params, adapt_cable=1)
    # off by default: the nominal length, whatever the swing
    nmpc = make_controller("nmpc", params, compiled=False)
    assert isinstance(nmpc, PredictiveController) and nmpc.cable_estimator is None
    assert nmpc.cable_length_m == params.physics.cable_length_m


def test_robust_preset_is_the_tuned_one_with_faster_growing_swing_weights() -> None:
    from slung_load_model import load_params

    robust, tuned = load_params("robust"), load_params("tuned")
    assert robust.mpc.swing_weight_growth_per_s == 45.0
    assert robust.replace(mpc={"swing_weight_growth_per_s": 30.0}) == tuned
