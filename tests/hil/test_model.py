"""Kinematics closed forms against Pinocchio, and the planned take-off's joint torques."""

import numpy as np
import pytest

from hil.config import DEFAULT_CONFIG, load_config
from hil.hop_plan import HopParams, plan_hop
from hil.model import ReachError, load_model


@pytest.fixture(scope="module")
def leg():
    return load_model(load_config())


def test_default_leg(leg):
    assert leg.joint_names == ("hip_pitch", "knee")
    assert (leg.l1_m, leg.l2_m) == pytest.approx((0.5, 0.5))
    assert leg.mass_kg == pytest.approx(97.0)


def test_closed_forms_match_pinocchio(leg):
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform([-1.5, 0.1], [0.5, 2.6])
        assert leg.foot_position(q) == pytest.approx(leg.foot_position_pin(q), abs=1e-12)
        assert leg.foot_jacobian(q) == pytest.approx(leg.foot_jacobian_pin(q), abs=1e-12)


def test_inverse_kinematics_round_trip_and_reach(leg):
    for P in ([0.0, -0.68], [0.1, -0.5], [-0.2, -0.9]):
        q = leg.inverse_kinematics(np.array(P))
        assert q[1] > 0  # knee bent forward
        assert leg.foot_position(q) == pytest.approx(P, abs=1e-12)
    q = leg.inverse_kinematics(np.array([0.0, -0.68]))
    assert q[0] == pytest.approx(-q[1] / 2)  # foot under the hip
    with pytest.raises(ReachError, match="out of reach"):
        leg.inverse_kinematics(np.array([0.0, -1.01]))


def test_static_stance_matches_minus_JT_F(leg):
    """docs/design.md eq. 11: tau_d = -J^T F with F the ground reaction the leg must produce."""
    q = leg.inverse_kinematics(np.array([0.0, -0.68]))
    tau_id = leg.stance_torques(np.array([0.68]), np.array([0.0]), np.array([0.0]))[0]
    # With the whole mass as m in eq. 11 the sign and size agree; the links' own weight acts
    # partly below the knee, hence the 2 %.
    F = np.array([0.0, leg.mass_kg * 9.81])
    tau = -leg.foot_jacobian(q).T @ F
    assert tau_id[1] == pytest.approx(tau[1], rel=0.02)
    assert tau[1] < 0  # the knee extends against the body's weight


def test_planned_takeoff_torques_match_the_paper(leg):
    plan = plan_hop(HopParams.from_config(load_config().hop))
    t = np.arange(plan.takeoff.t0, plan.takeoff.t_end, 0.001)
    tau = leg.stance_torques(*(plan.takeoff.evaluate(t, r) for r in range(3)))
    knee, hip = np.max(np.abs(tau[:, 1])), np.max(np.abs(tau[:, 0]))
    assert knee == pytest.approx(680.0, rel=0.10)
    assert hip < knee / 10


def test_gravity_torques_of_a_hanging_leg_are_zero_when_straight(leg):
    assert leg.gravity_torques(np.array([0.0, 0.0])) == pytest.approx([0.0, 0.0], abs=1e-9)
    assert abs(leg.gravity_torques(np.array([0.5, 0.0]))[0]) > 1.0


def test_gravity_closed_form_is_pinocchios():
    """g(q) in closed form (hil.model.gravity_closed_form) against Pinocchio's generalized
    gravity: the controller's leg and the emulator's own (other masses and centres of mass)."""
    from sim_backend.plant_model import plant_urdf

    cfg = load_config()
    rng = np.random.default_rng(3)
    for leg in (load_model(cfg), load_model(cfg, plant_urdf(cfg))):
        assert leg._g_coeffs is not None
        for q in rng.uniform(-3.0, 3.0, (50, 2)):
            np.testing.assert_allclose(leg.gravity_torques(q), leg.gravity_torques_pin(q), rtol=1e-12, atol=1e-10)


def test_gravity_of_a_one_joint_stand_comes_from_pinocchio():
    leg = load_model(load_config(DEFAULT_CONFIG.parent / "stand_ak80-9.toml"))
    assert leg._g_coeffs is None           # not a 2-link chain: no closed form
    q = np.array([0.4])
    np.testing.assert_array_equal(leg.gravity_torques(q), leg.gravity_torques_pin(q))


def test_joint_reference_is_ik_and_the_inverse_jacobian(leg):
    from hil.control import solve2

    rng = np.random.default_rng(4)
    for _ in range(50):
        P = np.array([rng.uniform(-0.2, 0.2), -rng.uniform(0.35, 0.75)])
        V = rng.uniform(-2.0, 2.0, 2)
        q, qdot = leg.joint_reference(P, V)
        np.testing.assert_allclose(q, leg.inverse_kinematics(P), rtol=0, atol=1e-15)
        np.testing.assert_allclose(qdot, solve2(leg.foot_jacobian(q), V), rtol=1e-12, atol=1e-12)


def test_leg_state_is_the_array_kinematics_bit_for_bit(leg):
    """leg_state (plain floats, the loop's call) gives the same floats as foot_position,
    J @ qdot, foot_jacobian and gravity_torques, and the Pinocchio g(q) without a closed form."""
    import dataclasses

    rng = np.random.default_rng(5)
    no_closed_form = dataclasses.replace(leg)
    object.__setattr__(no_closed_form, "_g_coeffs", None)
    for _ in range(200):
        q = tuple(rng.uniform([-1.5, 0.1], [0.5, 2.6]).tolist())
        qdot = tuple(rng.uniform(-8.0, 8.0, 2).tolist())
        P_a, V_a, J, g = leg.leg_state(q, qdot)
        J_arr = leg.foot_jacobian(np.array(q))
        assert P_a == tuple(leg.foot_position(np.array(q)).tolist())
        assert J == tuple(map(tuple, J_arr.tolist()))
        assert V_a == tuple((J_arr @ np.array(qdot)).tolist())
        assert g == tuple(leg.gravity_torques(np.array(q)).tolist())
        assert all(isinstance(x, float) for x in (*P_a, *V_a, *J[0], *J[1], *g))
        assert no_closed_form.leg_state(q, qdot)[3] == tuple(leg.gravity_torques_pin(np.array(q)).tolist())


def test_plain_float_kinematics_are_the_array_ones(leg):
    from hil.model import foot_position, foot_position_terms, inverse_kinematics, inverse_kinematics_terms

    for P in ((0.0, -0.68), (0.1, -0.5), (-0.2, -0.9)):
        q = inverse_kinematics_terms(leg.l1_m, leg.l2_m, *P)
        assert q == tuple(inverse_kinematics(leg.l1_m, leg.l2_m, *P).tolist())
        assert foot_position_terms(leg.l1_m, leg.l2_m, *q) == tuple(foot_position(leg.l1_m, leg.l2_m, *q).tolist())
        assert leg.foot_position_terms(q) == pytest.approx(P, abs=1e-12)
    with pytest.raises(ReachError, match="out of reach"):
        inverse_kinematics_terms(leg.l1_m, leg.l2_m, 0.0, -1.01)
