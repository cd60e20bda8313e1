"""A run, power-on to power-off (robot side): bring-up, the hops, lowering.

    move    joint space, from the pose read at power-on to the start pose (hil.bringup):
            minimum jerk, bounded joint speed, the driver's torque bounded
    reach   the leg extends at bounded speed (eq. 11, no weight) until the foot meets the
            ground: F_hat_z above CONTACT_FORCE_FRACTION of m g
    load    the body's weight onto the leg: eq. 11's m g ramps from 0 to m g (minimum jerk), the
            leg held at the length it met the ground with; a rig holding the body may let go
    lift    the leg lifts the body off whatever held it (a crane's hook, a stand): its length up
            by lift_m while eq. 11's weight share rises to lift_force_max_fraction; the hop starts
            only once z_hat has risen by lift_m / 2 (a hook that holds on, a body heavier than
            that: BringUpError, never a take-off against the rig); held weigh_s, the body weighed
            (F_hat_z at rest: the summary's weight_N), the weight share back to 1
    hops    hil.hop.HopController: stand up to h0 (bounded speed), take-off, flight, landing,
            stand ... N hops
    lower   the body down to lowering.rest_height_m: minimum jerk, bounded speed, eq. 11 with
            the planned acceleration
    unload  eq. 11's m g ramps back to 0: the stand's stop takes the body
    done    the runner damps, then disables (drivers.bus.MotorBus.close)

Frames and symbols as in hil.hop (P the foot relative to the hip, z the body height, F_hat the
estimated ground force). `step(t, data)` is the one call per tick, as HopController's: plain
data in, a LegCommand and a HopInfo out. A bring-up that cannot go on raises BringUpError
(the runner stops the motors safely).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from hil.bringup import BringUpError, JointLimit, JointMove, bounded_command_terms, check_pose, plan_move, start_pose
from hil.control import LegCommand, LegData, LegReference, compliant_step, force_from_torque_terms
from hil.hop import HopController, HopInfo
from hil.planning import Knot, Trajectory, min_jerk, rest_to_rest_s

CONTACT_FORCE_FRACTION = 0.1   # reach: F_hat_z above this share of m g is the ground
CARRY_FORCE_FRACTION = 0.5     # load: at its end the leg must carry at least this share
REACH_GRACE_S = 0.5            # reach: how long past its planned end the leg may look for the ground
DEFAULT_MOVE_KP, DEFAULT_MOVE_KD = 300.0, 12.0
NAN = math.nan


@dataclass
class RunSequence:
    hop: HopController
    limits: tuple[JointLimit, ...]
    bringup: object                    # hil.config.Bringup
    lowering: object                   # hil.config.Lowering
    k_p_move: np.ndarray
    k_d_move: np.ndarray

    stage: str = "init"
    spans: list = field(default_factory=list)   # [stage or hop phase, t_start, t_end]
    _move: JointMove | None = None
    _traj: Trajectory | None = None           # reach: leg length; lower: body height; load/unload: s
    _length: float = 0.0                      # load / unload: the leg length held
    _z_held: float = NAN                      # lift: the body height the load ended at
    _freed_at: float = NAN                    # lift: when z_hat rose by lift_m / 2 ...
    _freed_s: float = 1.0                     # ... eq. 11's weight share then ...
    _freed_lift: float = 0.0                  # ... and the lift
    _weigh: list = field(default_factory=list)   # lift: F_hat_z samples while held at rest
    weight_N: float = NAN                     # the body weighed by the leg at the lift's end

    def __post_init__(self):
        # the move's gains as they go into its LegCommand: plain floats
        self._k_p_move = tuple(map(float, self.k_p_move))
        self._k_d_move = tuple(map(float, self.k_d_move))

    @property
    def done(self) -> bool:
        return self.stage == "done"

    @property
    def m(self) -> float:
        return self.hop.m

    # --- the tick --------------------------------------------------------------------------

    def step(self, t: float, data: LegData) -> tuple[LegCommand, HopInfo]:
        if self.stage == "init":
            self._begin_move(t, data)
        if self.stage == "hops":
            cmd, info = self.hop.step(t, data)
            if self.hop.done:              # the last stand is over: lower from here
                self._begin_lower(t, info.z_hat)
            else:
                self._mark(t, info.phase)
            return cmd, info
        F_hat = force_from_torque_terms(data.J, data.tau_hat, data.g)
        if self.stage == "move":
            return self._move_step(t, data, F_hat)
        if self.stage == "reach":
            return self._reach_step(t, data, F_hat)
        if self.stage == "load":
            return self._load_step(t, data, F_hat)
        if self.stage == "lift":
            return self._lift_step(t, data, F_hat)
        return self._lower_step(t, data, F_hat)

    def _mark(self, t: float, phase: str) -> None:
        if not self.spans or self.spans[-1][0] != phase:
            if self.spans:
                self.spans[-1][2] = t
            self.spans.append([phase, t, t])
        else:
            self.spans[-1][2] = t

    def _to(self, t: float, stage: str) -> None:
        self.stage = stage
        if stage != "hops":
            self._mark(t, stage)

    # --- bring-up --------------------------------------------------------------------------

    def check(self, q_a: np.ndarray) -> np.ndarray:
        """Refuse a pose the bring-up cannot start from (BringUpError: the joint and the limit);
        the start pose for it. The runner calls it on the pose read before enabling."""
        check_pose(self.limits, q_a)
        return start_pose(self.hop.model, self.limits, q_a, self.lowering.rest_height_m, self.hop.params.h0)[0]

    def _begin_move(self, t: float, data: LegData) -> None:
        b = self.bringup
        q_start = self.check(data.q_a)
        self._move = plan_move(data.q_a, q_start, b.qdot_max_rad_s, b.min_move_s, t, self.hop.params.order)
        self._to(t, "move")

    def _move_step(self, t: float, data: LegData, F_hat):
        b, mv = self.bringup, self._move
        q_ref, qdot_ref = mv.reference(t)
        q_d, qdot_d, tau_ff = bounded_command_terms(q_ref, qdot_ref, data.q_a, data.qdot_a, data.g,
                                                    self._k_p_move, self._k_d_move, b.tau_max_Nm)
        cmd = LegCommand(q_d, qdot_d, tau_ff, self._k_p_move, self._k_d_move, tau_ff, (0.0, 0.0))
        info = self._info(data, F_hat, self.hop.model.foot_position_terms(q_ref))
        if t >= mv.t_end:
            err = np.abs(np.subtract(data.q_a, mv.q1))
            if np.all(err <= b.pose_tolerance_rad):
                self._begin_reach(t, data)
            elif t > mv.t_end + b.settle_timeout_s:
                i = int(np.argmax(err))
                raise BringUpError(f"joint {self.limits[i].name!r} did not reach the start pose: q = {data.q_a[i]:.3f} rad, "
                                   f"start pose {mv.q1[i]:.3f} rad, {b.settle_timeout_s:g} s after the move's end "
                                   f"(its torque is bounded by bringup.tau_max_Nm = {b.tau_max_Nm:g} N*m)")
        return cmd, info

    def _begin_reach(self, t: float, data: LegData) -> None:
        b = self.bringup
        L0 = -float(data.P_a[1])
        L1 = self.hop.params.h0 + b.contact_extension_m
        self._traj = min_jerk([Knot(L0, 0.0, 0.0), Knot(L1, 0.0, 0.0)],
                              [rest_to_rest_s(L1 - L0, b.reach_speed_m_s, 0.2)], self.hop.params.order, t0=t)
        self._to(t, "reach")

    def _reach_step(self, t: float, data: LegData, F_hat):
        if F_hat[1] >= CONTACT_FORCE_FRACTION * self.mg:
            self._begin_load(t, data)
            return self._load_step(t, data, F_hat)
        if t > self._traj.t_end + REACH_GRACE_S:
            raise BringUpError(f"no ground under the foot: the leg reached {-data.P_a[1]:.3f} m below the hip "
                               f"(hop.h0_m + bringup.contact_extension_m = {self._traj.evaluate(self._traj.t_end):.3f} m) "
                               f"and carries F_hat_z = {F_hat[1]:.0f} N")
        L, Ldot, _, _ = self._traj.state(t)
        ref = LegReference(P_d=(0.0, -L), V_d=(0.0, -Ldot), a_d=0.0, stance=True)
        return self._impedance(data, ref, 0.0), self._info(data, F_hat, ref.P_d)

    def _begin_load(self, t: float, data: LegData) -> None:
        self._length = -float(data.P_a[1])
        self._traj = min_jerk([Knot(0.0, 0.0, 0.0), Knot(1.0, 0.0, 0.0)], [self.bringup.load_s],
                              self.hop.params.order, t0=t)
        self._to(t, "load")

    def _load_step(self, t: float, data: LegData, F_hat):
        s = self._traj.state(t)[0]
        if t >= self._traj.t_end:
            if F_hat[1] < CARRY_FORCE_FRACTION * self.mg:
                raise BringUpError(f"the leg does not carry the body: F_hat_z = {F_hat[1]:.0f} N after the load "
                                   f"(at least {CARRY_FORCE_FRACTION * self.mg:.0f} N expected)")
            self._begin_lift(t, data, F_hat)
            return self._lift_step(t, data, F_hat)
        return self._hold_weight(data, F_hat, s)

    def _begin_lift(self, t: float, data: LegData, F_hat) -> None:
        self._z_held = self._z_hat(data, F_hat)
        self._traj = min_jerk([Knot(0.0, 0.0, 0.0), Knot(1.0, 0.0, 0.0)], [self.bringup.lift_s],
                              self.hop.params.order, t0=t)
        self._to(t, "lift")

    def _lift_step(self, t: float, data: LegData, F_hat):
        """Lift the body off what holds it: the leg's length rises by up to lift_m while eq. 11's
        weight share s rises from 1 to lift_force_max_fraction (a body heavier than the model
        rises only once s m g exceeds its weight; a hook that holds on never lets it). Once z_hat
        has risen by lift_m / 2: held there weigh_s, weighed (F_hat_z at rest), s back to 1."""
        b, T = self.bringup, self._traj
        if math.isnan(self._freed_at):
            u = T.state(t)[0] if t < T.t_end else 1.0
            s, lift = 1.0 + (b.lift_force_max_fraction - 1.0) * u, b.lift_m * u
            if self._z_hat(data, F_hat) - self._z_held >= 0.5 * b.lift_m:
                self._freed_at, self._freed_s, self._freed_lift = t, s, lift
            elif t > T.t_end + b.settle_timeout_s:
                raise BringUpError(
                    f"the body did not rise off the rig: z_hat rose {self._z_hat(data, F_hat) - self._z_held:+.3f} m, "
                    f"not half of bringup.lift_m = {b.lift_m:g} m, with F_hat_z = {F_hat[1]:.0f} N on the leg "
                    f"(bringup.lift_force_max_fraction = {b.lift_force_max_fraction:g} of the model's m g = "
                    f"{self.mg:.0f} N): a rig that still holds the body, or a body heavier than that")
            return self._hold_weight(data, F_hat, s, lift)
        dt = t - self._freed_at
        if dt < b.weigh_s:
            self._weigh.append(float(F_hat[1]))
            return self._hold_weight(data, F_hat, self._freed_s, self._freed_lift)
        if dt < 2.0 * b.weigh_s:        # eq. 11's weight back to the model's, minimum jerk
            u = min_jerk_share((dt - b.weigh_s) / b.weigh_s)
            return self._hold_weight(data, F_hat, self._freed_s + (1.0 - self._freed_s) * u, self._freed_lift)
        self.weight_N = float(np.mean(self._weigh)) if self._weigh else float(F_hat[1])
        self._to(t, "hops")
        cmd, info = self.hop.step(t, data)
        self._mark(t, info.phase)
        return cmd, info

    # --- lowering --------------------------------------------------------------------------

    def _begin_lower(self, t: float, z_now: float) -> None:
        lo = self.lowering
        T = rest_to_rest_s(z_now - lo.rest_height_m, lo.speed_max_m_s, 0.5)
        self._traj = min_jerk([Knot(z_now, 0.0, 0.0), Knot(lo.rest_height_m, 0.0, 0.0)], [T],
                              self.hop.params.order, t0=t)
        self._to(t, "lower")

    def _lower_step(self, t: float, data: LegData, F_hat):
        if self.stage == "lower" and t >= self._traj.t_end:
            self._length = self.lowering.rest_height_m
            self._traj = min_jerk([Knot(1.0, 0.0, 0.0), Knot(0.0, 0.0, 0.0)], [self.lowering.unload_s],
                                  self.hop.params.order, t0=t)
            self._to(t, "unload")
        if self.stage == "lower":
            z, zdot, zddot, _ = self._traj.state(t)
            ref = self.hop.body_reference(z, zdot, zddot)
            info = self._info(data, F_hat, ref.P_d, (z, zdot, zddot))
            return self._impedance(data, ref, self.m), info
        if self.stage == "unload" and t >= self._traj.t_end:
            self._to(t, "done")
        s = self._traj.state(t)[0] if self.stage == "unload" else 0.0
        return self._hold_weight(data, F_hat, s)

    # --- shared ----------------------------------------------------------------------------

    @property
    def mg(self) -> float:
        return self.hop.mg

    def _hold_weight(self, data: LegData, F_hat, s: float, lift: float = 0.0):
        """Eq. 11 with the share s of the weight, the leg held at self._length (plus the foot's
        sink under that load, plus the lift)."""
        length = self._length + self.hop.sink(s * self.mg) + lift
        ref = LegReference(P_d=(0.0, -length), V_d=(0.0, 0.0), a_d=0.0, stance=True)
        return self._impedance(data, ref, s * self.m), self._info(data, F_hat, ref.P_d)

    def _impedance(self, data: LegData, ref: LegReference, m: float) -> LegCommand:
        """Eq. 11 with the mass m in its feed-forward, eq. 8-10 at the joints (the stance gains;
        lowering.K_d_N_s_per_m on the way down and in the unload), saturated as the hop's."""
        q_d, qdot_d = self.hop.joint_targets(ref)
        gains = self._lowering_gains if self.stage in ("lower", "unload") else self.hop.gains
        return self.hop.saturate(compliant_step(data, ref, q_d, qdot_d, gains, m))

    @cached_property
    def _lowering_gains(self):
        """The stance gains with lowering.K_d_N_s_per_m, built once (not every tick)."""
        if not len(self.lowering.K_d_N_s_per_m):
            return self.hop.gains
        return replace(self.hop.gains, K_d=np.array(self.lowering.K_d_N_s_per_m, dtype=float))

    def _z_hat(self, data: LegData, F_hat) -> float:
        """The body height, the foot on the ground sunk under F_hat_z (as hil.hop's stance)."""
        return -data.P_a[1] - self.hop.sink(F_hat[1])

    def _info(self, data: LegData, F_hat, P_d, z_ref=(NAN, NAN, NAN)) -> HopInfo:
        z_hat = self._z_hat(data, F_hat)
        contact = F_hat[1] >= CONTACT_FORCE_FRACTION * self.mg
        return HopInfo(self.stage, z_ref[0], z_ref[1], z_ref[2], z_hat, -data.V_a[1], F_hat, contact, P_d)

    def summary(self) -> dict:
        """When each stage ran (controller time, s), and the bring-up / lowering durations."""
        spans = [(p, t0, t1) for p, t0, t1 in self.spans]
        first_hop = next((t0 for p, t0, _ in spans if p == "descent"), None)
        lower = next((t0 for p, t0, _ in spans if p == "lower"), None)
        end = spans[-1][2] if spans else None
        return {"spans": spans,
                "weight_N": None if math.isnan(self.weight_N) else self.weight_N,
                "freed_at_s": None if math.isnan(self._freed_at) else self._freed_at,
                "bringup_s": None if first_hop is None or not spans else first_hop - spans[0][1],
                "lowering_s": None if lower is None or end is None else end - lower}


def min_jerk_share(u: float) -> float:
    """0 -> 1 at rest at both ends over u in [0, 1] (the quintic rest-to-rest blend)."""
    u = 0.0 if u < 0.0 else 1.0 if u > 1.0 else u
    return u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)


def sequence_from_config(cfg, hop: HopController) -> RunSequence:
    n = len(cfg.joints)
    b = cfg.bringup
    k_p = np.array(b.k_p_Nm_per_rad or [DEFAULT_MOVE_KP] * n, dtype=float)
    k_d = np.array(b.k_d_Nm_s_per_rad or [DEFAULT_MOVE_KD] * n, dtype=float)
    limits = tuple(JointLimit(j.name, j.q_min_rad, j.q_max_rad) for j in cfg.joints)
    return RunSequence(hop=hop, limits=limits, bringup=b, lowering=cfg.lowering, k_p_move=k_p, k_d_move=k_d)
