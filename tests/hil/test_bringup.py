"""The bring-up's pure parts (hil.bringup): the pose check names the joint and the limit, the
start pose, the move's peak speed, and the torque bound of the driver's law."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.bringup import BringUpError, JointLimit, bounded_command, check_pose, plan_move, start_pose
from hil.config import load_config
from hil.model import load_model

CFG = load_config()
LEG = load_model(CFG)
LIMITS = tuple(JointLimit(j.name, j.q_min_rad, j.q_max_rad) for j in CFG.joints)


def test_a_pose_outside_a_soft_limit_is_refused_naming_the_joint_and_the_limit():
    with pytest.raises(BringUpError, match=r"joint 'knee': q = 2\.700 rad is above q_max_rad 2\.6"):
        check_pose(LIMITS, np.array([-0.8, 2.7]))
    with pytest.raises(BringUpError, match=r"joint 'hip_pitch': q = -1\.700 rad is below q_min_rad -1\.6"):
        check_pose(LIMITS, np.array([-1.7, 1.0]))
    with pytest.raises(BringUpError, match="joint 'hip_pitch': no position read"):
        check_pose(LIMITS, np.array([np.nan, 1.0]))
    check_pose(LIMITS, np.array([-0.8, 1.6]))


@pytest.mark.parametrize("P,L_s", [((0.3, -0.68), 0.68), ((0.0, -0.45), 0.45), ((0.1, -0.2), 0.31)])
def test_the_start_pose_puts_the_foot_under_the_hip_as_far_below_as_it_is(P, L_s):
    q_a = LEG.inverse_kinematics(np.array(P))
    q_s, L = start_pose(LEG, LIMITS, q_a, CFG.lowering.rest_height_m, CFG.hop.h0_m)
    assert L == pytest.approx(L_s)
    assert LEG.foot_position(q_s) == pytest.approx([0.0, -L_s], abs=1e-9)


def test_the_move_keeps_its_peak_joint_speed():
    q0, q1 = np.array([-0.3, 1.2]), np.array([-0.823, 1.646])
    mv = plan_move(q0, q1, qdot_max=0.5, min_s=0.1, t0=2.0)
    t = np.linspace(2.0, mv.t_end, 2001)
    qdot = np.array([mv.reference(x)[1] for x in t])
    assert np.max(np.abs(qdot)) == pytest.approx(0.5, rel=1e-3)       # the longest joint at the bound
    assert mv.reference(mv.t_end)[0] == pytest.approx(q1)
    assert mv.reference(2.0)[1] == pytest.approx([0.0, 0.0], abs=1e-12)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-3, 3), min_size=2, max_size=2), st.lists(st.floats(-20, 20), min_size=2, max_size=2),
       st.lists(st.floats(-3, 3), min_size=2, max_size=2), st.lists(st.floats(-20, 20), min_size=2, max_size=2),
       st.lists(st.floats(-200, 200), min_size=2, max_size=2))
def test_the_drivers_torque_in_the_move_never_exceeds_the_bound(q_ref, qdot_ref, q_a, qdot_a, g):
    k_p, k_d, tau_max = np.array([300.0, 300.0]), np.array([12.0, 12.0]), 150.0
    q_ref, qdot_ref, q_a, qdot_a, g = map(np.array, (q_ref, qdot_ref, q_a, qdot_a, g))
    q_d, qdot_d, tau_ff = bounded_command(q_ref, qdot_ref, q_a, qdot_a, g, k_p, k_d, tau_max)
    tau = k_p * (q_d - q_a) + k_d * (qdot_d - qdot_a) + tau_ff      # the MIT law at the measured state
    assert np.all(np.abs(tau) <= tau_max + 1e-9)
    # inside the bound nothing is changed
    small = bounded_command(q_a + 0.01, qdot_a, q_a, qdot_a, np.zeros(2), k_p, k_d, tau_max)
    assert small[0] == pytest.approx(q_a + 0.01) and small[1] == pytest.approx(qdot_a)


def test_bounded_command_terms_are_the_numpy_law_bit_for_bit():
    """The plain-float bound (the tick's) gives numpy's floats, NaN where numpy gives NaN."""
    from hil.bringup import bounded_command_terms

    def numpy_law(q_ref, qdot_ref, q_a, qdot_a, g, k_p, k_d, tau_max):   # the array form it replaced
        quarter = 0.25 * tau_max
        tau_ff = np.clip(g, -quarter, quarter)
        qdot_d = qdot_a + np.clip(qdot_ref - qdot_a, -quarter / k_d, quarter / k_d)
        left = tau_max - np.abs(tau_ff) - np.abs(k_d * (qdot_d - qdot_a))
        return q_a + np.clip(q_ref - q_a, -left / k_p, left / k_p), qdot_d, tau_ff

    rng = np.random.default_rng(2)
    k_p, k_d, tau_max = np.array([300.0, 250.0]), np.array([12.0, 9.0]), 150.0
    for k in range(300):
        args = [rng.normal(0, s, 2) for s in (1.0, 10.0, 1.0, 10.0, 100.0)]
        if k % 10 == 0:
            args[k // 10 % 5][k % 2] = np.nan
        ref = [x.tolist() for x in numpy_law(*args, k_p, k_d, tau_max)]
        got = bounded_command_terms(*(tuple(x.tolist()) for x in args), (300.0, 250.0), (12.0, 9.0), tau_max)
        np.testing.assert_array_equal(got, ref)
        np.testing.assert_array_equal(bounded_command(*args, k_p, k_d, tau_max), ref)
