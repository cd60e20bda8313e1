"""The leg's kinematics and dynamics, from the URDF (robot side).

Frames: world frame o, z up. The body rides the vertical prismatic `body_joint`; its position
is the body (hip) height h. `P` is the foot position relative to the hip, in the sagittal x-z
plane of the world frame (foot below the hip: P_z = -leg length); `J = dP/dq` is the 2x2 foot
Jacobian in the actuated joints (hip pitch, knee, in joint-map order).

Pinocchio is the reference (full model, inverse dynamics, gravity); the 2-link closed forms
that the 1 kHz loop uses are read off the same model's link lengths and checked against
Pinocchio in the tests.

Symbols: q (actuated joint angles, rad), qdot, P, J, tau (joint side N*m), h (body height).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from math import acos, atan2, cos, isfinite, sin   # not math.x(): compiled, a module's attribute is a lookup a call
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin
from numpy import dot   # not np.dot(), as math's above

from hil.control import solve2_terms   # (imported here, not per call: 0.6 us a tick)

if TYPE_CHECKING:
    from hil.config import Config


class ModelError(ValueError):
    """The URDF does not describe a leg this stack can drive (message names what is wrong)."""


class ReachError(ValueError):
    """A foot position the leg cannot reach."""


@dataclass(frozen=True)
class LegModel:
    model: pin.Model                 # reduced model (locked joints removed)
    joint_names: tuple[str, ...]     # actuated joints, joint-map order
    q_index: tuple[int, ...]         # index of each actuated joint in pin's q (and v)
    body_index: int | None           # index of the body slider in q, or None (test stand)
    foot_frame_id: int | None
    l1_m: float                      # hip -> knee
    l2_m: float                      # knee -> foot
    mass_kg: float                   # total mass the leg carries (whole model)

    @property
    def has_foot(self) -> bool:
        return self.foot_frame_id is not None

    @property
    def reach_m(self) -> float:
        return self.l1_m + self.l2_m

    def urdf_limits_rad(self, joint: str) -> tuple[float, float]:
        i = self.q_index[self.joint_names.index(joint)]
        return float(self.model.lowerPositionLimit[i]), float(self.model.upperPositionLimit[i])

    # --- full configuration helpers ------------------------------------------------------

    def full_q(self, h: float, q: np.ndarray) -> np.ndarray:
        x = pin.neutral(self.model)
        if self.body_index is not None:
            x[self.body_index] = h
        x[list(self.q_index)] = q
        return x

    def full_v(self, hdot: float, qdot: np.ndarray) -> np.ndarray:
        x = np.zeros(self.model.nv)
        if self.body_index is not None:
            x[self.body_index] = hdot
        x[list(self.q_index)] = qdot
        return x

    def gravity_torques(self, q: np.ndarray, h: float = 0.0) -> np.ndarray:
        """g(q): the links' own gravity torques on the joints (the generalized gravity's joint
        rows; it depends on q only, not on contact). In closed form when the leg is a planar
        2-link chain (`gravity_closed_form`), else from Pinocchio."""
        c = self._g_coeffs
        if c is not None:
            return np.array(gravity_of(c, q[0], q[1]))
        return self.gravity_torques_pin(q, h)

    def leg_state(self, q_a, qdot_a) -> tuple[tuple, tuple, tuple, tuple]:
        """(P_a, V_a, J, g) at the measured joint state, plain floats (the control loop's one
        kinematics call a tick): P(q_a), V_a = J qdot_a, J by rows, g(q_a)."""
        q1, q2 = q_a
        J_x1, J_x2, J_z1, J_z2 = foot_jacobian_terms(self.l1_m, self.l2_m, q1, q2)
        J = ((J_x1, J_x2), (J_z1, J_z2))
        # The hip turns the whole leg: dP/dq1 is P turned by 90 degrees about y, P = (-J_z1, J_x1)
        # (the same floats as foot_position's).
        P_a = (-J_z1, J_x1)
        # numpy's product, not J_x1 qdot_1 + J_x2 qdot_2: its BLAS fuses the multiply-adds (FMA)
        V_a = tuple(dot(J, qdot_a).tolist())
        c = self._g_coeffs
        g = gravity_of(c, q1, q2) if c is not None else tuple(self.gravity_torques_pin(q_a).tolist())
        return P_a, V_a, J, g

    def gravity_torques_pin(self, q: np.ndarray, h: float = 0.0) -> np.ndarray:
        """g(q) from Pinocchio's generalized gravity (the reference for the closed form)."""
        x = self._x_scratch
        if self.body_index is not None:
            x[self.body_index] = h
        for k, i in enumerate(self.q_index):
            x[i] = q[k]
        g = pin.computeGeneralizedGravity(self.model, self._data, x)
        return g[self._q_index_list]

    def __post_init__(self):
        # Scratch space for the per-tick calls (a frozen dataclass: set through object).
        object.__setattr__(self, "_data", self.model.createData())
        object.__setattr__(self, "_x_scratch", pin.neutral(self.model))
        object.__setattr__(self, "_q_index_list", list(self.q_index))
        object.__setattr__(self, "_g_coeffs", None)
        object.__setattr__(self, "_g_coeffs", gravity_closed_form(self))

    def foot_position_pin(self, q: np.ndarray) -> np.ndarray:
        """P from Pinocchio (reference for the closed form): foot minus hip, (x, z)."""
        data = self.model.createData()
        x = self.full_q(0.0, q)
        pin.framesForwardKinematics(self.model, data, x)
        hip = data.oMi[self._hip_joint_id].translation
        foot = data.oMf[self.foot_frame_id].translation
        d = foot - hip
        return np.array([d[0], d[2]])

    def foot_jacobian_pin(self, q: np.ndarray) -> np.ndarray:
        data = self.model.createData()
        x = self.full_q(0.0, q)
        Jf = pin.computeFrameJacobian(self.model, data, x, self.foot_frame_id, pin.LOCAL_WORLD_ALIGNED)
        return Jf[np.ix_([0, 2], list(self.q_index))]

    @property
    def _hip_joint_id(self) -> int:
        return self.model.getJointId(self.joint_names[0])

    # --- the 2-link closed forms used at 1 kHz -------------------------------------------

    def foot_position(self, q: np.ndarray) -> np.ndarray:
        """P(q), foot relative to hip (x, z)."""
        return foot_position(self.l1_m, self.l2_m, q[0], q[1])

    def foot_position_terms(self, q) -> tuple[float, float]:
        """foot_position in plain floats."""
        return foot_position_terms(self.l1_m, self.l2_m, q[0], q[1])

    def foot_jacobian(self, q: np.ndarray) -> np.ndarray:
        """J = dP/dq (2x2)."""
        return foot_jacobian(self.l1_m, self.l2_m, q[0], q[1])

    def inverse_kinematics(self, P: np.ndarray) -> np.ndarray:
        """q for a foot position P (knee bent forward, q_knee > 0). ReachError out of reach."""
        return inverse_kinematics(self.l1_m, self.l2_m, P[0], P[1])

    def joint_reference(self, P, V) -> tuple[tuple[float, float], tuple[float, float]]:
        """(q, qdot) of a foot position and velocity (x, z): q = IK(P), qdot = J(q)^-1 V, in plain
        floats (the control loop's call: inverse_kinematics + foot_jacobian + solve2 without numpy)."""
        l1, l2 = self.l1_m, self.l2_m
        q = inverse_kinematics_terms(l1, l2, P[0], P[1])
        J = foot_jacobian_terms(l1, l2, q[0], q[1])
        return q, solve2_terms(*J, V[0], V[1])

    # --- stance inverse dynamics (the planner's torque check) ------------------------------

    def stance_torques(self, h: np.ndarray, hdot: np.ndarray, hddot: np.ndarray) -> np.ndarray:
        """Joint torques that move the body along h(t) with the foot fixed under the hip.

        Full-model inverse dynamics: rnea(q, v, a) = S^T tau + J_c^T f with a vertical ground
        force f (no horizontal force: the foot is under the hip). Returns (N, n_joints).
        """
        if self.body_index is None or not self.has_foot:
            raise ModelError("stance torques need a body joint and a foot frame")
        data = self.model.createData()
        out = np.zeros((len(h), len(self.q_index)))
        jz = list(self.q_index)
        for k, (z, zd, zdd) in enumerate(zip(h, hdot, hddot)):
            q = self.inverse_kinematics(np.array([0.0, -z]))
            J = self.foot_jacobian(q)
            qdot = np.linalg.solve(J, np.array([0.0, -zd]))
            Jdot = foot_jacobian_dot(self.l1_m, self.l2_m, q, qdot)
            qddot = np.linalg.solve(J, np.array([0.0, -zdd]) - Jdot @ qdot)
            x, v = self.full_q(z, q), self.full_v(zd, qdot)
            a = self.full_v(zdd, qddot)
            tau_full = pin.rnea(self.model, data, x, v, a)
            Jc = pin.computeFrameJacobian(self.model, data, x, self.foot_frame_id, pin.LOCAL_WORLD_ALIGNED)
            f_z = tau_full[self.body_index] / Jc[2, self.body_index]
            out[k] = tau_full[jz] - Jc[2, jz] * f_z
        return out


# --- pure 2-link functions (plain floats: cheap in the control loop) -------------------------

def foot_position(l1: float, l2: float, q1: float, q2: float) -> np.ndarray:
    return np.array(foot_position_terms(l1, l2, q1, q2))


def foot_position_terms(l1: float, l2: float, q1: float, q2: float) -> tuple[float, float]:
    """P(q) as (P_x, P_z), plain floats."""
    s1, c1 = sin(q1), cos(q1)
    s12, c12 = sin(q1 + q2), cos(q1 + q2)
    return -l1 * s1 - l2 * s12, -l1 * c1 - l2 * c12


def foot_jacobian_terms(l1: float, l2: float, q1: float, q2: float) -> tuple[float, float, float, float]:
    """J = dP/dq as (J_xq1, J_xq2, J_zq1, J_zq2), plain floats."""
    s1, c1 = sin(q1), cos(q1)
    s12, c12 = sin(q1 + q2), cos(q1 + q2)
    return -l1 * c1 - l2 * c12, -l2 * c12, l1 * s1 + l2 * s12, l2 * s12


def foot_jacobian(l1: float, l2: float, q1: float, q2: float) -> np.ndarray:
    a, b, c, d = foot_jacobian_terms(l1, l2, q1, q2)
    return np.array([[a, b], [c, d]])


def gravity_of(coeffs: tuple[float, float, float, float], q1: float, q2: float) -> tuple[float, float]:
    """g(q) of a planar 2-link leg from its coefficients (gravity_closed_form)."""
    a1, b1, a2, b2 = coeffs
    g2 = a2 * cos(q1 + q2) + b2 * sin(q1 + q2)
    return a1 * cos(q1) + b1 * sin(q1) + g2, g2


def foot_jacobian_dot(l1: float, l2: float, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
    q1, q12 = q[0], q[0] + q[1]
    w1, w12 = qdot[0], qdot[0] + qdot[1]
    s1, c1, s12, c12 = math.sin(q1), math.cos(q1), math.sin(q12), math.cos(q12)
    return np.array([[l1 * s1 * w1 + l2 * s12 * w12, l2 * s12 * w12],
                     [l1 * c1 * w1 + l2 * c12 * w12, l2 * c12 * w12]])


def inverse_kinematics(l1: float, l2: float, px: float, pz: float) -> np.ndarray:
    return np.array(inverse_kinematics_terms(l1, l2, px, pz))


def inverse_kinematics_terms(l1: float, l2: float, px: float, pz: float) -> tuple[float, float]:
    """q = (q1, q2) of the foot at (px, pz), the knee bent forward (q2 >= 0), plain floats."""
    r2 = px * px + pz * pz
    c2 = (r2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    if not -1.0 <= c2 <= 1.0 or not isfinite(c2):
        raise ReachError(f"foot position ({px:.4f}, {pz:.4f}) m is out of reach "
                         f"(distance {math.sqrt(r2):.4f} m, reach {abs(l1 - l2):.4f}..{l1 + l2:.4f} m)")
    q2 = acos(c2)
    q1 = atan2(-px, -pz) - atan2(l2 * sin(q2), l1 + l2 * c2)
    return q1, q2


def gravity_closed_form(leg: LegModel, tol: float = 1e-9) -> tuple[float, float, float, float] | None:
    """The links' gravity torques of a planar 2-link leg (parallel joint axes, perpendicular to
    gravity) are exactly

        g_2 = a_2 cos(q1 + q2) + b_2 sin(q1 + q2)
        g_1 = a_1 cos(q1) + b_1 sin(q1) + g_2

    (the potential energy is linear in those sines and cosines, whatever the links' masses and
    centres of mass). The coefficients (a_1, b_1, a_2, b_2) fitted to Pinocchio at a few poses,
    then checked against it at others and at other body heights: 1 us a tick instead of 5-8
    through Pinocchio. None when the leg is not such a chain (the check fails): Pinocchio then."""
    if len(leg.q_index) != 2:
        return None
    rng = np.random.default_rng(7)
    Q = rng.uniform(-1.5, 1.5, (8, 2))
    G_pin = np.array([leg.gravity_torques_pin(q) for q in Q])
    q12 = Q[:, 0] + Q[:, 1]
    A2 = np.column_stack([np.cos(q12), np.sin(q12)])
    a2b2 = np.linalg.lstsq(A2, G_pin[:, 1], rcond=None)[0]
    A1 = np.column_stack([np.cos(Q[:, 0]), np.sin(Q[:, 0])])
    a1b1 = np.linalg.lstsq(A1, G_pin[:, 0] - A2 @ a2b2, rcond=None)[0]
    coeffs = (float(a1b1[0]), float(a1b1[1]), float(a2b2[0]), float(a2b2[1]))
    scale = max(1.0, float(np.abs(G_pin).max()))
    for q, h in zip(rng.uniform(-2.5, 2.5, (8, 2)), rng.uniform(-1.0, 1.0, 8)):
        g = gravity_of(coeffs, q[0], q[1])
        if np.abs(np.subtract(g, leg.gravity_torques_pin(q, h))).max() > tol * scale:
            return None
    return coeffs


# --- loading ---------------------------------------------------------------------------------

def _q_index(model, cfg: "Config", name: str, key: str) -> int:
    """The q index of 1-coordinate joint ``name`` of ``model`` (a config error names ``key``).
    Not a closure in load_model: a compiled closure's scope and its function refer to each other,
    so each model loaded stayed until a full garbage collection."""
    if not model.existJointName(name):
        known = ", ".join(n for n in model.names[1:])
        raise ModelError(f"{key}: no movable joint {name!r} in {cfg.urdf_path.name} (has: {known})")
    j = model.joints[model.getJointId(name)]
    if j.nq != 1:
        raise ModelError(f"{key}: joint {name!r} has {j.nq} coordinates, expected 1")
    return j.idx_q


def load_model(cfg: "Config", urdf_xml: str | None = None) -> LegModel:
    """Build the LegModel from the config's URDF (or ``urdf_xml``: the emulator's own leg),
    locked joints and joint map."""
    try:
        full = (pin.buildModelFromXML(urdf_xml) if urdf_xml is not None
                else pin.buildModelFromUrdf(str(cfg.urdf_path)))
    except Exception as e:  # pinocchio raises plain RuntimeError/ValueError on bad URDF
        raise ModelError(f"robot.urdf: cannot load {cfg.urdf_path}: {str(e).splitlines()[0]}") from None
    lock = []
    for name in cfg.robot.locked_joints:
        if not full.existJointName(name):
            raise ModelError(f"robot.locked_joints: no joint {name!r} in {cfg.urdf_path.name}")
        lock.append(full.getJointId(name))
    model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full

    names = cfg.joint_names
    q_index = tuple(_q_index(model, cfg, n, f"joints[{i}].name") for i, n in enumerate(names))
    body_index = _q_index(model, cfg, cfg.robot.body_joint, "robot.body_joint") if cfg.robot.body_joint else None
    expected = len(names) + (1 if body_index is not None else 0)
    if model.nq != expected:
        extra = [n for n in model.names[1:] if n not in names and n != cfg.robot.body_joint]
        raise ModelError(f"joints: the URDF has joints {extra} that are neither in the joint map "
                         f"nor in robot.locked_joints")

    foot_id, l1, l2 = None, 0.0, 0.0
    if cfg.robot.foot_frame:
        if not model.existFrame(cfg.robot.foot_frame):
            raise ModelError(f"robot.foot_frame: no frame {cfg.robot.foot_frame!r} in {cfg.urdf_path.name}")
        if len(names) != 2:
            raise ModelError(f"joints: a leg with a foot needs exactly 2 joints (hip, knee), got {len(names)}")
        foot_id = model.getFrameId(cfg.robot.foot_frame)
        knee_id = model.getJointId(names[1])
        l1 = float(np.linalg.norm(model.jointPlacements[knee_id].translation))
        foot = model.frames[foot_id]
        if foot.parentJoint != knee_id:
            raise ModelError(f"robot.foot_frame: {cfg.robot.foot_frame!r} is not on the link after {names[1]!r}")
        l2 = float(np.linalg.norm(foot.placement.translation))
    mass = float(pin.computeTotalMass(model))
    leg = LegModel(model=model, joint_names=names, q_index=q_index, body_index=body_index,
                   foot_frame_id=foot_id, l1_m=l1, l2_m=l2, mass_kg=mass)
    if foot_id is not None:
        _check_planar(leg)
    return leg


def _check_planar(leg: LegModel) -> None:
    """The closed forms assume a planar 2-link leg about y; check it against Pinocchio."""
    for q in (np.array([-0.4, 0.9]), np.array([0.3, 1.7])):
        if not np.allclose(leg.foot_position(q), leg.foot_position_pin(q), atol=1e-9):
            raise ModelError("robot.foot_frame: the leg is not a planar 2-link leg about +y "
                             "(hip and knee axes along y, links along -z at q = 0)")
