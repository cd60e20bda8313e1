"""Run the hop on a motor bus: the real-time loop around the controller (robot side).

    wait for the cycle's deadline -> send every joint's command and collect the replies
    -> Kalman step -> controller step -> log the cycle

The same code runs a real leg (socketcan can0) or the emulator (vcan0, or python-can's
virtual bus in-process); it knows only what the reply frames say. Every way out (the hop's
end, a fault, an exception, Ctrl-C, SIGTERM, a lost bus) leaves through the MotorBus context,
which sends damping then disable to every motor; the telemetry records why the run ended.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drivers.bus import MotorBus
from drivers.errors import SafetyFault
from drivers.motor import JointCommand
from drivers.safety import SafetyConfig
from hil.config import G, Config
from hil.control import LegData
from hil.estimation import driver_law_torque, kalman_from_config
from hil.hop import HopController, HopFault, controller_from_config
from hil.loop import Clock, gc_paused, realtime_setup
from hil.model import load_model
from hil.telemetry import TelemetryWriter

LOCKSTEP_REPLY_TIMEOUT_S = 2.0   # lockstep: wait for the emulator, however loaded the machine


@dataclass
class RunResult:
    summary: dict
    log_path: Path | None
    error: BaseException | None


def _percentiles(xs, ps=(50, 99)) -> dict:
    if not xs:
        return {f"p{p}": math.nan for p in ps} | {"max": math.nan}
    a = np.asarray(xs)
    return {f"p{p}": float(np.percentile(a, p)) for p in ps} | {"max": float(a.max())}


def run_hop(cfg: Config, *, interface: str | None = None, channel_map: dict | None = None,
            mode: str = "compliant", hops: int | None = None, log_path: str | Path | None = None,
            lockstep: bool = False, decimate: int = 1, max_cycles: int | None = None,
            realtime: bool = False, bus_kwargs: dict | None = None,
            handle_signals: bool = True) -> RunResult:
    """Enable the motors, hop, and stop them safely. Never raises for a fault: the result
    carries the error (and the caller decides the exit status)."""
    model = load_model(cfg)
    ctrl = controller_from_config(cfg, model, mode=mode, hops=hops)
    period = 1.0 / cfg.control.rate_Hz
    n = len(cfg.joints)
    kf = kalman_from_config(cfg, period)
    specs = cfg.motor_specs(channel_map)
    safety = SafetyConfig(watchdog_cycles=cfg.control.watchdog_cycles)
    timeout = LOCKSTEP_REPLY_TIMEOUT_S if lockstep else cfg.control.reply_timeout_s
    names = [j.name for j in cfg.joints]
    tel = TelemetryWriter(log_path, names, decimate=decimate) if log_path else None
    clock = Clock(period, lockstep=lockstep)
    rt = realtime_setup(cpu=None) if realtime else {}
    error: BaseException | None = None
    peak_tau_hat = np.zeros(n)
    t = 0.0
    phase = "init"
    bus = None
    try:
        bus = MotorBus(specs, interface=interface or cfg.bus.interface, bitrate=None,
                       safety=safety, reply_timeout_s=timeout, handle_signals=handle_signals,
                       **(bus_kwargs or {}))
        with bus:
            states = bus.enable()
            q_a = np.array([s.q_rad for s in states])
            # The command that produced the torque a reply reports is the one in force BEFORE
            # the command that reply answers: enable() left a zero-gain hold in force.
            hold = (q_a.copy(), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n))
            in_force, last = hold, hold
            kf.reset(np.array([s.tau_Nm for s in states]))
            cmds = None
            with gc_paused():
                while not ctrl.done:
                    t = clock.wait()
                    if cmds is not None:
                        states = bus.cycle(cmds, timeout)
                        in_force, last = last, sent
                    clock.io_done()
                    q_a = np.fromiter((s.q_rad for s in states), float, n)
                    qdot_a = np.fromiter((s.qdot_rad_s for s in states), float, n)
                    tau_meas = np.fromiter((s.tau_Nm for s in states), float, n)
                    fresh = np.fromiter((s.fresh for s in states), bool, n)
                    tau_model = driver_law_torque(*in_force, q_a, qdot_a)
                    tau_hat = kf.step(tau_model, tau_meas, fresh)
                    np.maximum(peak_tau_hat, np.abs(tau_hat), out=peak_tau_hat)
                    J = model.foot_jacobian(q_a)
                    P_a = model.foot_position(q_a)
                    data = LegData(t, q_a, qdot_a, tau_meas, tau_hat, P_a, J @ qdot_a, J, fresh, model.gravity_torques(q_a))
                    cmd, info = ctrl.step(t, data)
                    if info.phase != phase:
                        if tel:
                            tel.event(t, clock.k - 1, info.phase, f"phase {info.phase}")
                        phase = info.phase
                    cmds = [JointCommand(float(cmd.q_d[i]), float(cmd.qdot_d[i]), float(cmd.k_pq[i]),
                                         float(cmd.k_dq[i]), float(cmd.tau_ff[i])) for i in range(n)]
                    sent = (cmd.q_d, cmd.qdot_d, cmd.tau_ff, cmd.k_pq, cmd.k_dq)
                    compute_us = clock.done()
                    if tel:
                        tel.row(clock.k - 1, _row(t, clock, info, cmd, data, bus, compute_us))
                    if max_cycles is not None and clock.stats.cycles >= max_cycles:
                        break
            # The hop is over: stand still until the context closes (damping, disable).
    except (SafetyFault, HopFault) as e:
        error = e
    except BaseException as e:  # Ctrl-C, SIGTERM, a bug: the bus context has stopped the motors
        error = e
    finally:
        if tel:
            if error is not None:
                tel.event(t, clock.k, "fault", f"fault: {type(error).__name__}: {error}")
            else:
                tel.event(t, clock.k, "done", "done")
            tel.close()
    summary = _summary(ctrl, clock, bus, error, rt, mode)
    summary["peak_tau_hat_Nm"] = {name: float(v) for name, v in zip(names, peak_tau_hat)}
    return RunResult(summary=summary, log_path=Path(log_path) if log_path else None, error=error)


def _row(t, clock: Clock, info, cmd, data: LegData, bus: MotorBus, compute_us: float) -> list:
    n = len(data.q_a)
    row = [t, clock.k - 1, info.phase, int(info.contact)]
    for i in range(n):
        row += [cmd.q_d[i], data.q_a[i], cmd.qdot_d[i], data.qdot_a[i], cmd.tau_d[i], data.tau_hat[i],
                data.tau_meas[i], cmd.tau_ff[i], cmd.k_pq[i], cmd.k_dq[i]]
    stats = bus.stats
    missing = sum(s.missing for s in stats.values())
    late = sum(s.late for s in stats.values())
    lateness = clock.stats.late_us[-1] if clock.stats.late_us else 0.0
    row += [info.P_d[0], info.P_d[1], data.P_a[0], data.P_a[1], cmd.F[0], cmd.F[1], info.F_hat[1],
            info.z_d, info.zdot_d, info.zddot_d, info.z_hat, info.zdot_hat, missing, late,
            lateness, compute_us, clock.stats.overruns]
    return [float(x) if isinstance(x, (np.floating,)) else x for x in row]


def _summary(ctrl: HopController, clock: Clock, bus: MotorBus | None, error, rt: dict, mode: str) -> dict:
    recs = ctrl.records
    stats = bus.stats if bus is not None else {}
    s = {
        "controller": mode,
        "hops_planned": ctrl.hops,
        "hops_completed": ctrl.hop_index,
        "liftoff_speed_m_s": [r.liftoff_speed for r in recs],
        "apex_rise_est_m": [r.liftoff_speed ** 2 / (2 * G) if math.isfinite(r.liftoff_speed) else math.nan for r in recs],
        "touchdown_speed_m_s": [r.touchdown_speed for r in recs],
        "landing_peak_F_hat_N": [r.landing_peak_F_hat for r in recs],
        "cycles": clock.stats.cycles,
        "overruns": clock.stats.overruns,
        "cycle_lateness_us": _percentiles(clock.stats.late_us),
        "compute_us": _percentiles(clock.stats.compute_us),
        "bus_us": _percentiles(clock.stats.bus_us),
        "frames": {j: {"replies": st.replies, "missing": st.missing, "late": st.late,
                       "malformed": st.malformed, "clamped": dict(st.clamped)} for j, st in stats.items()},
        "realtime": rt,
        "fault": None if error is None else f"{type(error).__name__}: {error}",
        "safe_stop": None if bus is None else {"closed": bus.closed, "errors": list(bus.close_errors)},
    }
    return s
