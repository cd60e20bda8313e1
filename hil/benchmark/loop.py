"""The controller side of a closed-loop benchmark case, run as its own process.

    python -m hil.benchmark.loop --config FILE --duration S [--mode hop|joints] -i IFACE -c ...

`hop` runs the paper's hop controller continuously (hil.run.run_hop, real time) for the
duration; `joints` runs a joint-space loop for any number of motors (a 12-actuator rig):
every joint tracks a slow sine with the MIT driver's PD, and the same Kalman torque filter
runs for all joints, so the per-cycle host work is that of a real controller. Prints one JSON
document: cycles, lateness (jitter) percentiles, overruns, host compute, bus exchange time,
frame counters.
"""

from __future__ import annotations

import argparse
import json
import math
import sys


def joints_loop(cfg, interface: str, channel_map: dict, duration_s: float) -> dict:
    from drivers.bus import MotorBus
    from drivers.motor import JointCommand
    from drivers.safety import SafetyConfig
    from hil.estimation import driver_law_torque, kalman_from_config, measured
    from hil.loop import Clock, gc_paused, percentiles
    from hil.run import read_pose

    period = 1.0 / cfg.control.rate_Hz
    n = len(cfg.joints)
    kf = kalman_from_config(cfg, period)
    clock = Clock(period)
    kp = tuple(min(20.0, j.kp_max_Nm_per_rad) for j in cfg.joints)     # plain floats, as hil.run's tick
    kd = tuple(min(0.5, j.kd_max_Nm_s_per_rad) for j in cfg.joints)
    cycles = int(round(duration_s / period))
    error = None
    with MotorBus(cfg.motor_specs(channel_map), interface=interface,
                  safety=SafetyConfig(watchdog_cycles=cfg.control.watchdog_cycles),
                  reply_timeout_s=cfg.control.reply_timeout_s) as bus:
        read_pose(bus)             # as hil.run: every motor heard (50 ms windows) before enabling
        states = bus.enable()
        q0 = tuple(s.q_rad for s in states)
        zeros = (0.0,) * n
        in_force = sent = last = (q0, zeros, zeros, zeros, zeros)
        kf.reset(zeros)
        cmds = None
        try:
            with gc_paused():
                for _ in range(cycles):
                    t = clock.wait()
                    if cmds is not None:       # as hil.run: sent at the last tick, read now
                        states = bus.collect()
                        in_force, last = last, sent
                    clock.io_done()
                    q, qdot, tau, fresh = measured(states, n)
                    kf.step(driver_law_torque(*in_force, q, qdot), tau, fresh)
                    w = 2 * math.pi * 0.5
                    dq, qdot = 0.5 * math.sin(w * t), 0.5 * w * math.cos(w * t)
                    q_d = tuple(q + dq for q in q0)
                    qdot_d = (qdot,) * n
                    cmds = list(map(JointCommand, q_d, qdot_d, kp, kd, zeros))
                    sent = (q_d, qdot_d, zeros, kp, kd)
                    clock.done()
                    bus.send(cmds, cfg.control.reply_timeout_s)
                    clock.sent()
        except Exception as e:  # a fault ends the case; the bus context stops the motors
            error = f"{type(e).__name__}: {e}"
        stats = bus.stats
    st = clock.stats
    return {"cycles": st.cycles, "elapsed_s": clock.k * period, "lateness_us": percentiles(st.late_us),
            "overruns_1p": st.overruns, "compute_us": percentiles(st.compute_us),
            "bus_us": percentiles(st.bus_us), "late_list": st.late_us,
            "missing": sum(s.missing for s in stats.values()), "late": sum(s.late for s in stats.values()),
            "replies": sum(s.replies for s in stats.values()), "error": error}


def hop_loop(cfg, interface: str, channel_map: dict, duration_s: float) -> dict:
    from hil.hop_plan import HopParams, plan_hop
    from hil.run import run_hop

    plan = plan_hop(HopParams.from_config(cfg.hop))
    per_hop = plan.t_end - plan.params.stand_s
    hops = max(1, int(duration_s / per_hop) + 1)
    cycles = int(round(duration_s * cfg.control.rate_Hz))
    import os
    import tempfile

    from hil.telemetry import data_rows, read_log

    fd, log = tempfile.mkstemp(prefix="hil-bench-", suffix=".csv")
    os.close(fd)
    try:
        res = run_hop(cfg, interface=interface, channel_map=channel_map, hops=hops, max_cycles=cycles,
                      log_path=log)
        cols = read_log(log)
        rows = data_rows(cols)
        late = [cols["cycle_us"][i] for i in rows]
        elapsed = (cols["t_s"][rows[-1]] + 1.0 / cfg.control.rate_Hz) if rows else 0.0
    finally:
        os.unlink(log)
    s = res.summary
    frames = s["frames"].values()
    return {"cycles": s["cycles"], "elapsed_s": elapsed, "lateness_us": s["cycle_lateness_us"],
            "overruns_1p": s["overruns"],
            "compute_us": s["compute_us"], "bus_us": s["bus_us"], "late_list": late,
            "missing": sum(f["missing"] for f in frames), "late": sum(f["late"] for f in frames),
            "replies": sum(f["replies"] for f in frames), "error": s["fault"]}


def main(argv=None) -> int:
    from drivers.bus import channel_map
    from hil.config import load_config

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", required=True)
    ap.add_argument("--duration", type=float, required=True)
    ap.add_argument("--mode", choices=("hop", "joints"), default="joints")
    ap.add_argument("-i", "--interface", required=True)
    ap.add_argument("-c", "--channel", action="append")
    ap.add_argument("--cpu", type=int, default=None, help="pin to this CPU")
    ap.add_argument("--fifo", action="store_true", help="ask for SCHED_FIFO")
    args = ap.parse_args(argv)
    if args.cpu is not None or args.fifo:
        from hil.loop import realtime_setup
        if args.fifo:
            realtime_setup(cpu=args.cpu)
        else:
            import os
            os.sched_setaffinity(0, {args.cpu})
    cfg = load_config(args.config)
    cmap = channel_map(args.channel, cfg.channels)
    fn = hop_loop if args.mode == "hop" else joints_loop
    out = fn(cfg, args.interface, cmap, args.duration)
    json.dump(out, sys.stdout)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
