"""Typed gains files: both vehicles load; a bad value fails naming its file and key."""

from __future__ import annotations

import math
import re

import pytest

from offboard.config import CONFIG_DIR, ConfigError
from offboard.control.gains import load_gains
from tests.control.helpers import VEHICLES, vehicle_and_gains


@pytest.mark.parametrize("vehicle_name", VEHICLES)
def test_every_vehicle_has_valid_gains(vehicle_name):
    """GIVEN the shipped configs WHEN loaded THEN every table is typed and the limits fit the vehicle."""
    v, g = vehicle_and_gains(vehicle_name)
    assert g.vehicle_name == v.name
    assert g.limits.thrust_min_n < v.hover_thrust_n < g.limits.thrust_max_n <= g.thrust_model.thrust_max_n
    assert 0.0 < g.limits.max_tilt_rad < math.pi / 2
    assert g.se3.k_position_n_per_m.shape == (3,)


def _write_modified(tmp_path, vehicle_name, pattern, replacement):
    text = (CONFIG_DIR / "gains" / f"{vehicle_name}.toml").read_text()
    new, n = re.subn(pattern, replacement, text, count=1, flags=re.M)
    assert n == 1, pattern
    p = tmp_path / f"{vehicle_name}.toml"
    p.write_text(new)
    return p


@pytest.mark.parametrize(
    "pattern,replacement,key",
    [
        (r"^k_position_n_per_m = .*$", "k_position_n_per_m = [10.0, -1.0, 12.0]", "se3.k_position_n_per_m"),
        (r"^k_position_n_per_m = .*$", "k_position_n_per_m = [10.0, 12.0]", "se3.k_position_n_per_m"),
        (r"^position_i_1_s3 = .*$", "position_i_1_s3 = [400.0, 4.0, 6.0]", "pid.position_i_1_s3"),
        (r"^q_r_scale = .*$", "q_r_scale = 0.0", "lqr.q_r_scale"),
        (r"^kind = .*$", 'kind = "cubic"', "thrust_model.kind"),
        (r"^thrust_max_n = 14.0$", "thrust_max_n = 40.0", "limits.thrust_max_n"),
        (r"^thrust_min_n = .*$", "thrust_min_n = 6.0", "limits.thrust_min_n"),
        (r"^max_tilt_deg = .*$", "max_tilt_deg = 95.0", "limits.max_tilt_deg"),
        (r"^enabled = .*$", "enabled = 1", "hover_estimator.enabled"),
        (r"^gate_sigma = .*$", "gate_sigma = 6.0\ngate_sigmas = 3.0", "hover_estimator.gate_sigmas"),
        (r"^vehicle = .*$", 'vehicle = "px4_250"', "vehicle"),
    ],
)
def test_a_bad_value_names_the_file_and_key(tmp_path, pattern, replacement, key):
    """GIVEN a gains file with one bad value WHEN loaded THEN ConfigError names the file and the dotted key."""
    v, _ = vehicle_and_gains("hummingbird")
    path = _write_modified(tmp_path, "hummingbird", pattern, replacement)
    with pytest.raises(ConfigError) as info:
        load_gains(path, v)
    assert str(path) in str(info.value)
    assert f": {key}:" in str(info.value)


def test_unknown_gains_name_lists_the_known_ones():
    v, _ = vehicle_and_gains("hummingbird")
    with pytest.raises(ConfigError, match="hummingbird"):
        load_gains("no_such_vehicle", v)
