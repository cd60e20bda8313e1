"""The emulated leg's rigid-body physics (Pinocchio), with ground contact and hard stops.

Knows no CAN and no wall clock: every step takes an explicit ``dt_s``. Frames: world frame o,
z up, ground plane z = 0. The model is the controller's own URDF and locked joints
(``hil.model.load_model``): the body on the vertical prismatic ``robot.body_joint`` (its position
is the body height z), hip pitch and knee; for a test stand, one revolute shaft and nothing else.

Per physics step (semi-implicit Euler, as in Pinocchio's ``simulation-pendulum`` example; run
by ``kernel.cpp`` with ``pinocchio::aba``, the motor models first, see ``motor.py``)::

    tau_total = S^T tau_joint + tau_stops(q, v) + J_foot^T F_ground(q, v)
    vdot      = aba(q, v, tau_total)               # forward dynamics, armature included
    v        <- v + dt vdot ;  q <- integrate(q, v dt)

Ground (point foot ``robot.foot_frame``, only if set), with penetration d = -z_foot > 0::

    F_z = max(0, k d - c zdot_foot)                          spring-damper normal force
    F_x = -clip(b xdot_foot, -mu F_z, +mu F_z)               viscous friction capped by Coulomb

Hard stops at the URDF's joint limits, and on the slider at ``emulator.rig_floor_m`` (the rig's
floor) and the URDF's upper limit: one-sided spring-dampers that never pull.

The rig: with ``hold=True`` the body is held at its start height (``hop.h0_m``) by the rig (a
crane), i.e. the slider is locked (a second, reduced Pinocchio model without it) until
``release()``: the emulator releases it once the leg carries ``emulator.rig_release_load_fraction``
of the whole weight (``weight_N``) on the ground, as an operator unhooks a leg that stands.

Reflected actuator inertia: ``rotor_inertia_kg_m2 * gear_ratio**2`` (+ ``robot.flywheel_kg_m2``)
is the joint's armature, which ``aba`` includes.

Symbols: q (joint angles, rad), qdot, tau (joint-side N*m), z / zdot (body height, m, m/s),
F (ground reaction force on the foot, N).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from hil.config import G, Config
from hil.model import LegModel, load_model
from sim_backend.config import emulator_config
from sim_backend import kernel
from sim_backend.plant_model import ground, plant_urdf

_VECTOR_JOINTS = {"JointModelPX", "JointModelPY", "JointModelPZ", "JointModelRX", "JointModelRY",
                  "JointModelRZ", "JointModelPrismaticUnaligned", "JointModelRevoluteUnaligned"}


@dataclass(frozen=True)
class Stop:
    """One hard stop pair on coordinate ``index`` of the active model."""

    index: int
    lo: float
    hi: float
    k: float   # N/m or N*m/rad
    c: float   # N*s/m or N*m*s/rad


class Plant:
    """The leg (or stand) dynamics. Build once; call ``step`` with joint torques."""

    def __init__(self, cfg: Config, leg: LegModel | None = None, *, hold: bool = True) -> None:
        em = emulator_config(cfg)
        self.cfg = cfg
        self.leg = leg if leg is not None else load_model(cfg, plant_urdf(cfg))   # the leg as built
        self.dt_s = float(em.physics_dt_s)
        self.t_s = 0.0
        self.n_joints = len(self.leg.joint_names)

        free = pin.Model(self.leg.model)  # our own copy: armature is set on it
        for i, j in enumerate(cfg.joints):
            a = cfg.actuator(j)
            free.armature[self.leg.q_index[i]] = (a.rotor_inertia_kg_m2 * j.gear_ratio ** 2
                                                  + cfg.robot.flywheel_kg_m2)
        self._free = free
        self._free_data = free.createData()
        self.has_body = self.leg.body_index is not None
        self.has_foot = self.leg.foot_frame_id is not None

        # start: standing in the IK pose at h0 (foot under the hip), or a stand's shaft at 0
        if self.has_body and self.has_foot:
            self.z0_m = float(cfg.hop.h0_m)
            q0 = self.leg.inverse_kinematics(np.array([0.0, -self.z0_m]))
        else:
            self.z0_m = 0.0
            q0 = np.zeros(self.n_joints)
            for i, name in enumerate(self.leg.joint_names):
                lo, hi = self.leg.urdf_limits_rad(name)
                q0[i] = min(max(0.0, lo), hi)
        x0 = self.leg.full_q(self.z0_m, q0)

        if self.has_body:
            body_jid = free.getJointId(cfg.robot.body_joint)
            self._locked = pin.buildReducedModel(free, [body_jid], x0)
            self._locked_data = self._locked.createData()
        else:
            self._locked = None
        self.held = bool(hold and self.has_body)

        self.ground = ground(cfg)

        self._stops_free = self._make_stops(free, with_body=True)
        self._stops_locked = self._make_stops(self._locked, with_body=False) if self._locked else ()

        # state, always kept for the free model (x = full q); the active arrays below
        self._x = x0.copy()
        self._xdot = np.zeros(free.nv)
        self._out = np.zeros(4)                    # grf_x, grf_z, contact, the period's peak grf_z
        # the motor table: one row per joint, the devices' physics-rate state (motor.py)
        self.fields = kernel.motor_fields()
        self.motor_table = np.zeros((self.n_joints, len(self.fields)))
        self._kernels: dict[bool, kernel.Kernel] = {}
        self._select()
        if self.held:   # the free leg's kernel now: release() comes mid-run, in real time
            self._kernels[False] = self._make_kernel(self._free, self._stops_free, self._x, self._xdot)
            self._kernel.bind(self._q, self._v, self.motor_table, self._out)

    # --- set-up ------------------------------------------------------------------------------

    def _make_stops(self, model: pin.Model, with_body: bool) -> tuple[Stop, ...]:
        em = emulator_config(self.cfg)
        stops = []
        for name in self.leg.joint_names:
            j = model.joints[model.getJointId(name)]
            i = j.idx_q
            stops.append(Stop(i, float(model.lowerPositionLimit[i]), float(model.upperPositionLimit[i]),
                              float(em.hard_stop_stiffness_Nm_per_rad),
                              float(em.hard_stop_damping_Nm_s_per_rad)))
        if with_body and self.has_body:
            i = self.leg.body_index
            stops.append(Stop(i, float(em.rig_floor_m), float(model.upperPositionLimit[i]),
                              float(em.rig_stiffness_N_per_m), float(em.rig_damping_N_s_per_m)))
        return tuple(stops)

    def _select(self) -> None:
        """Point the step at the active model (locked while held) and its state arrays."""
        if self.held:
            m = self._locked
            self._model, self._data, self._stops = m, self._locked_data, self._stops_locked
            idx = [i for i in range(self._free.nq) if i != self.leg.body_index]
            self._q = self._x[idx].copy()
            self._v = self._xdot[idx].copy()
            self._jidx = tuple(m.joints[m.getJointId(n)].idx_q for n in self.leg.joint_names)
        else:
            self._model, self._data, self._stops = self._free, self._free_data, self._stops_free
            self._q, self._v = self._x, self._xdot
            self._jidx = self.leg.q_index
        # the joints' coordinates as one slice where they are consecutive (q, qdot: one copy)
        j = list(self._jidx)
        self._jslice = slice(j[0], j[-1] + 1) if j and j == list(range(j[0], j[-1] + 1)) else None
        self._tau = np.zeros(self._model.nv)
        self._foot = self._model.getFrameId(self.cfg.robot.foot_frame) if self.has_foot else None
        k = self._kernels.get(self.held)
        if k is None:
            k = self._kernels[self.held] = self._make_kernel(self._model, self._stops, self._q, self._v)
        else:
            k.bind(self._q, self._v, self.motor_table, self._out)
        self._kernel = k
        self.motor_table[:, self.fields["v_index"]] = self._jidx

    def _make_kernel(self, model: pin.Model, stops, q: np.ndarray, v: np.ndarray) -> kernel.Kernel:
        foot = model.getFrameId(self.cfg.robot.foot_frame) if self.has_foot else None
        k = kernel.Kernel(model, foot, q, v, self.motor_table, self._out)
        g = self.ground
        k.set_contact(g.k, g.c, g.mu, g.b,
                      all(j.nq == j.nv and j.shortname() in _VECTOR_JOINTS for j in model.joints[1:]),
                      g.hunt_crossley, g.exponent, g.alpha)
        k.set_stops([(s.index, s.lo, s.hi, s.k, s.c) for s in stops])
        return k

    def release(self) -> None:
        """The rig lets go of the body (for good)."""
        if not self.held:
            return
        self._sync_full()
        self.held = False
        self._select()

    def _sync_full(self) -> None:
        if self.held:
            idx = [i for i in range(self._free.nq) if i != self.leg.body_index]
            self._x[idx] = self._q
            self._xdot[idx] = self._v
            self._x[self.leg.body_index] = self.z0_m
            self._xdot[self.leg.body_index] = 0.0

    # --- state (joint order of the joint map) ------------------------------------------------

    def state(self) -> tuple[float, float, list[float], list[float]]:
        """``(z, zdot, q, qdot)`` in one read of the model's state (the truth row, every period):
        the body's height and speed (the start height and 0 while the rig holds it; 0 and 0 on a
        stand), the joints' angles and speeds in joint-map order; plain floats."""
        x, xdot = self._q.tolist(), self._v.tolist()
        s = self._jslice
        if s is not None:
            q, qdot = x[s], xdot[s]
        else:
            q, qdot = [x[i] for i in self._jidx], [xdot[i] for i in self._jidx]
        if not self.has_body:
            return 0.0, 0.0, q, qdot
        if self.held:
            return self.z0_m, 0.0, q, qdot
        b = self.leg.body_index        # free: the model's state is the full one
        return x[b], xdot[b], q, qdot

    @property
    def q(self) -> list[float]:
        return self.state()[2]

    @property
    def qdot(self) -> list[float]:
        return self.state()[3]

    @property
    def q_joint(self) -> list[float]:
        """q (joint-map order, plain floats): a property of its own, not ``q_joint = q`` (a class
        body naming its own members cannot be an extension type: sim_backend/plant.pxd)."""
        return self.state()[2]

    @property
    def qdot_joint(self) -> list[float]:
        return self.state()[3]

    @property
    def weight_N(self) -> float:
        """The whole leg's weight (body and links), N."""
        return self.leg.mass_kg * G

    @property
    def z(self) -> float:
        return self.state()[0]

    @property
    def zdot(self) -> float:
        return self.state()[1]

    def full_state(self) -> tuple[np.ndarray, np.ndarray]:
        """(q, v) of the free (unlocked) model: a copy."""
        self._sync_full()
        return self._x.copy(), self._xdot.copy()

    def set_state(self, z: float | None, q, qdot, zdot: float = 0.0) -> None:
        """Place the leg (tests, sweeps). z is ignored while the rig holds the body."""
        x = self.leg.full_q(self.z0_m if z is None else z, np.asarray(q, float))
        xdot = self.leg.full_v(zdot, np.asarray(qdot, float))
        self._x[:] = x
        self._xdot[:] = xdot
        self._select()

    def foot_position(self) -> np.ndarray:
        """The foot in the world frame (x, y, z), m."""
        pin.forwardKinematics(self._model, self._data, self._q)
        return pin.updateFramePlacement(self._model, self._data, self._foot).translation.copy()

    def energy(self) -> float:
        """Kinetic + gravity potential + stored ground and stop spring energy, J (tests)."""
        m, d, q, v = self._model, self._data, self._q, self._v
        e = pin.computeKineticEnergy(m, d, q, v) + pin.computePotentialEnergy(m, d, q)
        if self._foot is not None:
            pin.forwardKinematics(m, d, q)
            pz = pin.updateFramePlacement(m, d, self._foot).translation[2]
            if pz < 0.0:   # the spring part of the contact: the integral of k d^n
                n = self.ground.exponent if self.ground.hunt_crossley else 1.0
                e += self.ground.k * (-pz) ** (n + 1.0) / (n + 1.0)
        for s in self._stops:
            x = q[s.index]
            pen = s.lo - x if x < s.lo else x - s.hi if x > s.hi else 0.0
            e += 0.5 * s.k * pen * pen
        return float(e)

    # --- the step ----------------------------------------------------------------------------

    @property
    def grf_x_N(self) -> float:
        return float(self._out[0])

    @property
    def grf_z_N(self) -> float:
        return float(self._out[1])

    @property
    def grf_z_peak_N(self) -> float:
        """The largest normal force of the last ``run``'s substeps (the truth's peaks)."""
        return float(self._out[3])

    @property
    def contact(self) -> bool:
        return bool(self._out[2])

    def foot_forces(self) -> tuple[float, float, bool, float]:
        """``(grf_x_N, grf_z_N, contact, grf_z_peak_N)`` in one read (the truth row)."""
        grf_x, grf_z, contact, grf_z_peak = self._out.tolist()
        return grf_x, grf_z, bool(contact), grf_z_peak

    def run(self, n: int, dt_s: float) -> None:
        """``n`` physics steps of ``dt_s`` with the motor table's devices driving the joints."""
        try:
            self._kernel.run(n, dt_s)
        except kernel.PlantDiverged as e:
            raise kernel.PlantDiverged(f"{e} (emulated t = {self.t_s:.4f} s)") from None
        self.t_s += n * dt_s

    def step(self, tau_joint, dt_s: float | None = None) -> None:
        """One physics step with constant joint torques (joint-map order, N*m), no motors."""
        dt = self.dt_s if dt_s is None else dt_s
        tau = self._tau
        tau[:] = 0.0
        for k, i in enumerate(self._jidx):
            tau[i] = tau_joint[k]
        try:
            self._kernel.step_torque(tau, dt)
        except kernel.PlantDiverged as e:
            raise kernel.PlantDiverged(f"{e} (emulated t = {self.t_s:.4f} s)") from None
        self.t_s += dt


def gravity_torques(plant: Plant) -> list[float]:
    """Joint torques that hold the leg still against gravity at its current pose, foot free."""
    m, d = plant._model, plant._model.createData()
    g = pin.computeGeneralizedGravity(m, d, plant._q)
    return [float(g[i]) for i in plant._jidx]

