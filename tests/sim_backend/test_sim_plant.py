"""Physics sanity of the emulated leg (sim_backend.plant): no CAN, explicit dt only."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from sim_helpers import variant

from hil.config import G
from sim_backend.plant import Plant, gravity_torques
from sim_backend.config import emulator_config


def test_starts_held_standing_in_the_ik_pose(leg_cfg):
    p = Plant(leg_cfg)
    assert p.held and p.z == leg_cfg.hop.h0_m
    foot = p.foot_position()
    assert abs(foot[0]) < 1e-9 and abs(foot[2]) < 1e-9   # foot under the hip, on the ground
    assert p.q_joint == pytest.approx(list(p.leg.inverse_kinematics(np.array([0.0, -leg_cfg.hop.h0_m]))))


def test_free_fall_matches_g(leg_cfg):
    p = Plant(leg_cfg, hold=False)
    z0 = 1.6
    p.set_state(z0, p.q_joint, [0.0, 0.0])
    n, dt = 1500, p.dt_s                       # 0.3 s: the foot stays in the air
    for _ in range(n):
        p.step([0.0, 0.0])
    assert not p.contact
    t = n * dt
    # semi-implicit Euler is exact for constant acceleration up to its O(dt) offset:
    # z_n = z0 - g dt^2 n (n + 1) / 2, v_n = -g n dt
    assert p.z == pytest.approx(z0 - G * dt * dt * n * (n + 1) / 2, abs=1e-9)
    assert p.zdot == pytest.approx(-G * t, abs=1e-9)
    assert p.z == pytest.approx(z0 - 0.5 * G * t * t, abs=G * dt * t)
    assert p.qdot_joint == pytest.approx([0.0, 0.0], abs=1e-9)   # no internal forces in free fall


def test_rig_held_leg_with_gravity_compensation_stands_still(leg_cfg):
    p = Plant(leg_cfg)
    q0 = [-0.8, 2.2]                           # foot in the air
    p.set_state(None, q0, [0.0, 0.0])
    assert p.foot_position()[2] > 0.05
    tau = gravity_torques(p)
    assert max(abs(t) for t in tau) > 1.0      # gravity really acts on this pose
    for _ in range(5000):
        p.step(tau)
    assert p.q_joint == pytest.approx(q0, abs=1e-9)
    assert p.qdot_joint == pytest.approx([0.0, 0.0], abs=1e-9)
    for _ in range(200):                       # and without the torques it falls
        p.step([0.0, 0.0])
    assert abs(p.q_joint[0] - q0[0]) > 1e-3


def test_leg_standing_on_the_ground_carries_its_weight(leg_cfg):
    """Released body, foot on the ground, joints held by PD around the standing pose plus the
    static torques: it settles, and the ground carries m g."""
    p = Plant(leg_cfg, hold=False)
    m = p._model
    d = m.createData()
    mg = p.leg.mass_kg * G
    q_d = np.array(p.q_joint)
    x = p.leg.full_q(p.z, q_d)
    g = pin.computeGeneralizedGravity(m, d, x)
    J = pin.computeFrameJacobian(m, d, x, p._foot, pin.LOCAL_WORLD_ALIGNED)
    tau_static = (g - J[2] * mg)[list(p.leg.q_index)]
    kp, kd = 3000.0, 80.0
    for _ in range(10000):                     # 2 s
        q, qd = p.q_joint, p.qdot_joint
        p.step([tau_static[i] + kp * (q_d[i] - q[i]) - kd * qd[i] for i in range(2)])
    assert p.contact
    assert p.grf_z_N == pytest.approx(mg, rel=2e-3)
    assert abs(p.zdot) < 1e-3
    sink = mg / emulator_config(leg_cfg).ground_stiffness_N_per_m
    assert p.z == pytest.approx(leg_cfg.hop.h0_m - sink, abs=5e-3)


def test_energy_does_not_grow_with_damping_off(leg_cfg):
    cfg = variant(leg_cfg, ground_damping_N_s_per_m=0.0, ground_viscous_N_s_per_m=0.0,
                  hard_stop_damping_Nm_s_per_rad=0.0, rig_damping_N_s_per_m=0.0)
    p = Plant(cfg, hold=False)
    p.set_state(leg_cfg.hop.h0_m + 0.1, p.q_joint, [0.0, 0.0])   # dropped from 10 cm
    e0 = p.energy()
    energies, contacts = [], 0
    for k in range(10000):                     # 2 s: impacts, a folding leg, its hard stops
        p.step([0.0, 0.0])
        contacts += p.contact
        if k % 5 == 0:
            energies.append(p.energy())
    assert contacts > 0
    assert max(energies) <= e0 + 0.01 * abs(e0)     # bounded oscillation of symplectic Euler
    assert min(energies) >= e0 - 0.01 * abs(e0)     # and no numerical dissipation either


def test_ground_damping_dissipates(leg_cfg):
    p = Plant(leg_cfg, hold=False)
    p.set_state(leg_cfg.hop.h0_m + 0.1, p.q_joint, [0.0, 0.0])
    e0 = p.energy()
    for _ in range(10000):
        p.step([0.0, 0.0])
    assert p.energy() < e0 - 10.0


def test_hard_stops_hold_at_the_urdf_limits(leg_cfg):
    p = Plant(leg_cfg)
    p.set_state(None, [-0.8, 2.2], [0.0, 0.0])
    lo, hi = p.leg.urdf_limits_rad("knee")
    for _ in range(5000):                      # push the knee hard into its upper stop
        p.step([0.0, 300.0])
    q_knee = p.q_joint[1]
    assert hi < q_knee < hi + 300.0 / emulator_config(leg_cfg).hard_stop_stiffness_Nm_per_rad * 1.5
    assert abs(p.qdot_joint[1]) < 1e-2


def test_slider_stops_at_the_rig_floor(leg_cfg):
    p = Plant(leg_cfg, hold=False)
    p.set_state(0.9, [-1.2, 2.5], [0.0, 0.0])   # leg tucked: the foot cannot reach the ground
    for _ in range(15000):
        p.step([0.0, 0.0])
    floor = emulator_config(leg_cfg).rig_floor_m
    sink = p.leg.mass_kg * G / emulator_config(leg_cfg).rig_stiffness_N_per_m
    assert p.z == pytest.approx(floor - sink, abs=2e-3)


def test_stand_has_no_body_and_no_gravity_torque(stand_cfgs):
    p = Plant(stand_cfgs["ak80-9"])
    assert not p.has_body and not p.has_foot and not p.held
    p.set_state(None, [1.0], [0.0])
    for _ in range(1000):
        p.step([0.0])
    assert p.q_joint == [1.0] and p.qdot_joint == [0.0]
    # constant torque on the flywheel: qddot = tau / (I_flywheel + armature)
    inertia = 0.01 + stand_cfgs["ak80-9"].actuators["ak80-9/v2"].rotor_inertia_kg_m2
    p.set_state(None, [0.0], [0.0])
    n = 1000
    for _ in range(n):
        p.step([0.5])
    assert p.qdot_joint[0] == pytest.approx(0.5 / inertia * n * p.dt_s, rel=1e-9)
    assert math.isfinite(p.q_joint[0])


def test_kernel_model_is_pinocchios_and_integrates_like_the_docstring(leg_cfg):
    """The kernel rebuilds the active Pinocchio model joint by joint: its aba must be
    pinocchio.aba's, and one torque step must be v += aba dt, q += v dt exactly."""
    import pinocchio as pin

    p = Plant(leg_cfg, hold=False)
    m = p._model
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(-1.5, 1.5, m.nq)
        q[p.leg.body_index] = 2.0                      # foot in the air: no ground force
        v = rng.uniform(-2, 2, m.nv)
        tau = rng.uniform(-50, 50, 2)
        p.set_state(q[p.leg.body_index], [q[i] for i in p.leg.q_index], [v[i] for i in p.leg.q_index],
                    zdot=v[p.leg.body_index])
        x, xd = p.full_state()
        full_tau = np.zeros(m.nv)
        for k, i in enumerate(p.leg.q_index):
            full_tau[i] = tau[k]
        lo, hi = m.lowerPositionLimit, m.upperPositionLimit
        if np.any(x < lo) or np.any(x > hi):
            continue                                   # a hard stop would add torque
        a = pin.aba(m, m.createData(), x, xd, full_tau)
        p.step(list(tau), 1e-4)
        x1, xd1 = p.full_state()
        assert xd1 == pytest.approx(xd + a * 1e-4, rel=1e-12, abs=1e-12)
        assert x1 == pytest.approx(x + xd1 * 1e-4, rel=1e-12, abs=1e-12)


def test_kernel_refuses_a_joint_it_does_not_know():
    import pinocchio as pin
    from sim_backend import kernel

    m = pin.Model()
    m.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    with pytest.raises(kernel.KernelBuildError, match="ball.*JointModelSpherical"):
        kernel.Kernel(m, None, np.zeros(4), np.zeros(3), np.zeros((0, len(kernel.motor_fields()))),
                      np.zeros(3))


def test_a_state_that_is_not_finite_stops_the_step_with_its_name(leg_cfg):
    from sim_backend.kernel import PlantDiverged

    p = Plant(leg_cfg, hold=False)
    p.step([0.0, 0.0])
    with pytest.raises(PlantDiverged, match=r"not finite after substep 1: q\[\d\] = .*emulated t = 0\.0002 s"):
        p.step([float("nan"), 0.0])


def test_state_and_foot_forces_read_the_model_state(leg_cfg, stand_cfgs):
    """state() is (z, zdot, q, qdot): the body's coordinate of the free model (the start height
    and 0 while held), the joints' in joint-map order (one slice where they are consecutive,
    else one by one: the same lists); foot_forces the properties in one read."""
    p = Plant(leg_cfg)
    for held in (True, False):
        if not held:
            p.release()
        p.step([1.0, -2.0])
        q, v = p._q.tolist(), p._v.tolist()
        joints = ([q[i] for i in p._jidx], [v[i] for i in p._jidx])
        body = (p.z0_m, 0.0) if held else (float(p._x[p.leg.body_index]), float(p._xdot[p.leg.body_index]))
        assert p.state() == (*body, *joints) and (p.z, p.zdot, p.q_joint, p.qdot_joint) == p.state()
        assert not held or p.zdot == 0.0 and p.z == leg_cfg.hop.h0_m
        p._jslice = None                          # the general path (a joint map out of model order)
        assert p.state() == (*body, *joints)
        assert p.foot_forces() == (p.grf_x_N, p.grf_z_N, p.contact, p.grf_z_peak_N)
    stand = Plant(next(iter(stand_cfgs.values())))
    assert stand.state()[:2] == (0.0, 0.0) and stand.state()[2] == stand.q_joint
