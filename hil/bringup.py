"""Bring-up from wherever the leg lies (robot side, joint side units): the pose check, the
joint-space move to the start pose, and its torque bound. Pure functions; `hil.sequence` runs
them.

A real leg is powered on wherever it lies: folded on its stand, the foot in the air or on the
ground. Its first motion is in joint space, not in the leg's Cartesian impedance (which would
pull a foot that lies 0.3 m forward back under the hip with 700 N at once):

    start pose  q_s = IK(0, -L_s): the foot under the hip, at the leg length
                L_s = clip(-P_a,z, rest height, h0) (as far below the hip as it is now)
    move        q_ref(t): a minimum-jerk path q_a -> q_s per joint (rest to rest), of duration
                T = max(min_move_s, 15/8 max_i |q_s,i - q_a,i| / qdot_max): the peak speed of
                a min-jerk segment is 15/8 of its mean
    torque      the driver's law kp (q_d - q) + kd (qdot_d - qdot) + t_ff on the wire, with
                t_ff = g(q) (the links' weight), q_d and qdot_d the reference with their errors
                to the measured state saturated, so that the driver's torque at that state is
                at most tau_max (a foot held by friction or a hard stop meets a bounded push,
                not a growing one)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from hil.model import LegModel, ReachError
from hil.planning import Knot, Trajectory, min_jerk, rest_to_rest_s


class BringUpError(RuntimeError):
    """The leg cannot be brought up from this pose; the message names the joint and the limit."""


@dataclass(frozen=True)
class JointLimit:
    name: str
    q_min_rad: float
    q_max_rad: float


def check_pose(limits: Sequence[JointLimit], q_a: np.ndarray) -> None:
    """Refuse a pose with a joint outside its soft limits (or not read at all)."""
    for lim, q in zip(limits, q_a):
        if not math.isfinite(q):
            raise BringUpError(f"joint {lim.name!r}: no position read (q = {q})")
        if q < lim.q_min_rad:
            raise BringUpError(f"joint {lim.name!r}: q = {q:.3f} rad is below q_min_rad {lim.q_min_rad}: "
                               f"move it inside its soft limits by hand first")
        if q > lim.q_max_rad:
            raise BringUpError(f"joint {lim.name!r}: q = {q:.3f} rad is above q_max_rad {lim.q_max_rad}: "
                               f"move it inside its soft limits by hand first")


def start_pose(model: LegModel, limits: Sequence[JointLimit], q_a: np.ndarray,
               shortest_m: float, longest_m: float) -> tuple[np.ndarray, float]:
    """(q_s, L_s): the foot under the hip at the leg length L_s = clip(-P_a,z, shortest, longest)."""
    L_s = min(max(-float(model.foot_position(q_a)[1]), shortest_m), longest_m)
    try:
        q_s = model.inverse_kinematics(np.array([0.0, -L_s]))
    except ReachError as e:
        raise BringUpError(f"no start pose at leg length {L_s:.3f} m: {e}") from None
    for lim, q in zip(limits, q_s):
        if not lim.q_min_rad <= q <= lim.q_max_rad:
            raise BringUpError(f"joint {lim.name!r}: the start pose (foot under the hip at {L_s:.3f} m) "
                               f"needs q = {q:.3f} rad, outside its soft limits [{lim.q_min_rad}, {lim.q_max_rad}]")
    return q_s, L_s


@dataclass(frozen=True)
class JointMove:
    """q_ref(t) per joint: rest-to-rest minimum jerk from q0 to q1."""

    paths: tuple[Trajectory, ...]
    q1: np.ndarray

    @property
    def t_end(self) -> float:
        return self.paths[0].t_end

    def reference(self, t: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(q_ref, qdot_ref) at t (held at q1 after the end), plain floats."""
        q, qdot = [], []
        for p in self.paths:
            q_i, qdot_i, _, _ = p.state(t)
            q.append(q_i)
            qdot.append(qdot_i)
        return tuple(q), tuple(qdot)


def plan_move(q0: np.ndarray, q1: np.ndarray, qdot_max: float, min_s: float, t0: float,
              order: int = 5) -> JointMove:
    T = rest_to_rest_s(float(np.max(np.abs(q1 - q0))), qdot_max, min_s)
    paths = tuple(min_jerk([Knot(float(a), 0.0, 0.0), Knot(float(b), 0.0, 0.0)], [T], order, t0=t0)
                  for a, b in zip(q0, q1))
    return JointMove(paths, np.asarray(q1, float).copy())


def bounded_command(q_ref, qdot_ref, q_a, qdot_a, g, k_p, k_d, tau_max: float):
    """(q_d, qdot_d, tau_ff) for the driver's law, its torque bounded by tau_max at each joint:
    the feed-forward g(q) and the damping term get at most a quarter of the bound each, the
    position term the rest (its error saturated). Arrays (a number for all joints broadcast)."""
    n = len(q_a)
    per_joint = (np.broadcast_to(x, n).tolist() for x in (q_ref, qdot_ref, q_a, qdot_a, g, k_p, k_d))
    return tuple(np.array(x) for x in bounded_command_terms(*per_joint, tau_max))


def bounded_command_terms(q_ref, qdot_ref, q_a, qdot_a, g, k_p, k_d, tau_max: float):
    """bounded_command in plain floats, one value per joint in each argument but tau_max;
    k_p, k_d > 0 (hil.config checks them)."""
    quarter = 0.25 * tau_max
    q_d, qdot_d, tau_ff = [], [], []
    for q_r, qdot_r, q, qdot, g_i, kp, kd in zip(q_ref, qdot_ref, q_a, qdot_a, g, k_p, k_d):
        t_ff = _clip(g_i, -quarter, quarter)
        qdot_c = qdot + _clip(qdot_r - qdot, -quarter / kd, quarter / kd)
        left = tau_max - abs(t_ff) - abs(kd * (qdot_c - qdot))
        q_d.append(q + _clip(q_r - q, -left / kp, left / kp))
        qdot_d.append(qdot_c)
        tau_ff.append(t_ff)
    return tuple(q_d), tuple(qdot_d), tuple(tau_ff)


def _clip(x: float, lo: float, hi: float) -> float:
    """np.clip of one float: NaN in x or a bound gives NaN, lo > hi gives hi."""
    x = x if x != x or x > lo else lo
    return x if x != x or x < hi else hi
