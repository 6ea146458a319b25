"""Tests of continuum_arm.model.parameters: the prototype (Sec. 4.1, 4.3, 5.1), JSON, validation."""

import dataclasses
import json
import math

import numpy as np
import pytest

from continuum_arm.model.parameters import (
    A_DEFAULT,
    ArmParameters,
    ParameterError,
    SectionParameters,
)

NAN = float("nan")
INF = float("inf")

GOOD_SECTION = dict(L0=0.15, r=0.0125, m=0.13, Kmin=1700.0, D=90.0)


def section(**overrides):
    return SectionParameters(**{**GOOD_SECTION, **overrides})


# ---------------------------------------------------------------------------------------------- prototype


def test_prototype_values_match_the_paper():
    arm = ArmParameters.prototype()
    assert arm.n_sections == 3
    assert arm.n_dof == 9
    assert [s.Kmin for s in arm.sections] == [2300.0, 1700.0, 1700.0]  # Sec. 4.3
    assert [s.D for s in arm.sections] == [110.0, 90.0, 90.0]  # Sec. 4.3
    for s in arm.sections:
        assert (s.L0, s.r, s.m) == (0.15, 0.0125, 0.13)  # Sec. 4.1
        assert (s.lmin, s.lmax) == (0.0, 0.065)  # Sec. 4.1
        assert s.joint_angle == math.pi / 3
        assert s.joint_offset == 0.008
        assert s.Ixx == s.m * s.r**2 / 2
        assert s.area == (A_DEFAULT,) * 3
    assert arm.gravity == (0.0, 0.0, -9.81)
    assert arm.Kmax == 1e6
    assert arm.mu == 2000.0
    assert arm.pressure_rate == 12.5  # Sec. 5.1
    # The straight prototype is 3 * (0.15 + 0.008) = 0.474 m long (sections and their 8 mm connectors, Sec. 4.3).
    assert sum(s.L0 + s.joint_offset for s in arm.sections) == pytest.approx(0.474, rel=1e-12)


def test_default_area_lets_the_smallest_experimental_step_extend_an_actuator():
    # The elastic force K(l) l peaks just above lmin = 0 (K = Kmin + Kmax/2 there, Sec. 4.3); the
    # 3 bar steps of Sec. 5.5-5.6 must pass that peak for the actuator to extend at all.
    from continuum_arm.model.actuation import elastic_force, pressure_to_force

    arm = ArmParameters.prototype()
    l = np.linspace(0.0, 0.01, 200_001)
    for sec in arm.sections:
        peak = elastic_force(l, sec.Kmin, arm.Kmax, arm.mu, sec.lmin, sec.lmax).max()
        assert 60.0 < peak < 80.0
        assert pressure_to_force(3.0, A_DEFAULT) > 1.1 * peak


def test_per_actuator_follows_q_order():
    arm = ArmParameters.prototype()
    np.testing.assert_array_equal(arm.per_actuator("Kmin"), [2300.0] * 3 + [1700.0] * 6)
    np.testing.assert_array_equal(arm.per_actuator("area"), [A_DEFAULT] * 9)
    with pytest.raises(ValueError, match="name = 'nope'"):
        arm.per_actuator("nope")


# ------------------------------------------------------------------------------------------------ uniform


def test_uniform_uses_distal_values():
    arm = ArmParameters.uniform(10)
    assert arm.n_sections == 10
    assert arm.n_dof == 30
    distal = ArmParameters.prototype().sections[-1]
    assert all(s == distal for s in arm.sections)
    assert arm.gravity == (0.0, 0.0, -9.81)


def test_uniform_overrides_apply_to_every_section():
    arm = ArmParameters.uniform(4, m=0.1, Kmin=1200.0)
    assert all(s.m == 0.1 and s.Kmin == 1200.0 and s.D == 90.0 for s in arm.sections)
    # Ixx follows the overridden mass.
    assert all(s.Ixx == 0.1 * 0.0125**2 / 2 for s in arm.sections)


@pytest.mark.parametrize("n", [0, -2, 2.0, True, "3"])
def test_uniform_refuses_bad_section_counts(n):
    with pytest.raises(ValueError, match="n_sections"):
        ArmParameters.uniform(n)


def test_uniform_refuses_unknown_keyword():
    with pytest.raises(TypeError, match="stiffnes"):
        ArmParameters.uniform(3, stiffnes=1.0)


def test_uniform_validates_overrides():
    with pytest.raises(ValueError, match=r"r = -0.01"):
        ArmParameters.uniform(3, r=-0.01)


# -------------------------------------------------------------------------------------------------- Ixx


def test_ixx_default_is_mass_on_actuator_circle():
    s = section(m=0.2, r=0.01)
    assert isinstance(s.Ixx, float)
    assert s.Ixx == 0.2 * 0.01**2 / 2


def test_ixx_given_is_kept():
    assert section(Ixx=3e-6).Ixx == 3e-6


def test_constructor_normalises_types():
    s = SectionParameters(L0=1, r=np.float64(0.01), m=np.int64(2), Kmin=3, D=4, area=[1e-4, 2e-4, 3e-4])
    assert all(type(getattr(s, f)) is float for f in ("L0", "r", "m", "Kmin", "D", "Ixx"))
    assert s.area == (1e-4, 2e-4, 3e-4)
    arm = ArmParameters(sections=[s, s], gravity=[0, 0, 9.81])
    assert isinstance(arm.sections, tuple) and isinstance(arm.gravity, tuple)
    assert arm.gravity == (0.0, 0.0, 9.81)
    hash(arm)  # frozen and built from tuples, so hashable
    with pytest.raises(dataclasses.FrozenInstanceError):
        arm.mu = 1.0


# ----------------------------------------------------------------------------------------------- JSON


def custom_arm():
    return ArmParameters(
        sections=[
            section(Ixx=2.5e-6, area=(1e-4, 1.1e-4, 0.0), lmin=-0.01, lmax=0.05,
                    joint_angle=-0.3, joint_offset=0.0),
            section(L0=0.2, r=0.02, m=0.3, Kmin=0.0, D=0.0),
        ],
        gravity=(0.1, -0.2, 9.81),
        Kmax=5e5,
        mu=0.0,
        pressure_rate=0.0,
    )


@pytest.mark.parametrize("make", [ArmParameters.prototype, lambda: ArmParameters.uniform(10, m=0.1), custom_arm])
def test_json_round_trip_is_exact(make, tmp_path):
    arm = make()
    path = tmp_path / "arm.json"
    arm.save_json(path)
    loaded = ArmParameters.load_json(path)
    assert loaded == arm
    assert loaded.to_dict() == arm.to_dict()
    assert ArmParameters.from_dict(json.loads(json.dumps(arm.to_dict()))) == arm


def test_json_unknown_top_level_key_is_named(tmp_path):
    d = ArmParameters.prototype().to_dict()
    d["gravty"] = [0, 0, 1]
    path = tmp_path / "arm.json"
    path.write_text(json.dumps(d))
    with pytest.raises(ValueError, match="gravty") as info:
        ArmParameters.load_json(path)
    assert str(path) in str(info.value)


def test_json_unknown_section_key_is_named():
    d = ArmParameters.prototype().to_dict()
    d["sections"][2]["Kmni"] = 1.0
    with pytest.raises(ValueError, match=r"sections\[2\]\.Kmni"):
        ArmParameters.from_dict(d)


def test_json_missing_required_key_is_named():
    d = ArmParameters.prototype().to_dict()
    del d["sections"][1]["L0"]
    with pytest.raises(ValueError, match=r"sections\[1\]\.L0: missing"):
        ArmParameters.from_dict(d)


def test_json_defaults_fill_optional_keys():
    arm = ArmParameters.from_dict({"sections": [dict(GOOD_SECTION)]})
    assert arm == ArmParameters.uniform(1)


def test_invalid_json_is_a_value_error(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        ArmParameters.load_json(path)


def test_json_nan_is_refused(tmp_path):
    path = tmp_path / "nan.json"
    d = ArmParameters.prototype().to_dict()
    d["mu"] = NAN
    path.write_text(json.dumps(d))  # Python writes NaN, which json.loads reads back
    with pytest.raises(ValueError, match="mu = nan"):
        ArmParameters.load_json(path)


# ----------------------------------------------------------------------------------------- validation

# (field, bad value, path in the message, value as shown in the message)
SECTION_CASES = [
    ("L0", 0.0, "L0", "0.0"),
    ("L0", -0.15, "L0", "-0.15"),
    ("L0", "0.15", "L0", "'0.15'"),
    ("r", -0.01, "r", "-0.01"),
    ("r", INF, "r", "inf"),
    ("m", 0, "m", "0"),
    ("m", True, "m", "True"),
    ("m", None, "m", "None"),
    ("Ixx", 0.0, "Ixx", "0.0"),
    ("Ixx", NAN, "Ixx", "nan"),
    ("Kmin", -1.0, "Kmin", "-1.0"),
    ("Kmin", NAN, "Kmin", "nan"),
    ("D", -90.0, "D", "-90.0"),
    ("D", -INF, "D", "-inf"),
    ("lmin", NAN, "lmin", "nan"),
    ("lmax", INF, "lmax", "inf"),
    ("lmin", 0.07, "lmin", "0.07"),  # lmin >= lmax
    ("lmax", 0.0, "lmin", "0.0"),  # lmin == lmax
    ("joint_angle", NAN, "joint_angle", "nan"),
    ("joint_offset", INF, "joint_offset", "inf"),
    ("joint_offset", False, "joint_offset", "False"),
    ("area", (1e-4, 1e-4), "area", "(0.0001, 0.0001)"),
    ("area", (1e-4,) * 4, "area", "(0.0001, 0.0001, 0.0001, 0.0001)"),
    ("area", 1e-4, "area", "0.0001"),
    ("area", (1e-4, -1e-4, 1e-4), "area[1]", "-0.0001"),
    ("area", (1e-4, 1e-4, NAN), "area[2]", "nan"),
    ("area", (True, 1e-4, 1e-4), "area[0]", "True"),
]


@pytest.mark.parametrize("field, value, path, shown", SECTION_CASES)
def test_section_rule_names_field_and_value(field, value, path, shown):
    with pytest.raises(ValueError) as info:
        section(**{field: value})
    assert f"{path} = {shown}: expected" in str(info.value)
    assert isinstance(info.value, ParameterError)
    assert len(info.value.problems) == 1


@pytest.mark.parametrize("field, value, path, shown", SECTION_CASES)
def test_section_rule_in_arm_names_full_path(field, value, path, shown):
    d = ArmParameters.prototype().to_dict()
    d["sections"][1][field] = value
    with pytest.raises(ValueError) as info:
        ArmParameters.from_dict(d)
    assert f"sections[1].{path} = {shown}: expected" in str(info.value)


def test_message_has_expected_wording():
    d = ArmParameters.prototype().to_dict()
    d["sections"][1]["r"] = -0.01
    with pytest.raises(ValueError, match=r"sections\[1\]\.r = -0\.01: expected a finite number > 0 \(m\)"):
        ArmParameters.from_dict(d)


ARM_CASES = [
    ("gravity", (0.0, -9.81), "gravity", "(0.0, -9.81)"),
    ("gravity", "down", "gravity", "'down'"),
    ("gravity", (0.0, 0.0, NAN), "gravity[2]", "nan"),
    ("gravity", (0.0, True, -9.81), "gravity[1]", "True"),
    ("Kmax", -1.0, "Kmax", "-1.0"),
    ("Kmax", INF, "Kmax", "inf"),
    ("Kmax", True, "Kmax", "True"),
    ("mu", NAN, "mu", "nan"),
    ("mu", -2000.0, "mu", "-2000.0"),
    ("pressure_rate", -12.5, "pressure_rate", "-12.5"),
    ("pressure_rate", INF, "pressure_rate", "inf"),
    ("sections", (), "sections", "()"),
    ("sections", ("x",), "sections[0]", "'x'"),
    ("sections", 3, "sections", "3"),
]


@pytest.mark.parametrize("field, value, path, shown", ARM_CASES)
def test_arm_rule_names_field_and_value(field, value, path, shown):
    kwargs = dict(sections=ArmParameters.prototype().sections)
    kwargs[field] = value
    with pytest.raises(ValueError) as info:
        ArmParameters(**kwargs)
    assert f"{path} = {shown}: expected" in str(info.value)


def test_all_problems_reported_together():
    d = ArmParameters.prototype().to_dict()
    d["sections"][0]["r"] = -0.01
    d["sections"][0]["D"] = NAN
    d["sections"][2]["area"] = [1e-4, 1e-4]
    d["sections"][2]["bogus"] = 1
    d["gravity"] = [0.0, 0.0, INF]
    d["pressure_rate"] = -1.0
    d["extra"] = 0
    with pytest.raises(ParameterError) as info:
        ArmParameters.from_dict(d)
    message = str(info.value)
    for needle in (
        "sections[0].r = -0.01",
        "sections[0].D = nan",
        "sections[2].area = [0.0001, 0.0001]",
        "sections[2].bogus",
        "gravity[2] = inf",
        "pressure_rate = -1.0",
        "extra",
    ):
        assert needle in message
    assert len(info.value.problems) == 7


def test_several_section_problems_in_one_constructor_call():
    with pytest.raises(ValueError) as info:
        SectionParameters(L0=NAN, r=0.0, m=-1.0, Kmin=INF, D=-1.0, lmin=1.0, lmax=0.5, area=(0, 0))
    message = str(info.value)
    for needle in ("L0 = nan", "r = 0.0", "m = -1.0", "Kmin = inf", "D = -1.0", "lmin = 1.0", "area = (0, 0)"):
        assert needle in message
    assert len(info.value.problems) == 7


def test_section_dict_round_trip_and_bad_entries():
    s = custom_arm().sections[0]
    assert SectionParameters.from_dict(s.to_dict()) == s
    with pytest.raises(ValueError, match=r"sections\[0\] = 5: expected a mapping"):
        ArmParameters.from_dict({"sections": [5]})
    with pytest.raises(ValueError, match="parameters = \\[\\]: expected a mapping"):
        ArmParameters.from_dict([])
