"""Controller settings: paper defaults, and the validation the `controller/config` queryable relies on."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from control.config import (
    AdmittanceCfg,
    ControllerCfg,
    FollowerCfg,
    LeaderCfg,
    apply_updates,
)


def test_defaults_are_the_papers():
    cfg = ControllerCfg()
    # Section V-A gains and IV-B's V_default = 0.2 m/s, T about one second.
    assert (cfg.admittance.k_xy, cfg.admittance.b_xy, cfg.admittance.k_z, cfg.admittance.b_z) == (
        40.0,
        85.0,
        250.0,
        200.0,
    )
    assert cfg.follower.V_default == 0.2
    assert cfg.follower.T == 1.0
    assert cfg.primitive.T == 1.0
    assert cfg.primitive.interpolator == "critically_damped"


def test_dotted_and_bare_names_return_a_new_cfg_and_leave_the_old_one():
    cfg = ControllerCfg()
    new = apply_updates(cfg, {"admittance.k_xy": "55.5", "b_z": 180, "primitive.interpolator": "min_jerk"})
    assert new.admittance.k_xy == 55.5
    assert new.admittance.b_z == 180.0
    assert new.primitive.interpolator == "min_jerk"
    assert cfg == ControllerCfg()
    assert new.follower == cfg.follower


def test_integer_fields_take_integral_text_only():
    cfg = apply_updates(ControllerCfg(), {"mass_samples": "20"})
    assert cfg.admittance.mass_samples == 20 and isinstance(cfg.admittance.mass_samples, int)
    with pytest.raises(ValueError, match=r"^admittance\.mass_samples=.*integer"):
        apply_updates(ControllerCfg(), {"mass_samples": "2.5"})


@pytest.mark.parametrize(
    ("updates", "pattern"),
    [
        ({"admittance.k_xy": "abc"}, r"^admittance\.k_xy='abc': not a number"),
        ({"admittance.k_xy": -1.0}, r"^admittance\.k_xy=-1\.0: out of range, must be > 0"),
        ({"k_xy": 0}, r"^admittance\.k_xy=0: out of range"),
        ({"follower.V_default": "nan"}, r"^follower\.V_default='nan': not a finite number"),
        ({"follower.brake_fraction": 1.5}, r"^follower\.brake_fraction=1\.5: out of range, must be <= 1"),
        ({"admittance.k_xyz": 1.0}, r"^admittance\.k_xyz: unknown parameter"),
        ({"nope": 1.0}, r"^nope: unknown parameter"),
        ({"walk.k_c": 1.0}, r"^walk\.k_c: unknown parameter"),
        ({"T": 2.0}, r"^T: ambiguous, use one of primitive\.T, follower\.T"),
        ({"primitive.interpolator": "spline"}, r"^primitive\.interpolator='spline': must be one of"),
        ({"leader.F_stop": 10.0}, r"^leader\.F_stop=10\.0: must be > F_resist=15\.0"),
        ({"follower.v_start": 0.3}, r"^follower\.V_default=0\.2: must be > v_start=0\.3"),
        ({"admittance.k_z": True}, r"^admittance\.k_z=True: not a number"),
    ],
)
def test_errors_name_the_parameter_and_the_reason(updates, pattern):
    with pytest.raises(ValueError, match=pattern):
        apply_updates(ControllerCfg(), updates)


def test_a_bad_update_applies_none_of_the_batch():
    cfg = ControllerCfg()
    with pytest.raises(ValueError):
        apply_updates(cfg, {"admittance.k_xy": 10.0, "admittance.b_xy": -1})
    assert cfg.admittance.k_xy == 40.0


def test_direct_construction_is_validated_too():
    with pytest.raises(ValueError, match=r"^k_xy=0\.0: out of range"):
        AdmittanceCfg(k_xy=0.0)
    with pytest.raises(ValueError, match="m_default"):
        AdmittanceCfg(m_default=0.1, m_min=0.5)
    with pytest.raises(ValueError, match="F_stop"):
        LeaderCfg(F_resist=20.0, F_stop=20.0)
    with pytest.raises(ValueError, match="V_default"):
        FollowerCfg(V_default=0.04)


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_any_stiffness_is_either_accepted_as_given_or_refused_by_name(k):
    try:
        cfg = apply_updates(ControllerCfg(), {"admittance.k_z": k})
    except ValueError as e:
        assert str(e).startswith("admittance.k_z=")
        assert not (math.isfinite(k) and k > 0)
    else:
        assert math.isfinite(k) and k > 0
        assert cfg.admittance.k_z == k
