"""The minimum-jerk QP (eq. 4) and the hop plan (eq. 1-7)."""

import numpy as np
import pytest
import scipy.linalg as sla

from hil.hop_plan import HopParams, choose_durations, plan_hop, plan_landing
from hil.planning import Knot, PlanningError, min_jerk, quintic
from hil.planning import _structure

P = HopParams(h0=0.68, h1=0.46, h2=0.9, v1=2.0)
D = choose_durations(P)


@pytest.mark.parametrize("n", [5, 6, 7, 8, 9])
def test_fixed_p2_equals_two_closed_form_quintics(n):
    tr = min_jerk([P.P1, P.P2, P.P3], [D.descent, D.push], order=n)
    for i, (k0, k1, T) in enumerate([(P.P1, P.P2, D.descent), (P.P2, P.P3, D.push)]):
        ref = quintic(k0, k1, T)
        t = np.linspace(0, T, 51)
        seg = tr.segment(i)
        ref_z = sum(c * (t / T) ** j for j, c in enumerate(ref))
        assert np.max(np.abs(seg.evaluate(seg.t0 + t) - ref_z)) < 1e-8
        assert np.max(np.abs(tr.coeffs[i, :6] - ref)) < 1e-7
        assert np.max(np.abs(tr.coeffs[i, 6:]), initial=0.0) < 1e-7


@pytest.mark.parametrize("n", [5, 7, 9])
def test_boundary_and_continuity_conditions_hold(n):
    # P2 with only its position fixed: continuity then carries real information.
    knots = [Knot(0.68, 0.0, 0.0), Knot(0.46, None, None), Knot(0.9, 2.0, 0.0)]
    tr = min_jerk(knots, [0.44, 0.52], order=n)
    t_knot = [0.0, 0.44, 0.96]
    for knot, t in zip(knots, t_knot):
        for r, val in enumerate(knot.values()):
            if val is not None:
                assert abs(tr.evaluate(t, r) - val) < 1e-9
    for r in range(3):  # continuity at the interior knot
        left = tr.segment(0).evaluate(0.44, r)
        right = tr.segment(1).evaluate(0.44, r)
        assert abs(left - right) < 1e-9


@pytest.mark.parametrize("n", [5, 6, 8])
def test_null_space_perturbation_never_lowers_cost(n):
    knots = [Knot(0.68, 0.0, 0.0), Knot(0.46, None, 0.0), Knot(0.9, 2.0, 0.0)]
    durations = (0.44, 0.52)
    tr = min_jerk(knots, durations, order=n)
    st = _structure(n, durations, tuple(k.mask for k in knots))
    N = sla.null_space(st.A)
    assert N.shape[1] > 0
    x = tr.coeffs.ravel()
    base = tr.jerk_cost()
    rng = np.random.default_rng(0)
    for _ in range(50):
        y = x + N @ rng.normal(scale=0.05, size=N.shape[1])
        perturbed = type(tr)(durations=durations, coeffs=y.reshape(tr.coeffs.shape))
        assert perturbed.jerk_cost() >= base - 1e-9
        assert np.max(np.abs(st.A @ y - st.A @ x)) < 1e-9


def test_redundant_rows_are_handled():
    # Fully fixed P2 + continuity: 6 rows, only 3 independent at that knot.
    st = _structure(5, (D.descent, D.push), tuple(k.mask for k in (P.P1, P.P2, P.P3)))
    assert len(st.keep) < st.A.shape[0]
    # The dropped rows hold too: the solution meets every row of the paper's formulation.
    from hil.planning import _rhs
    tr = min_jerk([P.P1, P.P2, P.P3], [D.descent, D.push])
    assert np.max(np.abs(st.A @ tr.coeffs.ravel() - _rhs(st, [P.P1, P.P2, P.P3]))) < 1e-9


def test_bad_problems_name_what_is_wrong():
    with pytest.raises(PlanningError, match="n >= 5"):
        min_jerk([P.P1, P.P2], [0.4], order=4)
    with pytest.raises(PlanningError, match="need 3 knots"):
        min_jerk([P.P1, P.P2], [0.4, 0.5])
    with pytest.raises(PlanningError, match="segment 1: duration"):
        min_jerk([P.P1, P.P2, P.P3], [0.4, -0.5])
    with pytest.raises(PlanningError, match="knot 1: v must be finite"):
        min_jerk([P.P1, Knot(0.5, float("nan"), 0.0)], [0.4])
    with pytest.raises(PlanningError, match="under-constrained"):
        min_jerk([Knot(0.0, None, None), Knot(None, None, None)], [0.4])


def test_duration_rule_matches_the_stated_figures():
    assert D.descent == pytest.approx(0.44, abs=0.01)
    assert D.push == pytest.approx(0.52, abs=0.01)
    push = plan_hop(P).takeoff.segment(1)
    assert push.peak_abs_acc() == pytest.approx(6.46, abs=0.01)
    assert plan_hop(P).takeoff.segment(0).peak_abs_acc() <= push.peak_abs_acc() + 1e-6


def test_hop_plan_phases_and_apex():
    plan = plan_hop(P)
    assert P.apex_rise == pytest.approx(0.204, abs=5e-4)   # v1^2 / (2 g), not a square root
    names = [n for n, _, _ in plan.phase_spans()]
    assert names == ["stand", "descent", "push", "flight", "landing", "stand"]
    s = plan.sample(np.array([plan.t_liftoff + P.flight_s / 2]))
    assert s["z"][0] == pytest.approx(P.h2 + P.apex_rise, abs=1e-9)
    z_end, v_end, a_end, _ = plan.landing.state(plan.landing.t_end)
    assert (z_end, v_end, a_end) == pytest.approx((P.h0, 0.0, 0.0), abs=1e-9)


def test_landing_replans_from_a_measured_state():
    start = Knot(0.89, -1.93, 8.0)
    tr = plan_landing(P, D, t0=2.0, start=start)
    assert tr.state(2.0)[:3] == pytest.approx((0.89, -1.93, 8.0), abs=1e-9)
    assert tr.state(tr.t_end)[:3] == pytest.approx((P.h0, 0.0, 0.0), abs=1e-9)


def test_state_matches_vectorised_evaluate():
    tr = plan_hop(P).takeoff
    for t in np.linspace(tr.t0, tr.t_end, 37):
        assert tr.state(t) == pytest.approx(tuple(float(tr.evaluate(t, r)) for r in range(4)), abs=1e-9)


def test_state_at_the_knots_and_outside_the_span():
    """At an interior knot the next segment's start; before t0 and after t_end held at the ends."""
    tr = plan_hop(P).takeoff
    knot = tr.t0 + tr.durations[0]
    assert tr.state(knot) == tuple(tr.segment(1).state(knot))
    assert tr.state(tr.t0 - 1.0) == tr.state(tr.t0)
    assert tr.state(tr.t_end + 1.0) == tr.state(tr.t_end) == tr.segment(1).state(tr.segment(1).t_end)
    assert tr.t_end == tr.t0 + sum(tr.durations) and tr.duration == sum(tr.durations)
