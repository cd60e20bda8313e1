"""The hop state machine (robot side): stand, take-off, flight, landing, stand; N hops.

Body height z (world z up); P the foot relative to the hip (hil.model). The controller knows
only what reply frames say: joint angles, velocities, the drivers' torque readings, and the
Kalman torque estimate tau_hat. From them:

  stance   z_hat = -P_a,z - F_hat_z / k_foot (the foot is on the ground under the hip and
           sinks into it by F / k_foot: robot.foot_stiffness_N_per_m), zdot_hat = -V_a,z
  flight   ballistic from the lift-off state: z_hat = z_lo + v_lo t - g t^2 / 2
  F_hat    the ground reaction the estimated torques produce: F_hat = -J^-T (tau_hat - g(q))
           (without g in flight, where the links fall with the body)

Phases and their switches:
  stand    hold P1 (h0); the first one moves from wherever the body is to h0 (min jerk, at most
           stand_up_speed_m_s: after hil.sequence's bring-up has put the weight on the leg).
  descent  P1 -> P2 and push P2 -> P3: one two-segment min-jerk plan (eq. 1-4).
  push     ... after the plan's end the leg is held at h2 until F_hat_z falls below the
           lift-off threshold: lift-off is detected from the estimated force.
  flight   leg held at the take-off length h2, no gravity feed-forward; touchdown is detected
           from the estimated force (F_hat_z above a threshold) or leg compression, and with
           hop.touchdown_foot_speed_m_s > 0 from the foot stopping: V_a,z (up, towards the hip)
           above it while the ballistic body falls with the foot within
           TOUCHDOWN_ARM_CLEARANCE_M of the ground (the leg's swing after lift-off, 0.44 m/s
           over 40 ensemble plants, is in the air: never counted).
  landing  P4 -> P5 re-planned from the measured touchdown state (eq. 6-7), then stand.

Controllers (`mode`), for the paper's comparison of landings:
  compliant       the paper: eq. 11 at the leg, eq. 8-10 at the joints, the landing buffer.
  stiff           the paper's "no buffer" baseline: a stiff joint PD ([stiff] k_pq, k_dq) with
                  the planned force as feed-forward holds h2 through the landing.
  stiff-buffered  stiff, but its landing is the compliant's buffer, tracked by the stiff joint PD
                  with about critical damping of the leg ([stiff] buffered_k_dq,
                  `buffered_damping`); take-off, flight and stands as stiff.
stiff -> stiff-buffered is the buffer's share of the landing's softening, stiff-buffered ->
compliant the impedance's.

`step(t, data)` is the one call per tick: plain data in (`LegData`), a `LegCommand` and a
`HopInfo` (phase, references, estimates) out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from hil.config import ConfigError, G
from hil.control import (ZERO_G, Gains, LegCommand, LegData, LegReference, compliant_step, critical_joint_damping,
                         force_from_torque_terms, stiff_step, vertical_damping_ratio)
from hil.hop_plan import Durations, HopParams, choose_durations, plan_landing, plan_takeoff
from hil.model import LegModel
from hil.planning import Knot, Trajectory, min_jerk, rest_to_rest_s

LIFTOFF_FORCE_FRACTION = 0.15     # F_hat_z below this share of m g: the foot has left the ground
TOUCHDOWN_FORCE_FRACTION = 0.25   # F_hat_z above this share of m g in flight: touchdown
TOUCHDOWN_COMPRESSION_M = 0.008   # or the leg shorter than h2 by this much
TOUCHDOWN_ARM_CLEARANCE_M = 0.05  # hop.touchdown_foot_speed_m_s counts once the foot is this near the ground
MIN_FLIGHT_S = 0.05               # ignore contact signals right after lift-off
LIFTOFF_TIMEOUT_S = 0.15          # a push that never leaves the ground is a fault
FIRST_STAND_MIN_S = 1.0           # the first move to h0 takes at least this long
STIFF_LANDING_HOLD_S = 0.6        # the baseline holds h2 this long after touchdown
REFERENCE_SPEED_SHARE = 0.95      # joint speed references stay within this share of qdot_max
MODES = ("compliant", "stiff", "stiff-buffered")


class HopFault(RuntimeError):
    """The hop cannot go on (e.g. no lift-off detected); the runner stops the motors safely."""


@dataclass(slots=True)      # per-tick plain data, as hil.control's (built every tick)
class HopInfo:
    phase: str
    z_d: float
    zdot_d: float
    zddot_d: float
    z_hat: float
    zdot_hat: float
    F_hat: tuple[float, float]
    contact: bool
    P_d: tuple[float, float]


@dataclass
class HopRecord:
    """What happened in each hop, from the controller's estimates (for the summary)."""

    liftoff_t: float = math.nan
    liftoff_speed: float = math.nan
    touchdown_t: float = math.nan
    touchdown_speed: float = math.nan
    touchdown_plan_speed: float = math.nan   # the landing plan's start (at most what the joints can do)
    landing_peak_F_hat: float = 0.0


@dataclass
class HopController:
    model: LegModel
    params: HopParams
    gains: Gains
    flight_gains: Gains               # leg held at h2 with the foot off the ground
    stiff_k_pq: np.ndarray
    stiff_k_dq: np.ndarray
    mode: str = "compliant"           # one of MODES (the module doc)
    buffered_k_dq: np.ndarray | None = None   # stiff-buffered's damping (None: critical, uncapped)
    hops: int = 1
    durations: Durations | None = None
    m: float = 0.0                    # mass in eq. 11; 0 = the model's total mass
    k_foot: float = 0.0               # foot pad + ground stiffness the controller assumes, N/m
    stand_up_speed_m_s: float = 0.0   # peak body speed of the first stand's move to h0 (0: unbounded)
    touchdown_foot_speed_m_s: float = 0.0   # touchdown also from the foot's speed (the module doc; 0: off)
    qdot_max: np.ndarray | None = None   # the joints' speed limits (joint map); None: unbounded
    tau_max: np.ndarray | None = None    # the joints' torque limits (joint map); None: unbounded
    torque_saturated: int = 0            # ticks whose feed-forward was cut to tau_max

    phase: str = "init"
    hop_index: int = 0
    records: list = field(default_factory=list)
    _traj: Trajectory | None = None
    _lo: tuple = (0.0, 0.0, 0.0)      # lift-off (t, z, zdot) for the ballistic estimate
    _push_end_state: tuple | None = None

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"controller mode must be one of {', '.join(map(repr, MODES))}, got {self.mode!r}")
        self.durations = self.durations or choose_durations(self.params)
        self.m = self.m or self.model.mass_kg
        self.mg = self.m * G
        # the limits as plain floats for the per-tick checks (saturate, _speed_excess)
        self._tau_max = None if self.tau_max is None else [float(x) for x in self.tau_max]
        self._qdot_ref_max = (None if self.qdot_max is None
                              else [REFERENCE_SPEED_SHARE * float(x) for x in self.qdot_max])
        if self.mode == "stiff-buffered" and self.buffered_k_dq is None:
            self.buffered_k_dq = buffered_damping(self.model, self.params.h2, self.stiff_k_pq, self.m).k_dq
        # ... and the stiff gains, as they go into the LegCommand
        self._stiff_k_pq = tuple(map(float, self.stiff_k_pq))
        self._stiff_k_dq = tuple(map(float, self.stiff_k_dq))
        self._buffered_k_dq = None if self.buffered_k_dq is None else tuple(map(float, self.buffered_k_dq))

    @property
    def buffered(self) -> bool:
        """The landing follows the P4 -> P5 buffer (every controller but the stiff baseline)."""
        return self.mode != "stiff"

    @property
    def done(self) -> bool:
        return self.phase == "done"

    # --- the tick --------------------------------------------------------------------------

    def step(self, t: float, data: LegData) -> tuple[LegCommand, HopInfo]:
        F_hat = force_from_torque_terms(data.J, data.tau_hat, ZERO_G if self.phase == "flight" else data.g)
        z_hat, zdot_hat = self._estimate_body(t, data, F_hat[1])
        if self.phase == "init":
            self._start_stand(t, z_hat, first=True)
        ref, z_ref = self._reference(t, data, F_hat, z_hat, zdot_hat)
        z_hat, zdot_hat = self._estimate_body(t, data, F_hat[1])  # the phase may have changed
        q_d, qdot_d = self.joint_targets(ref)
        if self.mode == "compliant":
            gains = self.gains if ref.stance else self.flight_gains
            cmd = compliant_step(data, ref, q_d, qdot_d, gains, self.m)
        else:
            # stiff-buffered: the landing's own damping from touchdown to P5; else as stiff
            landing = self.mode == "stiff-buffered" and self.phase == "landing"
            k_dq = self._buffered_k_dq if landing else self._stiff_k_dq
            cmd = stiff_step(data, ref, q_d, qdot_d, self._stiff_k_pq, k_dq, self.m)
        cmd = self.saturate(cmd)
        contact = self.phase != "flight"
        info = HopInfo(self.phase, z_ref[0], z_ref[1], z_ref[2], z_hat, zdot_hat, F_hat, contact, ref.P_d)
        return cmd, info

    # --- estimates -------------------------------------------------------------------------

    def _estimate_body(self, t: float, data: LegData, F_hat_z: float = 0.0) -> tuple[float, float]:
        if self.phase == "flight":
            t_lo, z_lo, v_lo = self._lo
            tau = t - t_lo
            return z_lo + v_lo * tau - 0.5 * G * tau * tau, v_lo - G * tau
        # stance: the leg's length, less what the foot pad and ground give under the load
        return -data.P_a[1] - self.sink(F_hat_z), -data.V_a[1]

    def sink(self, F_z: float) -> float:
        """How far the foot sinks under a vertical load (robot.foot_stiffness_N_per_m)."""
        return max(F_z, 0.0) / self.k_foot if self.k_foot > 0 else 0.0

    # --- phases ----------------------------------------------------------------------------

    def _start_stand(self, t: float, z_now: float, first: bool = False) -> None:
        p = self.params
        self.phase = "stand"
        T = max(p.stand_s, FIRST_STAND_MIN_S) if first else max(p.stand_s, 1e-3)
        if first and self.stand_up_speed_m_s > 0:
            T = rest_to_rest_s(z_now - p.h0, self.stand_up_speed_m_s, T)
        if first and abs(z_now - p.h0) > 1e-3:
            self._traj = min_jerk([Knot(z_now, 0.0, 0.0), p.P1], [T], p.order, t0=t)
        else:
            self._traj = min_jerk([p.P1, p.P1], [T], p.order, t0=t)

    def _reference(self, t, data: LegData, F_hat, z_hat, zdot_hat):
        p = self.params
        if self.phase == "stand":
            if t >= self._traj.t_end:
                if self.hop_index >= self.hops:
                    self.phase = "done"
                else:
                    self.phase = "descent"
                    self._traj = plan_takeoff(p, self.durations, t0=t, start=Knot(p.h0, 0.0, 0.0))
                    self.records.append(HopRecord())
        if self.phase in ("descent", "push"):
            if self.phase == "descent" and t >= self._traj.t0 + self.durations.descent:
                self.phase = "push"
            if t >= self._traj.t_end:
                if self._push_end_state is None:
                    self._push_end_state = (t, z_hat, zdot_hat)  # last kinematic body state
                lo_t = self._push_end_state[0]
                if F_hat[1] < LIFTOFF_FORCE_FRACTION * self.mg:
                    self._liftoff(t)
                elif t - lo_t > LIFTOFF_TIMEOUT_S:
                    raise HopFault(f"no lift-off detected {LIFTOFF_TIMEOUT_S} s after the push ended "
                                   f"(F_hat_z = {F_hat[1]:.0f} N)")
                else:  # hold the take-off length (flight gains) until the foot leaves
                    tau = t - self._traj.t_end  # the plan goes on ballistic from P3
                    return self._hold(p.h2, stance=False), (p.h2 + p.v1 * tau - 0.5 * G * tau * tau, p.v1 - G * tau, -G)
        if self.phase == "flight":
            t_lo = self._lo[0]
            length = -data.P_a[1]
            compressed = length < p.h2 - TOUCHDOWN_COMPRESSION_M
            pushed = F_hat[1] > TOUCHDOWN_FORCE_FRACTION * self.mg
            # the foot stops at contact while the hip goes on down: the joints' speeds see it
            # a few ms before their deflection builds F_hat
            v_td = self.touchdown_foot_speed_m_s
            stopped = (v_td > 0.0 and data.V_a[1] > v_td and zdot_hat < 0.0
                       and z_hat - length < TOUCHDOWN_ARM_CLEARANCE_M)
            if t - t_lo > MIN_FLIGHT_S and (compressed or pushed or stopped):
                self._touchdown(t, data, z_hat, zdot_hat)
            else:
                z_b, v_b = self._estimate_body(t, data)
                return self._hold(p.h2, stance=False), (z_b, v_b, -G)
        if self.phase == "landing":
            rec = self.records[-1]
            rec.landing_peak_F_hat = max(rec.landing_peak_F_hat, float(F_hat[1]))
            if t >= self._traj.t_end:
                self.hop_index += 1
                # The baseline ends its landing wherever it bounced to: move back to h0.
                self._start_stand(t, z_hat, first=self.mode == "stiff")
        if self.phase == "done":
            return self._hold(p.h0 + self.sink(self.mg), stance=True), (p.h0, 0.0, 0.0)
        z, zdot, zddot, _ = self._traj.state(t)
        return self.body_reference(z, zdot, zddot), (z, zdot, zddot)

    def body_reference(self, z: float, zdot: float, zddot: float) -> LegReference:
        """The stance leg for a planned body height: longer than z by what the foot sinks under
        the planned ground force m (g + a_d)."""
        length = z + self.sink(self.m * (G + zddot))
        return LegReference(P_d=(0.0, -length), V_d=(0.0, -zdot), a_d=zddot, stance=True)

    def joint_targets(self, ref: LegReference) -> tuple[tuple, tuple]:
        """(q_d, qdot_d) of a leg reference: inverse kinematics, and J(q_d)^-1 V_d, scaled down
        (direction kept) to what the joints can do: a reference the safety layer would refuse
        is the controller's error, not the leg's."""
        q_d, qdot_d = self.model.joint_reference(ref.P_d, ref.V_d)
        excess = self._speed_excess(qdot_d)
        return q_d, (tuple(v / excess for v in qdot_d) if excess > 1.0 else qdot_d)

    def saturate(self, cmd: LegCommand) -> LegCommand:
        """The feed-forward cut to the joints' torque limits, counted: a request beyond what the
        actuator gives (a late reading at touchdown on a plant stiffer than the model) is
        saturation, as the drive would apply it, not a controller error."""
        # plain floats: numpy's reductions cost 3 us on 2-vectors, every tick
        tau_max = self._tau_max
        if tau_max is None:
            return cmd
        for t, m in zip(cmd.tau_ff, tau_max):
            if not -m <= t <= m:
                break
        else:
            return cmd
        self.torque_saturated += 1
        # as np.clip: NaN stays NaN (max and min return their first argument then)
        return replace(cmd, tau_ff=tuple(min(max(t, -m), m) for t, m in zip(cmd.tau_ff, tau_max)))

    def _speed_excess(self, qdot) -> float:
        """By how much joint speeds ``qdot`` exceed REFERENCE_SPEED_SHARE of the limits (>= 1)."""
        excess = 1.0
        if self.qdot_max is not None:
            for v, m in zip(qdot, self._qdot_ref_max):
                if abs(v) / m > excess:
                    excess = abs(v) / m
        return excess

    def _hold(self, length: float, stance: bool) -> LegReference:
        return LegReference(P_d=(0.0, -length), V_d=(0.0, 0.0), a_d=0.0, stance=stance)

    def _liftoff(self, t: float) -> None:
        _, z_end, v_end = self._push_end_state
        t_end = self._push_end_state[0]
        self._push_end_state = None
        self._lo = (t_end, z_end, v_end)
        rec = self.records[-1]
        rec.liftoff_t, rec.liftoff_speed = t_end, v_end
        self.phase = "flight"

    def _touchdown(self, t: float, data: LegData, z_hat: float, zdot_hat: float) -> None:
        p = self.params
        z0 = -data.P_a[1]
        rec = self.records[-1]
        rec.touchdown_t, rec.touchdown_speed = t, zdot_hat
        self.phase = "landing"
        if self.buffered:   # re-plan P4 -> P5 from the measured state (eq. 6-7)
            # ... at a compression speed the joints can follow: landing faster than the knee can
            # bend (a foot that touches down late, a soft pad) leaves the rest to the impedance
            _, qdot0 = self.model.joint_reference((0.0, -z0), (0.0, -zdot_hat))
            v0 = zdot_hat / self._speed_excess(qdot0)
            rec.touchdown_plan_speed = v0
            self._traj = plan_landing(p, self.durations, t0=t, start=Knot(z0, v0, p.landing_a0))
        else:  # the stiff baseline has no landing buffer: it holds the take-off length stiffly
            self._traj = min_jerk([Knot(p.h2, 0.0, 0.0), Knot(p.h2, 0.0, 0.0)], [STIFF_LANDING_HOLD_S], p.order, t0=t)


@dataclass(frozen=True)
class BufferedDamping:
    """The stiff-buffered baseline's joint damping, and what it gives at touchdown."""

    k_dq: np.ndarray        # what the joints get, N*m*s/rad
    critical: np.ndarray    # about critical damping of the leg at touchdown
    zeta: float             # the vertical damping ratio k_dq gives there (1: critical)
    capped: bool            # the joints' kd limit binds (k_dq < critical)


def buffered_damping(model: LegModel, h2: float, k_pq: np.ndarray, m: float,
                     kd_max: np.ndarray | float = np.inf, override=()) -> BufferedDamping:
    """The stiff joint PD's damping for the landing buffer: at the touchdown pose (the foot under
    the hip, leg length h2: P4) the body m on the leg's vertical stiffness K_z, critically damped
    (c_z = 2 sqrt(K_z m): hil.control.critical_joint_damping), capped at the joints' kd_max;
    `override` (one value per joint) instead if given."""
    J = model.foot_jacobian(model.inverse_kinematics(np.array([0.0, -h2])))
    critical = critical_joint_damping(J, k_pq, m)
    k_dq = np.array(override, dtype=float) if len(override) else np.minimum(critical, kd_max)
    return BufferedDamping(k_dq, critical, vertical_damping_ratio(J, k_pq, k_dq, m),
                           bool(np.any(k_dq < critical - 1e-9)) and not len(override))


def buffered_damping_from_config(cfg, model: LegModel) -> BufferedDamping:
    n = len(cfg.joints)
    st = cfg.stiff
    kd_max = np.array([j.kd_max_Nm_s_per_rad for j in cfg.joints])
    override = st.buffered_k_dq_Nm_s_per_rad
    if override and len(override) != n:
        raise ConfigError(f"{cfg.path}: stiff.buffered_k_dq_Nm_s_per_rad: expected {n} values (one per joint), "
                          f"got {len(override)}")
    for j, kd in zip(cfg.joints, override):
        if kd > j.kd_max_Nm_s_per_rad:
            raise ConfigError(f"{cfg.path}: stiff.buffered_k_dq_Nm_s_per_rad: {kd:g} for {j.name} exceeds its "
                              f"kd_max_Nm_s_per_rad ({j.kd_max_Nm_s_per_rad:g})")
    k_pq = np.array(st.k_pq_Nm_per_rad or [0.0] * n, dtype=float)
    return buffered_damping(model, cfg.hop.h2_m, k_pq, model.mass_kg, kd_max, override)


def gains_from_config(cfg, flight: bool = False) -> Gains:
    jc, imp = cfg.joint_control, cfg.impedance
    n = len(cfg.joints)
    k_pq = np.array(jc.k_pq_Nm_per_rad or [0.0] * n, dtype=float)
    k_dq = np.array(jc.k_dq_Nm_s_per_rad or [0.0] * n, dtype=float)
    K_p, K_d = (imp.flight_K_p_N_per_m, imp.flight_K_d_N_s_per_m) if flight else (imp.K_p_N_per_m, imp.K_d_N_s_per_m)
    return Gains(K_p=np.array(K_p), K_d=np.array(K_d), k_pr=jc.k_pr, k_pq=k_pq, k_dq=k_dq,
                 torque_mode=jc.torque_mode)


def controller_from_config(cfg, model: LegModel, mode: str = "compliant", hops: int | None = None) -> HopController:
    n = len(cfg.joints)
    st = cfg.stiff
    return HopController(model=model, params=HopParams.from_config(cfg.hop), gains=gains_from_config(cfg),
                         flight_gains=gains_from_config(cfg, flight=True),
                         stiff_k_pq=np.array(st.k_pq_Nm_per_rad or [0.0] * n, dtype=float),
                         stiff_k_dq=np.array(st.k_dq_Nm_s_per_rad or [0.0] * n, dtype=float),
                         buffered_k_dq=buffered_damping_from_config(cfg, model).k_dq if mode == "stiff-buffered" else None,
                         mode=mode, hops=hops or cfg.hop.hops, k_foot=cfg.robot.foot_stiffness_N_per_m,
                         stand_up_speed_m_s=cfg.bringup.stand_speed_max_m_s,
                         touchdown_foot_speed_m_s=cfg.hop.touchdown_foot_speed_m_s,
                         qdot_max=np.array([j.qdot_max_rad_s for j in cfg.joints], dtype=float),
                         tau_max=np.array([j.tau_max_Nm for j in cfg.joints], dtype=float))
