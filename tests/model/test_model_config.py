"""Parameter and scenario files: defaults load, bad input names the key and the range."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from slung_load_model import ConfigError, Params, S, load_params, load_scenario, scenario_names
from slung_load_model.params import DEFAULT_PARAMS_FILE


def test_table_one_defaults(params: Params) -> None:
    assert params.physics.vehicle_mass_kg == 4.0
    assert params.physics.load_mass_kg == 1.0
    assert params.physics.cable_length_m == 1.5
    assert params.physics.swing_damping_per_s == 0.1
    assert params.mpc.horizon_steps == 15
    assert params.mpc.horizon_s == pytest.approx(5.0)
    assert params.mpc.q_diag == (10.0, 10.0, 1e-9, 1e-9, 25.0, 1e-9)
    assert params.mpc.r_diag == (1.0, 0.1)
    assert params.thrust_min_n == pytest.approx(0.4 * 4 * 9.81)
    assert params.thrust_max_n == pytest.approx(1.6 * 4 * 9.81)
    assert params.limits.pitch_limit_rad == pytest.approx(math.pi / 4)


def test_rotor_limits_cover_the_thrust_range(params: Params) -> None:
    a = params.airframe
    four_b = 4 * a.rotor_thrust_coeff_n_s2
    assert four_b * a.rotor_speed_min_rad_s**2 <= params.thrust_min_n
    assert four_b * a.rotor_speed_max_rad_s**2 >= params.thrust_max_n


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "p.toml"
    p.write_text(text)
    return p


def test_unknown_key_is_named(tmp_path: Path) -> None:
    text = DEFAULT_PARAMS_FILE.read_text().replace(
        "load_mass_kg = 1.0", "load_mass_kg = 1.0\nload_mas_kg = 2.0"
    )
    with pytest.raises(ConfigError, match=r"load_mas_kg.*allowed keys"):
        load_params(_write(tmp_path, text))


def test_out_of_range_value_names_key_and_range(tmp_path: Path) -> None:
    text = DEFAULT_PARAMS_FILE.read_text().replace("cable_length_m = 1.5", "cable_length_m = -1")
    with pytest.raises(ConfigError, match=r"cable_length_m = -1.*allowed \[0.01, 100.0\]"):
        load_params(_write(tmp_path, text))


def test_wrong_type_and_nan_are_rejected(tmp_path: Path) -> None:
    text = DEFAULT_PARAMS_FILE.read_text().replace("cable_length_m = 1.5", 'cable_length_m = "x"')
    with pytest.raises(ConfigError, match="cable_length_m: expected a number"):
        load_params(_write(tmp_path, text))
    text = DEFAULT_PARAMS_FILE.read_text().replace("cable_length_m = 1.5", "cable_length_m = nan")
    with pytest.raises(ConfigError, match="out of range"):
        load_params(_write(tmp_path, text))


def test_missing_section_and_bad_toml(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="missing required key"):
        load_params(_write(tmp_path, "[physics]\n"))
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_params(_write(tmp_path, "[physics\n"))


def test_replace_validates(params: Params) -> None:
    assert params.replace(physics={"swing_damping_per_s": 0.0}).physics.swing_damping_per_s == 0
    with pytest.raises(ConfigError, match="swing_damping_per_s"):
        params.replace(physics={"swing_damping_per_s": -1.0})


def test_packaged_scenarios() -> None:
    assert scenario_names() == [
        "damping", "damping_3d", "disturbance", "figure8", "hover", "mass_step", "step",
        "step_10m", "step_3d", "wind_3d", "wind_steady", "wind_steady_3d", "wind_steady_7n",
    ]  # fmt: skip
    damping = load_scenario("damping")
    assert damping.initial_state[S.PHI] == pytest.approx(math.radians(75))
    step = load_scenario("step")
    assert step.reference_at(0.99) == (0.0, 0.0)
    assert step.reference_at(1.0) == (2.0, 0.0)
    assert (step.metric_window.start_s, step.metric_window.end_s) == (1.0, 6.0)
    dist = load_scenario("disturbance")
    assert dist.disturbance.at(0.5).tolist() == [-3.5, -1.0, 0.25]
    assert dist.disturbance.at(1.5).tolist() == pytest.approx([-7.5, -3.0, 0.5])


def test_bad_scenario_is_explained(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"unknown scenario 'nope'.*damping"):
        load_scenario("nope")
    p = tmp_path / "s.toml"
    p.write_text(
        'name = "s"\nduration_s = 5\n[[reference]]\nt_s = 0\nx_m = 0\nz_m = 0\n'
        "[initial_state]\nphi_rad = 1\n"
    )
    with pytest.raises(ConfigError, match=r"phi_rad.*allowed keys are.*phi_deg"):
        load_scenario(p)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"\xff\xfe[physics]\n", "not UTF-8 text"),
        (b"[physics\n", "not valid TOML"),
    ],
)
def test_an_unreadable_params_file_is_a_config_error_naming_it(
    tmp_path: Path, content: bytes, message: str
) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_bytes(content)
    with pytest.raises(ConfigError, match=message) as info:
        load_params(bad)
    assert str(bad) in str(info.value)


def test_a_directory_given_as_a_params_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="is a directory"):
        load_params(tmp_path)
