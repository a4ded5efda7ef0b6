"""Motion primitives of Section IV-A: eq. (9) and minimum-jerk interpolation, CVP sequences."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.config import PrimitiveCfg
from control.primitives import CvpSequence, Interpolator, Primitive, omega0_from_T
from protocol.vocabulary import PrimitiveKind

CRIT = PrimitiveCfg(interpolator="critically_damped")
MINJERK = PrimitiveCfg(interpolator="min_jerk")


def run(interp, dt, n):
    """(t, x_d, v_d, a_d, X) after each of n steps."""
    rows = []
    for i in range(n):
        interp.step(dt)
        rows.append(((i + 1) * dt, interp.x_d, interp.v_d, interp.a_d, interp.X))
    return np.array(rows).T


@given(T=st.floats(0.05, 20.0), f=st.floats(0.5, 0.9999))
def test_omega0_puts_the_step_response_at_the_settle_fraction_at_T(T, f):
    w = omega0_from_T(T, f)
    assert 1.0 - (1.0 + w * T) * math.exp(-w * T) == pytest.approx(f, rel=1e-12)


def test_omega0_for_99_percent():
    # (1 + u) e^{-u} = 0.01 has u = 6.6384 (to the printed digits).
    assert omega0_from_T(1.0, 0.99) == pytest.approx(6.6384, abs=1e-4)


@pytest.mark.parametrize("dt", [0.001, 0.005, 0.01, 0.0137])
def test_eq9_step_response_and_its_integral_match_the_closed_form(dt):
    V, x_start, T = 0.2, 0.3, 1.0
    interp = Interpolator(CRIT, x_d=x_start)
    interp.set_target(V, T)
    t, x_d, v_d, a_d, X = run(interp, dt, int(3.0 / dt))
    w = omega0_from_T(T, CRIT.settle_fraction)
    E = np.exp(-w * t)
    np.testing.assert_allclose(v_d, V * (1 - (1 + w * t) * E), atol=1e-12)
    np.testing.assert_allclose(a_d, V * w * w * t * E, atol=1e-11)
    # ∫0^t V(1 - (1 + w s) e^{-w s}) ds = V t - V (2 (1 - e^{-w t}) - w t e^{-w t}) / w
    np.testing.assert_allclose(x_d, x_start + V * t - V * (2 * (1 - E) - w * t * E) / w, atol=1e-12)
    np.testing.assert_allclose(X, x_start + V * t, atol=1e-12)


def test_eq9_reaches_the_settle_fraction_at_T():
    interp = Interpolator(CRIT)
    interp.set_target(-0.3, 2.0)
    run(interp, 0.01, 200)
    assert interp.v_d == pytest.approx(-0.3 * CRIT.settle_fraction, rel=1e-9)


@pytest.mark.parametrize("T", [1.0, 0.7, 2.5])
def test_min_jerk_reaches_V_in_exactly_T_with_zero_acceleration_at_the_ends(T):
    V, dt = 0.25, 0.001
    interp = Interpolator(MINJERK, x_d=1.0)
    interp.set_target(V, T)
    assert interp.a_d == 0.0
    n = round(T / dt)
    t, x_d, v_d, a_d, _ = run(interp, dt, n + 500)
    s = t[:n] / T
    # Minimum jerk from rest with the end position free: v_d = V (3 s² - 2 s³).
    np.testing.assert_allclose(v_d[:n], V * (3 * s**2 - 2 * s**3), atol=1e-12)
    np.testing.assert_allclose(x_d[:n], 1.0 + V * T * (s**3 - s**4 / 2), atol=1e-12)
    assert a_d[0] == pytest.approx(0.0, abs=6 * V / T**2 * dt)  # a_d = 6 V t (1 - s) / T², from 0
    assert v_d[n - 1] == pytest.approx(V, abs=1e-12)
    assert a_d[n - 1] == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_array_equal(v_d[n:], V)
    np.testing.assert_array_equal(a_d[n:], 0.0)
    np.testing.assert_allclose(np.diff(x_d[n - 1 :]), V * dt, atol=1e-12)


def test_min_jerk_from_a_moving_state_meets_the_end_conditions():
    interp = Interpolator(MINJERK)
    interp.reset(0.0, v_d=0.1, a_d=0.4)
    interp.set_target(-0.2, 1.5)
    run(interp, 0.01, 150)
    assert interp.v_d == pytest.approx(-0.2, abs=1e-12)
    assert interp.a_d == pytest.approx(0.0, abs=1e-12)


@settings(deadline=None, max_examples=50)
@given(
    kind=st.sampled_from(["critically_damped", "min_jerk"]),
    V1=st.floats(-0.5, 0.5),
    V2=st.floats(-0.5, 0.5),
    t_switch=st.floats(0.02, 1.5),
    T=st.floats(0.3, 2.0),
)
def test_early_interruption_keeps_x_d_v_d_a_d_continuous(kind, V1, V2, t_switch, T):
    # A new V at any time restarts from the current state: the per-step changes stay within what
    # the bounded derivatives allow (|a_d| ≤ 3 V/T-ish, |jerk| ≤ (ω0² + 6/T²)·|ΔV|-ish).
    dt = 0.002
    interp = Interpolator(PrimitiveCfg(interpolator=kind))
    interp.set_target(V1, T)
    rows = [(interp.x_d, interp.v_d, interp.a_d)]
    for i in range(int(3 * T / dt)):
        if abs(i * dt - t_switch) < dt / 2:
            interp.set_target(V2, T)
        interp.step(dt)
        rows.append((interp.x_d, interp.v_d, interp.a_d))
    x_d, v_d, a_d = np.array(rows).T
    w = omega0_from_T(T, 0.99)
    dV = abs(V1) + abs(V2)
    a_max = dV * max(w / math.e, 1.5 / T) * 2
    jerk_max = dV * (w * w + 6 / T**2) * 2
    assert np.max(np.abs(np.diff(x_d))) <= 2 * 0.5 * dt + 1e-12  # |v_d| ≤ 2·max|V|
    assert np.max(np.abs(np.diff(v_d))) <= a_max * dt + 1e-12
    assert np.max(np.abs(np.diff(a_d))) <= jerk_max * dt + 1e-12


def test_same_target_is_a_noop():
    interp = Interpolator(MINJERK)
    interp.set_target(0.2, 1.0)
    run(interp, 0.01, 30)
    before = (interp.x_d, interp.v_d, interp.a_d)
    interp.set_target(0.2, 3.0)  # same V: the transition goes on with its T
    run(interp, 0.01, 70)
    assert before != (interp.x_d, interp.v_d, interp.a_d)
    assert interp.v_d == pytest.approx(0.2, abs=1e-9)


def test_X_is_the_integral_of_V_and_x_d_catches_it_after_a_stop():
    # Up to V and back to 0: the lag ∫ (V - v_d) built up by the first transition is given back by
    # the second (same linear response, opposite step), so x_d ends on X.
    interp = Interpolator(CRIT)
    interp.set_target(0.2, 1.0)
    run(interp, 0.01, 300)
    interp.set_target(0.0, 1.0)
    run(interp, 0.01, 500)
    assert interp.X == pytest.approx(0.2 * 3.0, abs=1e-12)
    assert interp.x_d == pytest.approx(interp.X, abs=1e-9)


SEQ_CFG = PrimitiveCfg()


def test_sequence_duration_and_typed_kinds():
    seq = CvpSequence((Primitive("change", 0.2, 1.0), Primitive("stay", 0.2, 3.0), Primitive("change", 0.0, 1.5)),
                      (0.0, 1.0, 0.0)).validate(SEQ_CFG)
    assert seq.primitives[1] == Primitive(PrimitiveKind.STAY, 0.2, 3.0)
    assert seq.primitives[1].kind is PrimitiveKind.STAY
    assert seq.axis == (0.0, 1.0, 0.0)
    assert seq.duration == pytest.approx(5.5)


primitive_st = st.builds(
    Primitive,
    kind=st.sampled_from(["change", "stay"]),
    V=st.floats(-SEQ_CFG.V_max, SEQ_CFG.V_max),
    T=st.floats(1e-3, SEQ_CFG.T_max),
)


@given(
    prims=st.lists(primitive_st, min_size=1, max_size=20),
    axis=st.none() | st.tuples(*[st.floats(0.1, 1.0)] * 3),
)
def test_valid_sequences_are_accepted_unchanged(prims, axis):
    seq = CvpSequence(tuple(prims), axis)
    assert seq.validate(SEQ_CFG) == seq


@pytest.mark.parametrize(
    ("primitives", "axis", "pattern"),
    [
        ((), None, r"^primitives: empty"),
        ((("jump", 0.2, 1.0),), None, r"^primitives\[0\]\.kind='jump'"),
        ((("stay", float("nan"), 1.0),), None, r"^primitives\[0\]\.V=nan: not a finite"),
        ((("stay", "fast", 1.0),), None, r"^primitives\[0\]\.V='fast': not a finite"),
        ((("stay", 2.0, 1.0),), None, r"^primitives\[0\]\.V=2\.0: out of range"),
        ((("stay", 0.1, 0.0),), None, r"^primitives\[0\]\.T=0\.0: out of range"),
        ((("stay", 0.1, 1e4),), None, r"^primitives\[0\]\.T=10000\.0: out of range"),
        ((("stay", 0.1, 1.0),), (0.0, 0.0, 0.0), r"^axis=.*nonzero"),
        ((("stay", 0.1, 1.0),), (1.0, 0.0), r"^axis=.*3 finite"),
    ],
)
def test_invalid_sequences_are_refused_naming_the_field(primitives, axis, pattern):
    with pytest.raises(ValueError, match=pattern):
        CvpSequence(tuple(Primitive(*p) for p in primitives), axis).validate(SEQ_CFG)


def test_sequence_length_limit():
    cfg = PrimitiveCfg(max_primitives=3)
    with pytest.raises(ValueError, match=r"^primitives: 4 primitives, at most 3"):
        CvpSequence((Primitive("stay", 0.0, 1.0),) * 4).validate(cfg)
