"""Eq. 8-11 as pure functions, the Kalman torque estimate, and the hop state machine's logic."""

import numpy as np
import pytest

from hil.config import G, load_config
from hil.control import (Gains, LegData, LegReference, compliant_step, force_from_torque, force_loop,
                         impedance_force, joint_torque, position_loop)
from hil.estimation import TorqueKalman, driver_law, driver_law_torque
from hil.model import load_model


@pytest.fixture(scope="module")
def leg():
    return load_model(load_config())


def test_eq11_sign_a_short_leg_pushes_harder():
    """docs/design.md's check: a leg shorter than planned has P_a,z > P_d,z, so F_z grows."""
    K_p, K_d = np.array([2000.0, 15000.0]), np.array([100.0, 1000.0])
    P_d, V = np.array([0.0, -0.68]), np.zeros(2)
    F_nominal = impedance_force(P_d, V, P_d, V, 0.0, K_p, K_d, 97.0, stance=True)
    F_short = impedance_force(np.array([0.0, -0.66]), V, P_d, V, 0.0, K_p, K_d, 97.0, stance=True)
    assert F_nominal == pytest.approx([0.0, 97.0 * G])
    assert F_short[1] > F_nominal[1]
    # damping acts on the velocity error, not the absolute velocity
    F_moving = impedance_force(P_d, np.array([0.0, -1.0]), P_d, np.array([0.0, -1.0]), 0.0, K_p, K_d, 97.0, True)
    assert F_moving == pytest.approx(F_nominal)
    # no gravity feed-forward with the foot in the air
    assert impedance_force(P_d, V, P_d, V, 3.0, K_p, K_d, 97.0, stance=False) == pytest.approx([0.0, 0.0])


def test_joint_torques_push_the_body_up(leg):
    """tau_d = -J^T F extends the knee for an upward F (negative knee torque in our URDF),
    and force_from_torque inverts it."""
    q = leg.inverse_kinematics(np.array([0.0, -0.68]))
    J = leg.foot_jacobian(q)
    F = np.array([0.0, 1000.0])
    tau = joint_torque(J, F)
    assert tau[1] < 0
    assert force_from_torque(J, tau) == pytest.approx(F)
    g = leg.gravity_torques(q)
    assert force_from_torque(J, joint_torque(J, F, g), g) == pytest.approx(F)


def test_eq8_eq9_signs():
    tau_d, tau_hat = np.array([10.0, -300.0]), np.array([8.0, -280.0])
    # the actual torque falls short: the force loop asks for more, in the same direction
    tau_f = force_loop(tau_d, tau_hat, 0.5)
    assert tau_f == pytest.approx([11.0, -310.0])
    # the joint lags its target: the position loop pulls it forward
    tau_q = position_loop(np.array([1.0, 1.0]), np.zeros(2), np.array([0.9, 1.1]), np.zeros(2),
                          np.array([100.0, 100.0]), np.array([2.0, 2.0]))
    assert tau_q == pytest.approx([10.0, -10.0])


def _data(leg, q, qdot=np.zeros(2), tau_hat=np.zeros(2)):
    J = leg.foot_jacobian(q)
    return LegData(0.0, q, qdot, tau_hat, tau_hat, leg.foot_position(q), J @ qdot, J,
                   np.ones(2, bool), leg.gravity_torques(q))


def test_compliant_step_maps_onto_one_mit_frame_and_torque_mode(leg):
    q = leg.inverse_kinematics(np.array([0.0, -0.68]))
    gains = Gains(K_p=np.array([2000.0, 15000.0]), K_d=np.array([100.0, 1000.0]), k_pr=0.3,
                  k_pq=np.array([80.0, 80.0]), k_dq=np.array([4.0, 4.0]))
    ref = LegReference(P_d=np.array([0.0, -0.68]), V_d=np.zeros(2), a_d=0.0, stance=True)
    q_d = q + np.array([0.01, -0.02])
    cmd = compliant_step(_data(leg, q), ref, q_d, np.zeros(2), gains, 97.0)
    assert cmd.k_pq == pytest.approx([80.0, 80.0]) and cmd.q_d == pytest.approx(q_d)
    assert cmd.tau_ff == pytest.approx(force_loop(cmd.tau_d, np.zeros(2), 0.3))
    tm = compliant_step(_data(leg, q), ref, q_d, np.zeros(2),
                        Gains(gains.K_p, gains.K_d, gains.k_pr, gains.k_pq, gains.k_dq, torque_mode=True), 97.0)
    assert tm.k_pq == pytest.approx([0.0, 0.0]) and tm.k_dq == pytest.approx([0.0, 0.0])
    assert tm.tau_ff == pytest.approx(cmd.tau_ff + 80.0 * (q_d - q))


def test_kalman_tracks_a_lagged_noisy_torque():
    rng = np.random.default_rng(7)
    dt, lag, n = 1e-3, 4e-4, 2
    kf = TorqueKalman(n, dt, lag, process_noise_Nm=3.0, measurement_noise_Nm=6.0)
    kf.reset(np.zeros(n))
    tau = np.zeros(n)
    errs, raw = [], []
    for k in range(3000):
        tau_model = np.array([50 * np.sin(k * dt * 6), -300 - 200 * np.sin(k * dt * 3)])
        a = np.exp(-dt / lag)
        tau = a * tau + (1 - a) * tau_model + rng.normal(0, 1.0, n)   # the model is not exact
        meas = tau + rng.normal(0, 6.0, n)
        est = kf.step(tau_model, meas, np.ones(n, bool))
        errs.append(est - tau)
        raw.append(meas - tau)
    rms_est = np.sqrt(np.mean(np.square(errs[100:]), axis=0))
    rms_raw = np.sqrt(np.mean(np.square(raw[100:]), axis=0))
    assert np.all(rms_est < 0.6 * rms_raw)


def test_kalman_skips_missing_readings():
    kf = TorqueKalman(2, 1e-3, 4e-4, 3.0, 6.0)
    kf.reset(np.array([0.0, 0.0]))
    est = kf.step(np.array([10.0, 10.0]), np.array([1000.0, 10.0]), np.array([False, True]))
    assert abs(est[0] - 10.0) < 1.0   # the missing (absurd) reading did not pull joint 0
    assert driver_law(1.0, 0.0, 5.0, 100.0, 2.0, 0.9, 1.0) == pytest.approx(100 * 0.1 - 2.0 + 5.0)
    assert driver_law_torque((1.0, 0.0), (0.0, 0.0), (5.0, 1.0), (100.0, 0.0), (2.0, 0.0), (0.9, 0.0), (1.0, 0.0)) == \
        pytest.approx((100 * 0.1 - 2.0 + 5.0, 1.0))


def test_scalar_kalman_equals_filterpy():
    rng = np.random.default_rng(11)
    a = TorqueKalman(2, 1e-3, 4e-4, 3.0, 6.0, implementation="scalar")
    b = TorqueKalman(2, 1e-3, 4e-4, 3.0, 6.0, implementation="filterpy")
    a.reset(np.array([1.0, -300.0]))
    b.reset(np.array([1.0, -300.0]))
    for k in range(500):
        u = rng.normal([0.0, -300.0], 50.0)
        z = u + rng.normal(0.0, 6.0, 2)
        fresh = np.ones(2, bool)
        assert a.step(u, z, fresh) == pytest.approx(b.step(u, z, fresh), abs=1e-9)
    # a missing reading: filterpy's huge-R update and the scalar skip agree closely
    fresh = np.array([True, False])
    assert a.step(u, z, fresh) == pytest.approx(b.step(u, z, fresh), abs=1e-6)


def test_critical_joint_damping_damps_the_leg_critically(leg):
    """K_z = ((J K_q^-1 J^T)^-1)_zz; k_dq = 2 sqrt(m / K_z) k_pq gives c_z = 2 sqrt(K_z m)."""
    from hil.control import critical_joint_damping, foot_stiffness, vertical_damping_ratio

    J = leg.foot_jacobian(leg.inverse_kinematics(np.array([0.0, -0.90])))
    k_pq = np.array([4000.0, 2500.0])
    K = foot_stiffness(J, k_pq)
    assert K == pytest.approx(np.linalg.inv(J @ np.diag(1 / k_pq) @ J.T))
    k_dq = critical_joint_damping(J, k_pq, 97.0)
    assert foot_stiffness(J, k_dq)[1, 1] == pytest.approx(2 * np.sqrt(K[1, 1] * 97.0))
    assert vertical_damping_ratio(J, k_pq, k_dq, 97.0) == pytest.approx(1.0)
    assert vertical_damping_ratio(J, k_pq, k_dq / 2, 97.0) == pytest.approx(0.5)


def test_stiff_buffered_damping_of_the_default_leg_is_capped_at_kd_max(leg):
    """243 N*m*s/rad would damp the 97 kg on the leg critically at touchdown; the joints allow 150."""
    from hil.hop import buffered_damping_from_config, controller_from_config

    cfg = load_config()
    bd = buffered_damping_from_config(cfg, leg)
    assert bd.critical == pytest.approx([242.8, 242.8], abs=0.1)
    assert bd.k_dq == pytest.approx([150.0, 150.0]) and bd.capped
    assert bd.zeta == pytest.approx(150.0 / 242.85, rel=1e-3)
    ctrl = controller_from_config(cfg, leg, mode="stiff-buffered")
    assert ctrl.buffered and ctrl.buffered_k_dq == pytest.approx([150.0, 150.0])
    assert not controller_from_config(cfg, leg, mode="stiff").buffered


def test_stiff_buffered_damping_override(leg):
    import dataclasses

    from hil.config import ConfigError
    from hil.hop import buffered_damping_from_config

    cfg = load_config()
    with_kd = lambda kd: dataclasses.replace(  # noqa: E731
        cfg, stiff=cfg.stiff.model_copy(update={"buffered_k_dq_Nm_s_per_rad": kd}))
    bd = buffered_damping_from_config(with_kd((100.0, 120.0)), leg)
    assert bd.k_dq == pytest.approx([100.0, 120.0]) and not bd.capped
    with pytest.raises(ConfigError, match="exceeds its kd_max"):
        buffered_damping_from_config(with_kd((100.0, 151.0)), leg)
    with pytest.raises(ConfigError, match="expected 2 values"):
        buffered_damping_from_config(with_kd((100.0,)), leg)


def test_plain_float_terms_are_the_array_equations_bit_for_bit(leg):
    """Each equation's *_terms twin (plain floats, the tick's) gives the very floats of its array
    form: eq. 11 and -J^T F + g as numpy writes them (its matrix product included), eq. 8, 9."""
    from hil.control import (force_from_torque_terms, force_loop_terms, impedance_force_terms,
                             joint_torque_terms, position_loop_terms, solve2)

    rng = np.random.default_rng(9)
    for _ in range(200):
        q = leg.inverse_kinematics(np.array([rng.uniform(-0.2, 0.2), -rng.uniform(0.4, 0.9)]))
        J = leg.foot_jacobian(q)
        Jt = tuple(map(tuple, J.tolist()))
        P_a, V_a, P_d, V_d, K_p, K_d, F, g, tau, q_d, qdot_d, qdot = (rng.normal(0, s, 2) for s in (
            0.5, 2.0, 0.5, 2.0, 1e4, 1e3, 1e3, 50.0, 500.0, 1.0, 5.0, 5.0))
        a_d, m, k_pr = rng.normal(0, 9.0), 97.0, 0.3
        pairs = lambda *xs: [tuple(x.tolist()) for x in xs]  # noqa: E731
        for stance in (True, False):
            F_np = K_p * (P_a - P_d) + K_d * (V_a - V_d)
            if stance:
                F_np[1] += m * (G + a_d)
            assert impedance_force_terms(*pairs(P_a, V_a, P_d, V_d), a_d, *pairs(K_p, K_d), m, stance) == tuple(F_np.tolist())
            assert impedance_force(P_a, V_a, P_d, V_d, a_d, K_p, K_d, m, stance).tolist() == F_np.tolist()
        for g_np, g_t in ((g, tuple(g.tolist())), (0.0, (0.0, 0.0))):
            ref = (-J.T @ F + g_np).tolist()
            assert joint_torque_terms(Jt, tuple(F.tolist()), g_t) == tuple(ref)
            assert joint_torque(J, F, g_np).tolist() == ref
            ref = (-solve2(J.T, tau - g_np)).tolist()
            assert force_from_torque_terms(Jt, tuple(tau.tolist()), g_t) == tuple(ref)
            assert force_from_torque(J, tau, g_np).tolist() == ref
        ref = (F + k_pr * (F - tau)).tolist()
        assert force_loop_terms(*pairs(F, tau), k_pr) == tuple(ref) and force_loop(F, tau, k_pr).tolist() == ref
        ref = (K_p * (q_d - q) + K_d * (qdot_d - qdot)).tolist()
        assert position_loop_terms(*pairs(q_d, qdot_d, q, qdot, K_p, K_d)) == tuple(ref)
        assert position_loop(q_d, qdot_d, q, qdot, K_p, K_d).tolist() == ref


def test_compliant_step_gives_the_same_floats_for_tuples_and_arrays(leg):
    from hil.control import stiff_step

    gains = Gains(K_p=np.array([2000.0, 15000.0]), K_d=np.array([100.0, 1000.0]), k_pr=0.3,
                  k_pq=np.array([80.0, 80.0]), k_dq=np.array([4.0, 4.0]))
    assert gains.K_p == (2000.0, 15000.0) and isinstance(gains.k_pr, float)   # kept as floats
    q = leg.inverse_kinematics(np.array([0.0, -0.68]))
    qdot, tau_hat = np.array([0.3, -0.5]), np.array([20.0, -400.0])
    arr = _data(leg, q, qdot, tau_hat)
    tup = LegData(0.0, *(tuple(x.tolist()) for x in (q, qdot, tau_hat, tau_hat, arr.P_a, arr.V_a)),
                  tuple(map(tuple, arr.J.tolist())), [True, True], tuple(arr.g.tolist()))
    q_d, qdot_d = q + np.array([0.01, -0.02]), np.array([0.1, 0.2])
    for stance in (True, False):
        ref = LegReference(P_d=(0.0, -0.69), V_d=(0.0, 0.1), a_d=1.5, stance=stance)
        for g in (gains, Gains(gains.K_p, gains.K_d, gains.k_pr, gains.k_pq, gains.k_dq, torque_mode=True)):
            a = compliant_step(arr, ref, q_d, qdot_d, g, 97.0)
            b = compliant_step(tup, ref, tuple(q_d.tolist()), tuple(qdot_d.tolist()), g, 97.0)
            for f in ("q_d", "qdot_d", "tau_ff", "k_pq", "k_dq", "tau_d", "F"):
                assert np.asarray(getattr(a, f)).tolist() == list(getattr(b, f)), f
        a = stiff_step(arr, ref, q_d, qdot_d, (300.0, 300.0), (9.0, 9.0), 97.0)
        b = stiff_step(tup, ref, tuple(q_d.tolist()), tuple(qdot_d.tolist()), (300.0, 300.0), (9.0, 9.0), 97.0)
        assert a.tau_ff == b.tau_ff and a.F == b.F and b.F == ((0.0, 97.0 * (G + 1.5)) if stance else (0.0, 0.0))


def test_saturate_cuts_the_feed_forward_as_np_clip_and_counts(leg):
    import math

    from hil.control import LegCommand
    from hil.hop import controller_from_config

    ctrl = controller_from_config(load_config(), leg)
    tau_max = ctrl.tau_max.tolist()
    cmd = lambda tau: LegCommand((0.0, 1.0), (0.0, 0.0), tau, (80.0, 80.0), (4.0, 4.0), tau, (0.0, 0.0))  # noqa: E731
    inside = cmd((0.5 * tau_max[0], -tau_max[1]))
    assert ctrl.saturate(inside) is inside and ctrl.torque_saturated == 0
    for tau in ((2.0 * tau_max[0], -3.0 * tau_max[1]), (math.nan, 10.0), (-math.inf, 0.5 * tau_max[1])):
        got = ctrl.saturate(cmd(tau)).tau_ff
        np.testing.assert_array_equal(got, np.clip(tau, -ctrl.tau_max, ctrl.tau_max))
        assert isinstance(got, tuple)
    assert ctrl.torque_saturated == 3
