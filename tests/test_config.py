"""Tests of offboard.config: bundled vehicles, the mixer of eq. (3), and bad-file errors.

Every bad value must fail with a ConfigError whose message names the file and the
key. Bad files are written to ``tmp_path`` by editing the text of a bundled file one
line at a time, so each case differs from a valid file in exactly one way.
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from offboard.config import CONFIG_DIR, ConfigError, VehicleParams, load_vehicle

HUMMINGBIRD = CONFIG_DIR / "vehicles" / "hummingbird.toml"
PX4_250 = CONFIG_DIR / "vehicles" / "px4_250.toml"


# --- the bundled vehicles -----------------------------------------------------


@pytest.mark.parametrize("name", ["hummingbird", "px4_250"])
def test_bundled_vehicles_load(name):
    """GIVEN a bundled vehicle name WHEN loaded by name and by path THEN both give the same typed values."""
    by_name = load_vehicle(name)
    by_path = load_vehicle(CONFIG_DIR / "vehicles" / f"{name}.toml")
    assert isinstance(by_name, VehicleParams)
    assert by_name.name == name
    assert by_name.mass_kg == by_path.mass_kg
    assert len(by_name.rotors) == 4
    assert by_name.inertia_kg_m2.shape == (3, 3)
    assert by_name.thrust_min_n > 0.0
    assert by_name.hover_thrust_n < by_name.thrust_max_n <= by_name.rotor_thrust_max_total_n
    assert 0.0 < by_name.max_tilt_rad <= math.pi / 2
    assert by_name.sources, "every number should say where it comes from"


def test_hummingbird_numbers():
    """GIVEN the Hummingbird file WHEN loaded THEN the values are the paper's ref. [6] ones, in SI."""
    v = load_vehicle("hummingbird")
    assert v.mass_kg == 0.5
    np.testing.assert_array_equal(v.inertia_kg_m2, np.diag([2.32e-3, 2.32e-3, 4.00e-3]))
    assert v.arm_length_m == tomllib.loads(HUMMINGBIRD.read_text())["arm_length_m"]
    # k_F = 6.11e-8 N/rpm^2 in ref. [6]; 1 rpm = 2 pi / 60 rad/s.
    assert v.k_f == pytest.approx(6.11e-8 / (2 * math.pi / 60) ** 2, rel=1e-4)
    assert v.k_m == pytest.approx(1.5e-9 / (2 * math.pi / 60) ** 2, rel=1e-4)
    assert v.max_tilt_rad == pytest.approx(math.radians(60.0))
    assert v.gravity_m_s2 == pytest.approx(9.80665)


def test_plus_mixer_is_eq3_literally():
    """GIVEN the plus-layout Hummingbird WHEN its mixer is built THEN it is the matrix of eq. (3)."""
    v = load_vehicle("hummingbird")
    kf, km, l = v.k_f, v.k_m, v.arm_length_m
    eq3 = np.array(
        [
            [kf, kf, kf, kf],
            [0.0, l * kf, 0.0, -l * kf],
            [-l * kf, 0.0, l * kf, 0.0],
            [km, -km, km, -km],
        ]
    )
    np.testing.assert_allclose(v.mixer, eq3, rtol=1e-15, atol=0.0)


def test_px4_quad_x_rotor_order_and_spin():
    """GIVEN the PX4 quad-x vehicle WHEN loaded THEN the rotors are in PX4's order
    (1 front-right, 2 rear-left, 3 front-left, 4 rear-right, FLU: front +x, left +y)
    and rotors 1, 2 spin CCW seen from above, so their reaction moment is -k_m w^2 about +z."""
    v = load_vehicle("px4_250")
    a = v.arm_length_m / math.sqrt(2.0)
    expected_xy = [(a, -a), (-a, a), (a, a), (-a, -a)]
    for rotor, (x, y) in zip(v.rotors, expected_xy):
        np.testing.assert_allclose(rotor.position_flu_m[:2], (x, y), atol=1e-15)
        assert math.hypot(*rotor.position_flu_m[:2]) == pytest.approx(v.arm_length_m)
    assert [r.yaw_moment_sign for r in v.rotors] == [-1, -1, +1, +1]


def test_px4_quad_x_mixer_signs_mean_what_they_say():
    """GIVEN the quad-x mixer WHEN each moment row is read THEN a positive roll moment (about
    +x forward, right wing down) comes from the left rotors (2, 3), a positive pitch moment
    (about +y left, nose down) from the rear rotors (2, 4), and a positive yaw moment
    (about +z, CCW) from the CW-spinning rotors (3, 4)."""
    M = load_vehicle("px4_250").mixer
    np.testing.assert_array_equal(np.sign(M[0]), [1, 1, 1, 1])
    np.testing.assert_array_equal(np.sign(M[1]), [-1, 1, 1, -1])
    np.testing.assert_array_equal(np.sign(M[2]), [-1, 1, -1, 1])
    np.testing.assert_array_equal(np.sign(M[3]), [-1, -1, 1, 1])
    assert abs(np.linalg.det(M)) > 0.0


def test_rotor_thrust_max_total():
    """GIVEN a vehicle WHEN asked for the full-speed thrust THEN it is 4 k_f w_max^2 (eq. 1)."""
    v = load_vehicle("hummingbird")
    assert v.rotor_thrust_max_total_n == pytest.approx(4 * 5.5717e-6 * 816.81**2)


def test_unknown_vehicle_name_lists_the_known_ones():
    """GIVEN a name that is not a bundled vehicle WHEN loaded THEN the error lists the known names."""
    with pytest.raises(ConfigError, match="hummingbird"):
        load_vehicle("no_such_quad")


# --- bad files ----------------------------------------------------------------


def write_variant(tmp_path: Path, edit, source: Path = HUMMINGBIRD) -> Path:
    """Copy ``source`` to tmp_path after ``edit(text) -> text``; the edit must change something."""
    text = source.read_text()
    new = edit(text)
    assert new != text, "the edit did not apply"
    path = tmp_path / "vehicle.toml"
    path.write_text(new)
    return path


def set_line(key: str, value: str):
    """An edit that replaces the top-level ``key = ...`` line (first occurrence)."""
    return lambda text: re.sub(rf"(?m)^{re.escape(key)}\s*=.*$", f"{key} = {value}", text, count=1)


def delete_line(key: str):
    return lambda text: re.sub(rf"(?m)^{re.escape(key)}\s*=.*\n", "", text, count=1)


def expect_error(path: Path, key: str, *fragments: str) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        load_vehicle(path)
    message = str(info.value)
    assert str(path) in message, message
    assert f"{key}:" in message, message
    for fragment in fragments:
        assert fragment in message, message
    return info.value


@pytest.mark.parametrize("key", ["name", "mass_kg", "inertia_diag_kg_m2", "k_f_n_per_rad_s2", "thrust_max_n", "layout"])
def test_missing_key(tmp_path, key):
    """GIVEN a vehicle file without a required key WHEN loaded THEN ConfigError names the key."""
    expect_error(write_variant(tmp_path, delete_line(key)), key, "missing")


@pytest.mark.parametrize(
    "key, value",
    [
        ("mass_kg", '"heavy"'),
        ("mass_kg", "true"),
        ("name", "42"),
        ("layout", '"hexa"'),
        ("inertia_diag_kg_m2", "0.002"),
        ("inertia_diag_kg_m2", '[2.32e-3, "a", 4.0e-3]'),
        ("max_tilt_deg", "[60.0]"),
    ],
)
def test_wrong_type(tmp_path, key, value):
    """GIVEN a value of the wrong type WHEN loaded THEN ConfigError names the key."""
    expect_error(write_variant(tmp_path, set_line(key, value)), key)


@pytest.mark.parametrize(
    "key, value",
    [("mass_kg", "nan"), ("k_f_n_per_rad_s2", "inf"), ("inertia_diag_kg_m2", "[nan, 2.32e-3, 4.0e-3]")],
)
def test_nan_and_inf(tmp_path, key, value):
    """GIVEN NaN or inf (valid TOML) WHEN loaded THEN ConfigError names the key (no NaN gets through)."""
    expect_error(write_variant(tmp_path, set_line(key, value)), key)


@pytest.mark.parametrize("value", ["-0.5", "0.0", "0"])
def test_non_positive_mass(tmp_path, value):
    """GIVEN a mass <= 0 WHEN loaded THEN ConfigError names mass_kg and the bound."""
    expect_error(write_variant(tmp_path, set_line("mass_kg", value)), "mass_kg", "minimum")


def test_thrust_max_above_what_rotors_give(tmp_path):
    """GIVEN thrust_max_n above 4 k_f w_max^2 (14.87 N for the Hummingbird) WHEN loaded
    THEN ConfigError names thrust_max_n and the rotors' limit."""
    expect_error(write_variant(tmp_path, set_line("thrust_max_n", "15.0")), "thrust_max_n", "14.8")


def test_thrust_max_that_cannot_lift(tmp_path):
    """GIVEN thrust_max_n below the hover thrust m g WHEN loaded THEN ConfigError names thrust_max_n."""
    expect_error(write_variant(tmp_path, set_line("thrust_max_n", "4.0")), "thrust_max_n", "cannot lift")


@pytest.mark.parametrize("value", ["0.0", "-1.0", "6.0"])
def test_thrust_min_out_of_range(tmp_path, value):
    """GIVEN thrust_min_n (eps of §VI) <= 0 or above hover WHEN loaded THEN ConfigError names it."""
    expect_error(write_variant(tmp_path, set_line("thrust_min_n", value)), "thrust_min_n")


def test_rotor_speed_min_above_max(tmp_path):
    """GIVEN w_min >= w_max WHEN loaded THEN ConfigError names rotor_speed_min_rad_s."""
    expect_error(write_variant(tmp_path, set_line("rotor_speed_min_rad_s", "900.0")), "rotor_speed_min_rad_s")


def test_unknown_key(tmp_path):
    """GIVEN a typo'd extra key WHEN loaded THEN ConfigError names it (a typo must not become a default)."""
    path = write_variant(tmp_path, lambda t: t.replace("mass_kg = 0.5", "mass_kg = 0.5\nmas_kg = 0.5", 1))
    expect_error(path, "mas_kg", "unknown key")


def test_unknown_key_with_a_standard_layout(tmp_path):
    """GIVEN a rotor table while layout is "plus" WHEN loaded THEN ConfigError: rotors is unknown there."""
    path = write_variant(
        tmp_path,
        lambda t: t.replace("[sources]", "[[rotors]]\nposition_flu_m = [0.1, 0.0, 0.0]\nyaw_moment_sign = 1\n\n[sources]"),
    )
    expect_error(path, "rotors", "unknown key")


def test_sources_entry_must_be_text(tmp_path):
    """GIVEN a non-string entry in [sources] WHEN loaded THEN ConfigError names sources.<key>."""
    path = write_variant(tmp_path, lambda t: t.replace('max_tilt_deg = "chosen operating limit"', "max_tilt_deg = 3"))
    expect_error(path, "sources.max_tilt_deg")


@pytest.mark.parametrize("value", ["[2.32e-3, 2.32e-3]", "[2.32e-3, 2.32e-3, 4.0e-3, 1.0]", "[]"])
def test_wrong_vector_length(tmp_path, value):
    """GIVEN inertia_diag_kg_m2 with other than 3 numbers WHEN loaded THEN ConfigError names it and says 3."""
    expect_error(write_variant(tmp_path, set_line("inertia_diag_kg_m2", value)), "inertia_diag_kg_m2", "expected 3")


def test_inertia_that_no_rigid_body_has(tmp_path):
    """GIVEN principal moments violating the triangle inequality WHEN loaded THEN ConfigError names them."""
    path = write_variant(tmp_path, set_line("inertia_diag_kg_m2", "[1.0e-3, 1.0e-3, 4.0e-3]"))
    expect_error(path, "inertia_diag_kg_m2", "triangle")


ARM = tomllib.loads(HUMMINGBIRD.read_text())["arm_length_m"]
CUSTOM_ROTORS = f"""
[[rotors]]
position_flu_m = [{ARM!r}, 0.0, 0.0]
yaw_moment_sign = 1
[[rotors]]
position_flu_m = [0.0, {ARM!r}, 0.0]
yaw_moment_sign = -1
[[rotors]]
position_flu_m = [{-ARM!r}, 0.0, 0.0]
yaw_moment_sign = 1
[[rotors]]
position_flu_m = [0.0, {-ARM!r}, 0.0]
yaw_moment_sign = -1

[sources]"""


def custom(text: str) -> str:
    return text.replace('layout = "plus"', 'layout = "custom"').replace("[sources]", CUSTOM_ROTORS)


def test_custom_layout_equal_to_plus_gives_eq3(tmp_path):
    """GIVEN a custom layout spelling out the plus geometry WHEN loaded THEN its mixer is the plus mixer."""
    v = load_vehicle(write_variant(tmp_path, custom))
    np.testing.assert_allclose(v.mixer, load_vehicle("hummingbird").mixer, rtol=1e-15)


def test_custom_rotor_vector_length_names_the_rotor(tmp_path):
    """GIVEN rotor 2's position with 2 numbers WHEN loaded THEN the key is rotors[2].position_flu_m."""
    path = write_variant(
        tmp_path, lambda t: custom(t).replace(f"position_flu_m = [{-ARM!r}, 0.0, 0.0]", "position_flu_m = [-0.1, 0.0]")
    )
    expect_error(path, "rotors[2].position_flu_m", "expected 3")


def test_custom_rotor_spin_sign_zero(tmp_path):
    """GIVEN a rotor with yaw_moment_sign 0 WHEN loaded THEN ConfigError names rotors[0].yaw_moment_sign."""
    path = write_variant(tmp_path, lambda t: custom(t).replace("yaw_moment_sign = 1", "yaw_moment_sign = 0", 1))
    expect_error(path, "rotors[0].yaw_moment_sign")


def test_custom_needs_four_rotors(tmp_path):
    """GIVEN a custom layout with 3 rotors WHEN loaded THEN ConfigError names rotors."""
    three = CUSTOM_ROTORS.replace(f"[[rotors]]\nposition_flu_m = [0.0, {-ARM!r}, 0.0]\nyaw_moment_sign = -1\n", "")
    path = write_variant(tmp_path, lambda t: t.replace('layout = "plus"', 'layout = "custom"').replace("[sources]", three))
    expect_error(path, "rotors", "4 rotors")


def test_not_toml(tmp_path):
    """GIVEN a file that is not TOML WHEN loaded THEN ConfigError names the file."""
    path = tmp_path / "broken.toml"
    path.write_text("mass_kg = = 1\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_vehicle(path)
