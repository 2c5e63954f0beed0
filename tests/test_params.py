import math

import pytest

from hubopt.errors import InputError
from hubopt.params import MoveParams, ProcessParams


def test_defaults_are_table_1():
    p = ProcessParams()
    assert (p.stiffness_mpa, p.beta, p.pad_thickness_mm, p.disc_radius_mm) == (0.84, 0.89, 10.0, 37.5)
    assert (p.tilt_rad, p.spindle_rpm, p.preston_k) == (0.2094, 5000.0, 0.0408)
    assert (p.v_max_mm_s, p.a_max_mm_s2, p.ds_mm) == (50.0, 10.0, 1.0)
    assert p.spindle_rad_s == pytest.approx(5000 * 2 * math.pi / 60)
    assert p.dt_min_s == pytest.approx(0.02)


@pytest.mark.parametrize("field, value", [
    ("stiffness_mpa", 0.0), ("stiffness_mpa", -1.0), ("pad_thickness_mm", 0.0), ("disc_radius_mm", -3.0),
    ("v_max_mm_s", 0.0), ("a_max_mm_s2", -1.0), ("spindle_rpm", 0.0), ("tilt_rad", 0.0),
    ("tilt_rad", math.pi / 2), ("tilt_rad", 2.0), ("beta", float("nan")), ("force_n", float("nan")),
    ("ds_mm", float("inf")), ("max_over_um", -1.0), ("pad_thickness_mm", 1e300), ("disc_radius_mm", 2000.0),
    ("a_max_mm_s2", 1e300), ("v_max_mm_s", 1e300),
])
def test_bad_values_name_field_value_and_range(field, value):
    with pytest.raises(ValueError) as exc:
        ProcessParams(**{field: value})
    msg = str(exc.value)
    assert field in msg
    assert ("nan" in msg) or (repr(value) in msg)
    assert "range" in msg


def test_non_number_refused():
    with pytest.raises(InputError, match="force_n"):
        ProcessParams(force_n="12")


def test_toml_round_trip(tmp_path):
    p = ProcessParams(force_n=8.0, target_depth_um=60.0)
    m = MoveParams(start_mm=(1.0, 2.0, 3.0))
    path = tmp_path / "p.toml"
    p.to_toml(path)
    assert ProcessParams.from_toml(path) == p
    m.to_toml(path)
    assert MoveParams.from_toml(path) == m


def test_toml_units_convert_and_wrong_units_refused(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text('[process]\ndisc_radius_mm = "0.05 m"\ntilt_rad = "12 deg"\nforce_n = 10\n')
    p = ProcessParams.from_toml(path)
    assert p.disc_radius_mm == pytest.approx(50.0)
    assert p.tilt_rad == pytest.approx(12 * math.pi / 180)
    path.write_text('[process]\nforce_n = "3 kg"\n')
    with pytest.raises(InputError, match="force_n.*'kg'"):
        ProcessParams.from_toml(path)


def test_toml_unknown_key_refused(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text("[process]\nforse_n = 10\n")
    with pytest.raises(InputError, match="forse_n.*valid keys"):
        ProcessParams.from_toml(path)


def test_missing_file():
    with pytest.raises(InputError, match="not found"):
        ProcessParams.from_toml("/nonexistent/params.toml")
