"""The estimators' faster update path changes no number (issue 12: the time per update).

The Python around the compiled EKF cycle was rewritten for speed (floats instead of
3-element numpy arrays, the arguments written straight into the Function's buffers). Here
the previous code, kept verbatim as `Reference*` subclasses, and the current one replay the
same recorded flights (the closed loop's real MAVLink round trip, the 3-D plant, realistic
sensor noise, with and without a load sensor; and a planar flight), and every field of
every estimate must be bit for bit the same.
"""

from __future__ import annotations

import copy
import math
from dataclasses import fields

import casadi as ca
import numpy as np
import pytest
from closed_loop import run_closed_loop
from closed_loop3d import run_closed_loop3d

from offboard.estimation import CommandInput, Estimate, Measurement, PlanarEkf, SpatialEkf
from offboard.estimation.disturbance_gate import gated_scalar, significance_weight
from offboard.estimation.spatial import E3, NZ3, Z3, angles_of
from slung_load_model import FloatArray, Params, load_scenario
from slung_load_model.layout3d import ND3, NP3

Sample = tuple[float, Measurement, CommandInput | None]


# --- the previous code path, verbatim ------------------------------------------------------
def _old_finite_float(v: object) -> float | None:
    if v is None:
        return None
    try:
        f = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return f if np.isfinite(f) else None


def _old_finite_vector(v: object, n: int) -> FloatArray | None:
    if v is None:
        return None
    if type(v) is np.ndarray and v.shape == (n,) and v.dtype == np.float64:
        return v if np.isfinite(v).all() else None
    try:
        a = np.asarray(v, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        return None
    if a.size != n or not np.isfinite(a).all():
        return None
    return a


def _old_gated_vector(value: FloatArray, sigma: FloatArray, sigmas: float) -> FloatArray:
    v = np.asarray(value, dtype=float)
    s = np.asarray(sigma, dtype=float)
    return v * significance_weight(float(v @ v), float(np.mean(s * s)), sigmas)


class _OldBufferedStep:
    """The step called as before: CasADi's own argument conversion each call."""

    def __init__(self, fn: ca.Function) -> None:
        self.fn = fn

    def __call__(self, *args: object) -> tuple[FloatArray, FloatArray, FloatArray]:
        x, p, innovation = self.fn(*args)
        return np.array(x).ravel(), np.array(p), np.array(innovation).ravel()


class _OldBase:
    """The filter base's previous `_attitude_now`, `_noise` and `_innovations`."""

    def _attitude_now(
        self, meas: Measurement, command: CommandInput | None
    ) -> tuple[float, float, float]:
        commanded = (None, None) if command is None else (command.roll_rad, command.theta_rad)

        def pick(measured: object, last: float, cmd: object) -> float:
            v = _old_finite_float(measured)
            if v is not None:
                return v
            c = _old_finite_float(cmd)
            return c if (self._updates == 0 and c is not None) else last  # type: ignore[attr-defined]

        last = self._attitude  # type: ignore[attr-defined]
        return (
            pick(meas.roll_rad, last[0], commanded[0]),
            pick(meas.theta_rad, last[1], commanded[1]),
            pick(meas.yaw_rad, last[2], None),
        )

    def _noise(
        self, attitude: tuple[float, float, float], error: float, dt: float
    ) -> tuple[FloatArray, FloatArray]:
        me = self  # the filter (typed loosely: a mixin)
        tu = me.tuning  # type: ignore[attr-defined]
        sigma_a = (tu.thrust_sigma_n + tu.thrust_sigma_per_rad_n * error) / (
            me.params.physics.vehicle_mass_kg  # type: ignore[attr-defined]
        )
        along = sigma_a**2 * me._thrust_direction(attitude) ** 2  # type: ignore[attr-defined]
        q, r = me._q.copy(), me._r.copy()  # type: ignore[attr-defined]
        q[np.array(me.velocity_states)] += along * dt  # type: ignore[attr-defined]
        r[np.array(me.accel_measurements)] += along  # type: ignore[attr-defined]
        if not me.line.taut:  # type: ignore[attr-defined]
            q[list(me.swing_rate_states)] = me.slack_tuning.swing_process_rad_s2**2  # type: ignore[attr-defined]
        return q, r

    def _innovations(self, innov: FloatArray, mask: FloatArray) -> dict[str, float]:
        names = self.measurement_names  # type: ignore[attr-defined]
        return {names[i]: float(innov[i]) for i in range(innov.size) if mask[i]}


class ReferenceSpatialEkf(_OldBase, SpatialEkf):
    def __init__(self, params: Params) -> None:
        super().__init__(params)
        self._step = _OldBufferedStep(self.fn.step)  # type: ignore[assignment]

    def _measurement_vector(self, meas: Measurement) -> tuple[FloatArray, FloatArray]:
        z = np.zeros(NZ3)
        mask = np.zeros(NZ3)
        for part, first in ((meas.p_m, Z3.X), (meas.v_m_s, Z3.VX), (meas.accel_m_s2, Z3.AX)):
            v = _old_finite_vector(part, 3)
            if v is not None:
                z[first : first + 3] = v
                mask[first : first + 3] = 1.0
        q = _old_finite_vector(meas.load_q, 3)
        load_p = _old_finite_vector(meas.load_p_m, 3)
        if q is None and load_p is not None and mask[Z3.X]:
            q = load_p - z[Z3.X : Z3.Z + 1]
        if q is not None and float(np.linalg.norm(q)) > 1e-6:
            z[Z3.PHI_X], z[Z3.PHI_Y] = angles_of(q)
            mask[[Z3.PHI_X, Z3.PHI_Y]] = 1.0
        return z, mask

    def _record(
        self,
        t: float,
        x: FloatArray,
        sigma: FloatArray,
        updates: int,
        innovations: dict[str, float],
    ) -> Estimate:
        hover = float(x[E3.HOVER])
        k = self.tuning.disturbance_gate_sigmas
        disturbance = np.zeros(ND3)
        disturbance[0:2] = _old_gated_vector(x[E3.FX : E3.FY + 1], sigma[E3.FX : E3.FY + 1], k)
        disturbance[2] = gated_scalar(self.hover0_n - hover, float(sigma[E3.HOVER]), k)
        return Estimate(
            t_s=t,
            x=x[:NP3].copy(),
            x_sigma=sigma[:NP3].copy(),
            hover_thrust_n=hover,
            hover_thrust_sigma_n=float(sigma[E3.HOVER]),
            force_n=x[E3.FX : E3.FY + 1].copy(),
            force_sigma_n=sigma[E3.FX : E3.FY + 1].copy(),
            accel_bias_m_s2=x[E3.BX : E3.BZ + 1].copy(),
            disturbance=disturbance,
            valid=True,
            updates=updates,
            innovations=innovations,
        )


class ReferencePlanarEkf(_OldBase, PlanarEkf):
    def __init__(self, params: Params) -> None:
        super().__init__(params)
        self._step = _OldBufferedStep(self.fn.step)  # type: ignore[assignment]


# --- recording and replaying a flight ------------------------------------------------------
def _recording(cls: type[SpatialEkf] | type[PlanarEkf], params: Params, into: list[Sample]):  # type: ignore[no-untyped-def]
    class Recording(cls):  # type: ignore[valid-type, misc]
        def update(
            self, t_s: float, measurement: Measurement, command: CommandInput | None
        ) -> Estimate:
            into.append((t_s, copy.deepcopy(measurement), copy.deepcopy(command)))
            return super().update(t_s, measurement, command)  # type: ignore[no-any-return]

    return Recording(params)


def _same(a: Estimate, b: Estimate) -> str | None:
    """The first field that differs in any bit (NaN equals NaN), or None."""
    for f in fields(Estimate):
        u, v = getattr(a, f.name), getattr(b, f.name)
        if isinstance(u, np.ndarray):
            if u.shape != v.shape or u.tobytes() != v.tobytes():
                return f.name
        elif isinstance(u, float):
            if not (u == v or (math.isnan(u) and math.isnan(v))):
                return f.name
        elif isinstance(u, dict):
            if (
                list(u) != list(v)
                or np.array(list(u.values())).tobytes() != np.array(list(v.values())).tobytes()
            ):
                return f.name
        elif u != v:
            return f.name
    return None


def _replay_equal(samples: list[Sample], new: object, old: object) -> int:
    assert len(samples) > 100
    for i, (t, meas, cmd) in enumerate(samples):
        a = new.update(t, meas, cmd)  # type: ignore[attr-defined]
        b = old.update(t, meas, cmd)  # type: ignore[attr-defined]
        differs = _same(a, b)
        assert differs is None, f"update {i} (t = {t:.3f} s): {differs}: {a} != {b}"
    return len(samples)


@pytest.mark.parametrize("load_sensor", [False, True])
def test_the_3d_update_is_bit_identical_to_the_previous_code(
    params: Params, load_sensor: bool
) -> None:
    samples: list[Sample] = []
    run_closed_loop3d(
        params,
        load_scenario("damping_3d"),
        "lqr3d",
        load_source="estimate",
        sensor_noise="realistic",
        load_sensor=load_sensor,
        duration_s=8.0,
        estimator=_recording(SpatialEkf, params, samples),
    )
    # the load sensor's flight exercises the swing-angle measurements, the other not
    assert any(meas.load_q is not None for _, meas, _ in samples) == load_sensor
    n = _replay_equal(samples, SpatialEkf(params), ReferenceSpatialEkf(params))
    assert n == 401


def test_the_planar_update_is_bit_identical_to_the_previous_code(params: Params) -> None:
    samples: list[Sample] = []
    run_closed_loop(
        params,
        load_scenario("damping"),
        "lqr",
        load_source="estimate",
        sensor_noise="realistic",
        duration_s=8.0,
        estimator=_recording(PlanarEkf, params, samples),
    )
    _replay_equal(samples, PlanarEkf(params), ReferencePlanarEkf(params))
