"""Run the hop on a motor bus: the real-time loop around the controller (robot side).

    wait for the cycle's deadline -> collect the replies to the last tick's commands -> Kalman
    step -> controller step -> send every joint's command -> log the cycle

The commands go out as soon as they are computed, and their replies are read at the next tick:
they come back while the loop sleeps (a 1 Mbit/s bus with two motors takes about 0.45 ms for
two commands and two replies), so the bus's round trip is not part of the cycle, and the
command acts a period sooner than if it waited for the next tick to be sent. A reply not in by
the next tick (reply_timeout_s after its command, at the latest) is missing, as before.

The same code runs a real leg (socketcan can0) or the emulator (vcan0, or python-can's
virtual bus in-process); it knows only what the reply frames say. Every way out (the hop's
end, a fault, an exception, Ctrl-C, SIGTERM, a lost bus) leaves through the MotorBus context,
which sends damping then disable to every motor; the telemetry records why the run ended.

Faults, and what detects them (the fault matrix, hil.faults, measures each one on the bus):

  drivers (MotorBus.cycle)  no reply for watchdog_cycles cycles (WatchdogFault), a motor error
                            code (MotorErrorFault), a measured q outside the soft limits
                            (SoftLimitFault), a measured |qdot| beyond control.overspeed_tolerance
                            x qdot_max_rad_s (OverspeedFault), CAN error frames / bus-off /
                            failed send or receive
                            (BusFault), a command outside the joint limits (LimitFault: the hop
                            runs the bus with strict limits, see below), NaN / inf (EncodeError)
  this loop (LinkMonitor)   replies that arrive but too late to be fresh for watchdog_cycles
                            cycles in a row (a late reply resets the drivers' watchdog), and a
                            reply loss above control.max_reply_loss_fraction over the last
                            control.reply_loss_window_cycles cycles (LinkFault). Below that, lost
                            replies are ridden through: the joint keeps its last reading for
                            that cycle, the Kalman filter predicts tau_hat without a
                            measurement, and the loss is counted (telemetry `missing`, summary
                            `replies_lost`).
  the controller            no lift-off (HopFault); any exception
  the process               SIGINT (KeyboardInterrupt), SIGTERM (drivers.safety.Terminated)

Strict limits: the hop's plan and gains keep every command inside the joint limits with margin
(the push peaks at about 700 of 850 N*m at the knee), so a command outside them means the
controller is wrong: the bus refuses it before any frame of the cycle goes out (LimitFault)
instead of clamping it. `strict_limits=False` restores the drivers' clamping (counted).

The fault is written to the telemetry (an event row with the cycle in which it was detected and
its reason, flushed) before the safe stop starts, so a log is complete up to the fault even if
the stop itself is cut short.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from drivers.bus import MotorBus
from drivers.errors import WatchdogFault
from drivers.motor import JointCommand
from drivers.safety import SafetyConfig
from hil.config import G, Config, Control
from hil.control import LegCommand, LegData
from hil.estimation import driver_law_torque, kalman_from_config, measured
from hil.hop import HopController, HopFault, controller_from_config
from hil.loop import Clock, gc_paused, percentiles, realtime_setup, restore_scheduling, scheduling_now
from hil.model import load_model
from hil.sequence import sequence_from_config
from hil.telemetry import open_writer

LOCKSTEP_REPLY_TIMEOUT_S = 2.0   # lockstep: wait for the emulator, however loaded the machine
# Reply loss is judged over this many cycles (0.2 s at 1 kHz) and stops the hop above this share of
# the replies: 5 % loss is ridden through (4.6 standard deviations below the limit over 400
# replies), 20 % stops it after about 100 cycles. Config keys (control.*); these are their defaults.
LOSS_WINDOW_CYCLES = Control.model_fields["reply_loss_window_cycles"].default
MAX_LOSS_FRACTION = Control.model_fields["max_reply_loss_fraction"].default

# fault_hook(cycle, t_s, cmd) -> cmd: see run_hop
FaultHook = Callable[[int, float, LegCommand], LegCommand]


class LinkFault(WatchdogFault):
    """Replies arrive, but not well enough to control with: no new reading for
    watchdog_cycles cycles in a row, or too many lost over the loss window."""

    kind = "link"


class LinkMonitor:
    """Reply quality per cycle, on top of the drivers' watchdog (robot side).

    `update(new, lost)` once per exchanged cycle: `new`, per joint, "a reading arrived since the
    last cycle" (the reply to this cycle's command, or a late one: a late reply is not a lost
    one); `lost`, the replies this cycle is short of one per joint, negative when late ones
    come in (hil.run.ReplyCounter: over the window, replies that never came), every joint
    without a new reading when not given. Raises LinkFault when a joint has had no new
    reading for `stale_cycles` cycles in a row, or when more than `max_fraction` of the
    replies of the last `window` cycles were lost."""

    def __init__(self, joints, stale_cycles: int, window: int = LOSS_WINDOW_CYCLES,
                 max_fraction: float = MAX_LOSS_FRACTION):
        self.joints = list(joints)
        n = len(self.joints)
        self.stale_cycles = int(stale_cycles)
        self.window = int(window)
        self.max_fraction = float(max_fraction)
        self.limit = max_fraction * window * n        # lost replies tolerated in one window
        self.stale = [0] * n
        self._ring = [0] * self.window
        self._i = 0
        self.in_window = 0
        self.peak_in_window = 0
        self.lost = 0
        self.cycles = 0

    def update(self, new, lost: int | None = None) -> None:
        quiet = 0
        stale = self.stale
        for i, f in enumerate(new):
            if f:
                stale[i] = 0
            else:
                quiet += 1
                stale[i] += 1
        if lost is None:
            lost = quiet
        self.cycles += 1
        self.lost += lost
        ring, i = self._ring, self._i
        self.in_window += lost - ring[i]
        ring[i] = lost
        self._i = (i + 1) % self.window
        if self.in_window > self.peak_in_window:
            self.peak_in_window = self.in_window
        if quiet:
            for j, s in enumerate(stale):
                if s >= self.stale_cycles:
                    raise LinkFault(f"no new reply for {s} cycles (replies lost or late)",
                                    self.joints[j])
        if lost > 0 and self.in_window > self.limit:
            n = self.window * len(self.joints)
            raise LinkFault(f"{self.in_window} of the last {n} replies lost "
                            f"({self.in_window / n:.0%}, limit {self.max_fraction:.0%} over "
                            f"{self.window} cycles)")

    def as_dict(self) -> dict:
        n = max(1, self.window * len(self.joints))
        return {"replies_lost": self.lost, "cycles": self.cycles,
                "loss_fraction": self.lost / max(1, self.cycles * len(self.joints)),
                "peak_window_loss_fraction": self.peak_in_window / n,
                "window_cycles": self.window, "max_loss_fraction": self.max_fraction}


def read_pose(bus: MotorBus, tries: int = 3, timeout_s: float = 0.05) -> list:
    """Query every motor (disabled: no torque) until each has answered; WatchdogFault names
    one that never did."""
    for _ in range(tries):
        states = bus.query(timeout_s)
        if all(s.fresh for s in states):
            return states
    silent = next(j for j, s in zip(bus.joints, states) if not s.fresh)
    raise WatchdogFault(f"no reply to {tries} pose queries ({timeout_s * 1e3:g} ms each) before enabling", silent)


class ReplyCounter:
    """From the drivers' live reply counters, once per exchanged cycle: per joint, did a
    reading arrive since the last call (fresh or late)? and how many replies the cycle is short
    of one per joint: a cycle with none and the next with two (a late one) is 1 then -1, so
    over a window a late reply is not a lost one, a reply that never comes is."""

    def __init__(self, bus: MotorBus):
        self._stats = list(bus.stats.values())
        self._seen = [st.replies for st in self._stats]

    def update(self) -> tuple[list[bool], int]:
        seen = self._seen
        new = []
        lost = 0
        for i, st in enumerate(self._stats):
            r = st.replies
            new.append(r != seen[i])
            lost += 1 - (r - seen[i])
            seen[i] = r
        return new, lost


@dataclass
class RunResult:
    summary: dict
    log_path: Path | None
    error: BaseException | None


def run_hop(cfg: Config, *, interface: str | None = None, channel_map: dict | None = None,
            mode: str = "compliant", hops: int | None = None, log_path: str | Path | None = None,
            lockstep: bool = False, decimate: int = 1, max_cycles: int | None = None,
            realtime: bool = False, cpu: int | None = None, bus_kwargs: dict | None = None,
            handle_signals: bool = True, reply_timeout_s: float | None = None,
            strict_limits: bool = True, link_monitor: bool = True,
            fault_hook: FaultHook | None = None, telemetry=None) -> RunResult:
    """Enable the motors, hop, and stop them safely. Never raises for a fault: the result
    carries the error (and the caller decides the exit status).

    reply_timeout_s: how long a cycle waits for its replies (default: the config's
    control.reply_timeout_s, or LOCKSTEP_REPLY_TIMEOUT_S in lockstep).
    strict_limits: a command outside the joint limits stops the hop (see the module doc).
    link_monitor: the LinkMonitor checks (stale replies, reply loss) on top of the drivers'.
    fault_hook: a test seam for the fault matrix (hil.faults), None in production. Called once
    per cycle right after the controller's step as `fault_hook(cycle, t_s, cmd)`, inside the
    controller's part of the cycle: what it raises is an exception inside the controller, and
    the LegCommand it returns is the command sent (e.g. one outside the limits).
    telemetry: a writer to log to instead of a file at log_path (hil.telemetry.TelemetryRecord:
    in memory, a sweep's run)."""
    model = load_model(cfg)
    ctrl = controller_from_config(cfg, model, mode=mode, hops=hops)
    seq = sequence_from_config(cfg, ctrl)
    period = 1.0 / cfg.control.rate_Hz
    n = len(cfg.joints)
    kf = kalman_from_config(cfg, period)
    specs = cfg.motor_specs(channel_map)
    max_overruns = cfg.control.max_overrun_cycles
    safety = SafetyConfig(watchdog_cycles=cfg.control.watchdog_cycles, strict_limits=strict_limits,
                          damp_hold_s=cfg.control.safe_stop_damp_s,
                          overspeed_tolerance=cfg.control.overspeed_tolerance)
    if reply_timeout_s is not None:
        if not (isinstance(reply_timeout_s, (int, float)) and 0 < reply_timeout_s < math.inf):
            raise ValueError(f"reply_timeout_s must be a positive number of seconds, got {reply_timeout_s!r}")
        timeout = float(reply_timeout_s)
    else:
        timeout = LOCKSTEP_REPLY_TIMEOUT_S if lockstep else cfg.control.reply_timeout_s
    names = [j.name for j in cfg.joints]
    links = LinkMonitor(names, cfg.control.watchdog_cycles, window=cfg.control.reply_loss_window_cycles,
                        max_fraction=cfg.control.max_reply_loss_fraction)
    tel = telemetry if telemetry is not None else (
        open_writer(log_path, names, decimate=decimate) if log_path else None)   # CSV, or MCAP for .mcap
    clock = Clock(period, lockstep=lockstep)
    saved = scheduling_now() if realtime else None     # put back after the safe stop
    rt = realtime_setup(cpu=cpu) if realtime else {}
    error: BaseException | None = None
    fault_cycle: int | None = None
    recorded = False
    peak_tau_hat = [0.0] * n
    t = 0.0
    phase = "init"
    bus = None
    sent_in: int | None = None     # the tick that last sent commands
    unlogged = None                # that tick's telemetry row, until written: () -> (cycle, row)

    def record_fault(e: BaseException) -> None:
        """The fault's event row, flushed before the safe stop starts."""
        nonlocal error, fault_cycle, recorded
        error = e
        # the cycle in which it was detected (-1: before the loop); once a tick's first command
        # frame has gone out (a signal inside the send, or while asleep), the next tick's: its
        # commands are on the bus
        fault_cycle = clock.k - 1
        if bus is not None and bus.in_flight and sent_in is not None:
            fault_cycle = max(fault_cycle, sent_in + 1)
        if tel is not None and not recorded:
            if unlogged is not None and sent_in is not None and sent_in < fault_cycle:
                tel.row(*unlogged())    # the tick sent its commands, its row not yet written
            tel.event(t, fault_cycle, phase, f"fault: {fault_text(e)}")
            recorded = True

    try:
        bus = MotorBus(specs, interface=interface or cfg.bus.interface, bitrate=None,
                       safety=safety, reply_timeout_s=timeout, handle_signals=handle_signals,
                       **(bus_kwargs or {}))
        with bus:
            try:
                # Power-on: read the pose (motors still disabled) and refuse one the bring-up
                # cannot start from, before any motor is enabled.
                states = read_pose(bus)
                seq.check(np.array([s.q_rad for s in states]))
                states = bus.enable()
                # The command that produced the torque a reply reports is the one in force BEFORE
                # the command that reply answers: enable() left a zero-gain hold in force.
                zeros = (0.0,) * n
                hold = (tuple(s.q_rad for s in states), zeros, zeros, zeros, zeros)
                in_force = last = sent = hold
                kf.reset([s.tau_Nm for s in states])
                replies = ReplyCounter(bus)
                motor_stats = list(bus.stats.values())
                cmds = None
                with gc_paused(collect=not lockstep):
                    while not seq.done:
                        t = clock.wait()
                        if clock.stats.consecutive_overruns >= max_overruns:
                            raise HopFault(f"{clock.stats.consecutive_overruns} cycles in a row started more "
                                           f"than one period late: the loop cannot keep {cfg.control.rate_Hz:g} Hz")
                        if cmds is not None:       # the replies to what the last tick sent
                            states = bus.collect()
                            in_force, last = last, sent
                        clock.io_done()
                        q_a, qdot_a, tau_meas, _ = measured(states, n)
                        new, lost = replies.update()
                        if link_monitor and cmds is not None:
                            links.update(new, lost)
                        tau_model = driver_law_torque(*in_force, q_a, qdot_a)
                        tau_hat = kf.step(tau_model, tau_meas, new)
                        for i, x in enumerate(tau_hat):
                            if not abs(x) <= peak_tau_hat[i]:    # NaN too, as np.maximum
                                peak_tau_hat[i] = abs(x)
                        P_a, V_a, J, g = model.leg_state(q_a, qdot_a)
                        data = LegData(t, q_a, qdot_a, tau_meas, tau_hat, P_a, V_a, J, new, g)
                        cmd, info = seq.step(t, data)
                        if fault_hook is not None:
                            cmd = fault_hook(clock.k - 1, t, cmd)
                        if info.phase != phase:
                            if tel:
                                tel.event(t, clock.k - 1, info.phase, f"phase {info.phase}")
                            phase = info.phase
                        cmds = list(map(JointCommand, cmd.q_d, cmd.qdot_d, cmd.k_pq, cmd.k_dq, cmd.tau_ff))
                        sent = (cmd.q_d, cmd.qdot_d, cmd.tau_ff, cmd.k_pq, cmd.k_dq)
                        compute_us = clock.done()
                        final = seq.done or (max_cycles is not None and clock.stats.cycles >= max_cycles)
                        k = clock.k - 1
                        unlogged = lambda: (k, _row(t, clock, info, cmd, data, motor_stats, compute_us))  # noqa: E731
                        if not final:              # the final tick's command is not sent: the stop follows
                            sent_in = k
                            bus.send(cmds, timeout)    # now, not at the next tick: see the module doc
                            clock.sent()
                        if tel:
                            tel.row(*unlogged())
                        unlogged = None
                        if final:
                            break
                # The body rests on its stop, unloaded: the context damps, then disables.
            except BaseException as e:  # a fault, Ctrl-C, SIGTERM, a bug: log it, then the
                record_fault(e)         # bus context stops the motors (damping, disable)
                raise
    except BaseException as e:  # noqa: BLE001 - the result carries it (e.g. the bus did not open)
        if error is None:
            record_fault(e)
    finally:
        try:
            if tel:
                if error is not None and not recorded:
                    tel.event(t, fault_cycle, phase, f"fault: {fault_text(error)}")
                elif error is None:
                    tel.event(t, clock.k, "done", "done")
                tel.close()
        finally:
            restore_scheduling(saved)
    summary = _summary(ctrl, clock, bus, error, rt, mode)
    summary["sequence"] = seq.summary()
    summary["peak_tau_hat_Nm"] = {name: float(v) for name, v in zip(names, peak_tau_hat)}
    summary["fault_cycle"] = fault_cycle
    summary["fault_kind"] = None if error is None else type(error).__name__
    summary["link"] = links.as_dict()
    summary["reply_timeout_s"] = timeout
    return RunResult(summary=summary, log_path=Path(log_path) if log_path else None, error=error)


def fault_text(e: BaseException) -> str:
    """'Kind: reason' of a fault, one line (the telemetry's fault row, the summary)."""
    reason = str(e).strip()
    if not reason:
        reason = {KeyboardInterrupt: "interrupted (SIGINT or Ctrl-C)"}.get(type(e), "no message")
    return f"{type(e).__name__}: {' '.join(reason.split())}"


def _row(t, clock: Clock, info, cmd, data: LegData, motor_stats, compute_us: float) -> list:
    """The cycle's telemetry row (hil.telemetry.columns), plain floats."""
    row = [t, clock.k - 1, info.phase, int(info.contact)]
    for joint in zip(cmd.q_d, data.q_a, cmd.qdot_d, data.qdot_a, cmd.tau_d, data.tau_hat, data.tau_meas,
                     cmd.tau_ff, cmd.k_pq, cmd.k_dq):
        row += joint
    missing = late = 0
    for s in motor_stats:
        missing += s.missing
        late += s.late
    st = clock.stats
    row += info.P_d
    row += data.P_a
    row += cmd.F
    row += [info.F_hat[1], info.z_d, info.zdot_d, info.zddot_d, info.z_hat, info.zdot_hat, missing, late,
            st.late_us[-1] if st.late_us else 0.0, compute_us, st.overruns]
    return row


def _summary(ctrl: HopController, clock: Clock, bus: MotorBus | None, error, rt: dict, mode: str) -> dict:
    recs = ctrl.records
    stats = bus.stats if bus is not None else {}
    s = {
        "controller": mode,
        "hops_planned": ctrl.hops,
        "hops_completed": ctrl.hop_index,
        "torque_saturated_cycles": ctrl.torque_saturated,
        "liftoff_speed_m_s": [r.liftoff_speed for r in recs],
        "apex_rise_est_m": [r.liftoff_speed ** 2 / (2 * G) if math.isfinite(r.liftoff_speed) else math.nan for r in recs],
        "touchdown_speed_m_s": [r.touchdown_speed for r in recs],
        "landing_peak_F_hat_N": [r.landing_peak_F_hat for r in recs],
        "cycles": clock.stats.cycles,
        "overruns": clock.stats.overruns,
        "cycle_lateness_us": percentiles(clock.stats.late_us),
        "compute_us": percentiles(clock.stats.compute_us),
        "bus_us": percentiles(clock.stats.bus_us),
        "frames": {j: {"replies": st.replies, "missing": st.missing, "late": st.late,
                       "malformed": st.malformed, "clamped": dict(st.clamped)} for j, st in stats.items()},
        "realtime": rt,
        "fault": None if error is None else fault_text(error),
        "safe_stop": None if bus is None else {"closed": bus.closed, "errors": list(bus.close_errors),
                                               **(bus.stop_report.as_dict() if bus.stop_report else {})},
    }
    return s
