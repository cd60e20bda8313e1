"""Leg impedance control (eq. 11) and joint hybrid force/position control (eq. 8-10).

Robot side, joint side units. Frames as in hil.model: P is the foot relative to the hip in the
sagittal x-z plane of the world frame (foot below the hip: P_z = -leg length), J = dP/dq.

Symbols (the paper's, signs corrected in docs/design.md):
  F      ground reaction force the leg must produce (N), eq. 11
  tau_d  desired joint torque = -J^T F + g(q)                          (eq. 11 -> joints)
         g(q) are the links' own gravity torques: with m the whole mass in eq. 11 the foot then
         carries the whole weight, and the joints also hold their links (the paper's "mg"
         feed-forward, made exact for a leg with heavy links). In stance only: in flight the
         leg falls with the body and its links weigh nothing relative to it.
  tau_f  force-loop output = tau_d + k_pr (tau_d - tau_hat)             (eq. 8)
  tau_q  position loop = k_pq (q_d - q_a) + k_dq (qdot_d - qdot_a)      (eq. 9)
  tau    = tau_f + tau_q                                                (eq. 10)
Eq. 10 maps onto one MIT frame per joint: t_ff = tau_f, p_des = q_d, v_des = qdot_d,
kp = k_pq, kd = k_dq: the driver closes eq. 9 at its own rate. In torque mode the host closes
eq. 9 itself and sends t_ff = tau_f + tau_q with kp = kd = 0.

Everything here is a pure function of plain per-tick data; no I/O, no state. The tick's data are
plain floats: a pair (x, z) for the foot's P, V, F, a pair per joint for q, qdot, tau (the leg has
two joints), J as its rows ((dP_x/dq_1, dP_x/dq_2), (dP_z/dq_1, dP_z/dq_2)). numpy on 2-vectors
costs a microsecond a call, about 10x the float arithmetic. Each equation is written once, in
floats (`*_terms`); its namesake takes and returns numpy arrays and calls it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy import dot   # not np.dot(): compiled, a module's attribute is a lookup a call

from hil.config import G

Z_HAT = (0.0, 1.0)         # the world's up, in the x-z plane
ZERO_G = (0.0, 0.0)        # g(q) left out (in flight the links fall with the body)

Pair = tuple[float, float]
Rows = tuple[Pair, Pair]


# Per-tick plain data (LegData, LegReference, LegCommand, hil.hop.HopInfo): slotted, not
# frozen: a frozen dataclass's __init__ sets each field through object.__setattr__, 3x the cost,
# and these are built every tick. Treat them as immutable all the same. Their pairs are tuples
# of floats (numpy arrays give the same values, slower).
@dataclass(slots=True)
class LegData:
    """What the controller knows this tick (from reply frames only), joint side."""

    t_s: float
    q_a: Pair              # measured joint angles
    qdot_a: Pair           # measured joint velocities
    tau_meas: Pair         # torque the drivers report (from current)
    tau_hat: Pair          # Kalman estimate of the actual joint torque
    P_a: Pair              # foot position from forward kinematics
    V_a: Pair              # foot velocity J qdot_a
    J: Rows                # foot Jacobian at q_a, by rows
    fresh: list[bool]      # per joint: a reply arrived this cycle
    g: Pair                # the links' gravity torques at q_a


@dataclass(slots=True)
class LegReference:
    """The planned foot motion this tick (from the body-height plan)."""

    P_d: Pair
    V_d: Pair
    a_d: float             # planned body acceleration (eq. 11 feed-forward), m/s^2
    stance: bool           # gravity feed-forward only when the foot can push on the ground


@dataclass(slots=True)
class LegCommand:
    """What goes to the joints this tick (one MIT frame per joint), joint side."""

    q_d: Pair
    qdot_d: Pair
    tau_ff: Pair           # t_ff on the wire: tau_f (or tau_f + tau_q in torque mode)
    k_pq: Pair             # kp on the wire
    k_dq: Pair             # kd on the wire
    tau_d: Pair            # eq. 11 torque, for telemetry
    F: Pair                # eq. 11 force, for telemetry


@dataclass(frozen=True)
class Gains:
    """The controller's gains; given as arrays or sequences, kept as tuples of floats."""

    K_p: Pair              # leg stiffness (x, z), N/m
    K_d: Pair              # leg damping (x, z), N*s/m
    k_pr: float            # eq. 8
    k_pq: Pair             # eq. 9, per joint
    k_dq: Pair
    torque_mode: bool = False

    def __post_init__(self):
        for name in ("K_p", "K_d", "k_pq", "k_dq"):
            object.__setattr__(self, name, tuple(map(float, getattr(self, name))))
        object.__setattr__(self, "k_pr", float(self.k_pr))


def impedance_force(P_a, V_a, P_d, V_d, a_d: float, K_p, K_d, m: float, stance: bool) -> np.ndarray:
    """eq. 11: F = K_p (P_a - P_d) + K_d (V_a - V_d) + m (g + a_d) z_hat (the last term in stance)."""
    return np.array(impedance_force_terms(P_a, V_a, P_d, V_d, a_d, K_p, K_d, m, stance))


def impedance_force_terms(P_a, V_a, P_d, V_d, a_d: float, K_p, K_d, m: float, stance: bool) -> Pair:
    """impedance_force in plain floats, each vector an (x, z) pair."""
    F_x = K_p[0] * (P_a[0] - P_d[0]) + K_d[0] * (V_a[0] - V_d[0])
    F_z = K_p[1] * (P_a[1] - P_d[1]) + K_d[1] * (V_a[1] - V_d[1])
    if stance:
        F_z += m * (G + a_d)      # m (g + a_d) z_hat
    return F_x, F_z


def joint_torque(J: np.ndarray, F: np.ndarray, g: np.ndarray | float = 0.0) -> np.ndarray:
    """tau_d = -J^T F + g(q): the joints push the foot against the ground with -F and hold
    their own links."""
    return np.array(joint_torque_terms(J, F, _pair(g)))


def joint_torque_terms(J: Rows, F: Pair, g: Pair = ZERO_G) -> Pair:
    """joint_torque in plain floats (J by rows). J^T F is numpy's product all the same: its BLAS
    fuses each multiply-add (FMA), which the floats' a*b + c*d would round apart (an ulp, in
    about 4 cases of 10)."""
    JtF_1, JtF_2 = dot(F, J).tolist()       # F J = J^T F
    return -JtF_1 + g[0], -JtF_2 + g[1]


def force_from_torque(J: np.ndarray, tau: np.ndarray, g: np.ndarray | float = 0.0) -> np.ndarray:
    """The ground reaction that joint torques tau produce: F = -J^-T (tau - g) (the inverse)."""
    return np.array(force_from_torque_terms(J, tau, _pair(g)))


def force_from_torque_terms(J: Rows, tau: Pair, g: Pair = ZERO_G) -> Pair:
    """force_from_torque in plain floats (J by rows)."""
    (a, b), (c, d) = J
    F_x, F_z = solve2_terms(a, c, b, d, tau[0] - g[0], tau[1] - g[1])     # J^T
    return -F_x, -F_z


def _pair(g) -> Pair:
    """g(q) as a pair: a scalar for both joints (the array functions' default 0.0)."""
    return (g, g) if np.ndim(g) == 0 else g


def solve2(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x = A^-1 b for a 2x2 A, in closed form (np.linalg.solve costs 10x more at this size)."""
    (a, b_), (c, d) = A.tolist()
    return np.array(solve2_terms(a, b_, c, d, float(b[0]), float(b[1])))


def solve2_terms(a: float, b: float, c: float, d: float, x0: float, x1: float) -> tuple[float, float]:
    """solve2 in plain floats: [[a, b], [c, d]]^-1 (x0, x1)."""
    det = a * d - b * c
    if det == 0.0:
        raise np.linalg.LinAlgError("singular 2x2 matrix (the leg is straight: J has no inverse)")
    return (d * x0 - b * x1) / det, (a * x1 - c * x0) / det


def force_loop(tau_d: np.ndarray, tau_hat: np.ndarray, k_pr: float) -> np.ndarray:
    """eq. 8 (corrected): tau_f = tau_d + k_pr (tau_d - tau_hat)."""
    return np.array(force_loop_terms(tau_d, tau_hat, k_pr))


def force_loop_terms(tau_d: Pair, tau_hat: Pair, k_pr: float) -> Pair:
    """force_loop in plain floats, a pair per joint."""
    (d_1, d_2), (h_1, h_2) = tau_d, tau_hat
    return d_1 + k_pr * (d_1 - h_1), d_2 + k_pr * (d_2 - h_2)


def position_loop(q_d, qdot_d, q_a, qdot_a, k_pq, k_dq) -> np.ndarray:
    """eq. 9 (corrected): tau_q = k_pq (q_d - q_a) + k_dq (qdot_d - qdot_a)."""
    return np.array(position_loop_terms(q_d, qdot_d, q_a, qdot_a, k_pq, k_dq))


def position_loop_terms(q_d, qdot_d, q_a, qdot_a, k_pq, k_dq) -> Pair:
    """position_loop in plain floats, a pair per joint."""
    return (k_pq[0] * (q_d[0] - q_a[0]) + k_dq[0] * (qdot_d[0] - qdot_a[0]),
            k_pq[1] * (q_d[1] - q_a[1]) + k_dq[1] * (qdot_d[1] - qdot_a[1]))


def compliant_step(data: LegData, ref: LegReference, q_d: Pair, qdot_d: Pair,
                   gains: Gains, m: float) -> LegCommand:
    """One tick of the paper's controller: eq. 11 at the leg, eq. 8-10 at the joints."""
    F = impedance_force_terms(data.P_a, data.V_a, ref.P_d, ref.V_d, ref.a_d, gains.K_p, gains.K_d, m, ref.stance)
    tau_d = joint_torque_terms(data.J, F, data.g if ref.stance else ZERO_G)
    tau_f = force_loop_terms(tau_d, data.tau_hat, gains.k_pr)
    if gains.torque_mode:  # the host closes eq. 9; the driver only adds t_ff (eq. 10)
        tau_q = position_loop_terms(q_d, qdot_d, data.q_a, data.qdot_a, gains.k_pq, gains.k_dq)
        zero = (0.0, 0.0)
        return LegCommand(q_d, qdot_d, (tau_f[0] + tau_q[0], tau_f[1] + tau_q[1]), zero, zero, tau_d, F)
    return LegCommand(q_d, qdot_d, tau_f, gains.k_pq, gains.k_dq, tau_d, F)


def stiff_step(data: LegData, ref: LegReference, q_d: Pair, qdot_d: Pair,
               k_pq: Pair, k_dq: Pair, m: float) -> LegCommand:
    """The baselines: stiff joint position control with the planned force as feed-forward, and
    no impedance, no force loop. hil.hop's "stiff" (the paper's "no buffer") holds h2 through
    the landing with it; "stiff-buffered" tracks the P4 -> P5 landing buffer with it."""
    if ref.stance:
        mg = m * (G + ref.a_d)
        F = (mg * Z_HAT[0], mg * Z_HAT[1])      # m (g + a_d) z_hat
    else:
        F = (0.0, 0.0)
    tau_d = joint_torque_terms(data.J, F, data.g if ref.stance else ZERO_G)
    return LegCommand(q_d, qdot_d, tau_d, k_pq, k_dq, tau_d, F)


# --- the stiff-buffered baseline's damping ---------------------------------------------------

def foot_stiffness(J: np.ndarray, k_pq: np.ndarray) -> np.ndarray:
    """K = (J K_q^-1 J^T)^-1 = J^-T K_q J^-1: the foot stiffness (x, z) of a joint PD K_q at
    the pose of J (the foot's x held: on the ground by friction, the hip by the slider)."""
    J_inv = np.linalg.inv(J)
    return J_inv.T @ np.diag(np.asarray(k_pq, dtype=float)) @ J_inv


def critical_joint_damping(J: np.ndarray, k_pq: np.ndarray, m: float) -> np.ndarray:
    """The joint damping that damps the mass m on the leg's vertical spring critically.

    K_z = K[z, z] (foot_stiffness); c_z = 2 sqrt(K_z m) is critical damping of m on K_z.
    Joint damping proportional to the stiffness, k_dq = beta k_pq, gives the foot damping
    C = J^-T k_dq J^-1 = beta K, so c_z = beta K_z: beta = 2 sqrt(m / K_z)."""
    K_z = float(foot_stiffness(J, k_pq)[1, 1])
    if not K_z > 0:
        raise ValueError(f"the joint PD k_pq = {list(k_pq)} gives the leg no vertical stiffness")
    return 2.0 * np.sqrt(m / K_z) * np.asarray(k_pq, dtype=float)


def vertical_damping_ratio(J: np.ndarray, k_pq: np.ndarray, k_dq: np.ndarray, m: float) -> float:
    """zeta = c_z / (2 sqrt(K_z m)), c_z = (J^-T k_dq J^-1)[z, z]: 1 is critical damping."""
    K_z = float(foot_stiffness(J, k_pq)[1, 1])
    c_z = float(foot_stiffness(J, k_dq)[1, 1])   # the same map, damping for stiffness
    return c_z / (2.0 * float(np.sqrt(K_z * m)))
