"""`hil demo`: the main job. Start the emulator, run the leg power-on to power-off against it
over a CAN bus (bring-up, N hops, lowering), write the logs and the paper's figures, print
what the emulator measured.

With no bus arguments the emulator runs beside the controller on python-can's `virtual` bus
(in this process, its own thread: nothing to set up), in lockstep: deterministic on a loaded
machine. `--realtime` paces both with the wall clock, the emulator as its own process (`hil
emulate`) on the `local` bus (drivers.localbus: UNIX sockets, nothing to set up), idle for
`--idle` seconds first so the bring-up starts from wherever the leg has fallen. With `-i
socketcan -c vcan0` (or any interface) the emulator is a process on that bus. Either way they
share nothing but the bus. In real time both are set up as a control computer is, where the OS
grants it (hil.loop.process_pinning; `--no-pin` leaves them to float): the emulator on the
first CPU, the controller on the last, each at SCHED_FIFO as root. With a busy loop per CPU
beside it (bench/bench_demo_pinning.py, 2 CPUs, root): floating, 1081-2097 of the emulator's
periods and 336-537 control cycles started late, the cycles' start p99 3.1-3.6 ms late;
pinned, 0-6 and 0-1, p99 0.2 us.

`--markdown` also lands the other two controllers of the paper's comparison (compliant,
stiff-buffered, stiff), one hop each, in lockstep against the same emulated leg
(`landing_comparison`): the table's landing row splits the softening of the landing into the
landing buffer's share and the impedance's.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

LANDING_MODES = ("compliant", "stiff-buffered", "stiff")   # softest first (hil.hop's module doc)
BASELINE_HOPS = 1    # the comparison's other controllers: every hop starts from the same stand


def register(sub, common) -> None:
    from hil.args import integer, real

    p = sub.add_parser("demo", parents=[common], help="emulated hop end to end, with figures (the main job)",
                       description=__doc__.splitlines()[0])
    p.add_argument("--hops", metavar="N", type=integer(at_least=1), default=5, help="number of hops (default 5)")
    p.add_argument("-o", "--out", metavar="DIR", default="out/demo", help="output folder (default out/demo)")
    p.add_argument("--controller", choices=LANDING_MODES, default="compliant",
                   help="compliant (the paper), stiff-buffered (its landing buffer, stiff joint PD) "
                        "or stiff (no buffer: the paper's baseline)")
    p.add_argument("--realtime", action="store_true",
                   help="pace controller and emulator with the wall clock instead of lockstep")
    p.add_argument("--no-pin", action="store_true",
                   help="--realtime: leave the emulator and the controller to float on every CPU at "
                        "the normal priority (default: each on a CPU of its own, SCHED_FIFO as root)")
    p.add_argument("--idle", metavar="S", type=real(at_least=0.0, at_most=600.0), default=3.0,
                   help="--realtime: the emulated leg lies idle this long (motors off) before the "
                        "controller starts (default 3 s)")
    p.add_argument("--markdown", action="store_true",
                   help="print the emulator's figures as the README's Markdown table")
    p.add_argument("--settle", metavar="S", type=real(at_least=0.0, at_most=600.0), default=1.0,
                   help="--realtime: the emulator goes on this long after the controller has "
                        "stopped, so the truth log shows what the leg did (default 1 s)")
    p.add_argument("--mcap", action="store_true",
                   help="write the telemetry and the truth as MCAP (telemetry.mcap, truth.mcap) instead of CSV")
    from hil.live import add_argument as add_live
    add_live(p)
    from hil.commands.emulate import add_arguments
    add_arguments(p)
    p.set_defaults(func=run)


def _spawn_emulator(interface: str, channels: list[str], cfg_path: str | None, truth: Path,
                    lockstep: bool, plant_args: list[str] = (), prefix: list[str] = ()) -> subprocess.Popen:
    cmd = [*prefix, sys.executable, "-m", "sim_backend", "-i", interface, "--truth-log", str(truth), "--json",
           *plant_args]
    for c in channels:
        cmd += ["-c", c]
    if cfg_path:
        cmd += ["--config", cfg_path]
    if lockstep:
        cmd.append("--lockstep")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    if not line.startswith('{"event": "ready"'):
        proc.kill()
        err = proc.stderr.read().strip().splitlines()
        from hil.errors import CommandError
        raise CommandError(f"the emulator did not start: {(err or [line.strip() or 'no output'])[-1]}")
    return proc


def _process_report(proc: subprocess.Popen):
    """The run report an emulator process printed as it ended (``hil emulate --json``), or None."""
    from hil.process_run import end_report
    from sim_backend.server import RunReport

    end = end_report(proc.stdout.read())
    if end is None:
        return None
    end.pop("event")
    return RunReport(**end)


def run(args) -> int:
    from hil.args import bus_options
    from hil.commands.hop import print_summary, stop_message
    from hil.config import load_config
    from hil.evaluate import evaluate_run, torque_error
    from hil.plots import plot_run
    from hil.run import run_hop
    from hil.telemetry import data_rows, read_log

    from hil.commands.emulate import as_arguments, from_args
    from sim_backend.config import emulator_config

    cfg = load_config(args.config)
    emu_cfg, plant_values = from_args(cfg, args)   # the emulated leg (the controller keeps cfg)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ext = ".mcap" if args.mcap else ".csv"
    log_path, truth_path = out / f"telemetry{ext}", out / f"truth{ext}"
    lockstep = not args.realtime
    from hil import live as live_view
    from hil.streams import leg_links
    from hil.telemetry import open_writer

    live = live_view.start(args)
    default_bus = args.interface in (None, "virtual") and not args.channel
    emu_proc = None
    emu_prefix, cpu = [], None     # the emulator's taskset/chrt, the controller's CPU
    if args.realtime and not args.no_pin:
        from hil.loop import process_pinning
        emu_prefix, cpu = process_pinning()
    t0 = time.monotonic()
    if default_bus and lockstep:
        from sim_backend.server import EmulatorThread

        channel = f"hil-demo-{os.getpid()}"
        cmap = {c: f"{channel}-{c}" for c in cfg.channels}
        interface = "virtual"
        from hil.commands.emulate import TruthOut, truth_writer
        if live is not None:   # the emulator is this process's thread: its truth goes live too
            truth_out = TruthOut(truth_path, live)
        else:
            truth_out = truth_writer(truth_path)
        emu = EmulatorThread(emu_cfg, interface="virtual", channel_map=cmap, lockstep=lockstep,
                             truth_log=truth_out).start()
    else:
        if default_bus:   # real time: the emulator is its own process (no shared interpreter)
            interface = "local"
            cmap = {c: f"hil-demo-{os.getpid()}-{c}" for c in cfg.channels}
        else:
            opts = bus_options(args, cfg)
            interface, cmap = opts["interface"], opts["channel_map"]
        emu_proc = _spawn_emulator(interface, [f"{k}={v}" for k, v in cmap.items()] or list(args.channel or ()),
                                   args.config, truth_path, lockstep, as_arguments(args), emu_prefix)
    try:
        if not lockstep:
            time.sleep(args.idle)   # the leg lies as it falls: the bring-up starts from there
        result = run_hop(cfg, interface=interface, channel_map=cmap, mode=args.controller,
                         hops=args.hops, log_path=log_path, lockstep=lockstep, handle_signals=True,
                         realtime=cpu is not None, cpu=cpu,
                         telemetry=open_writer(log_path, cfg.joint_names, live=live, rate_Hz=cfg.control.rate_Hz,
                                               links=leg_links(cfg)))
        if not lockstep:
            time.sleep(args.settle)  # the leg goes on in real time after the last frame: log it
    finally:
        if emu_proc is None:
            report = emu.stop()
        else:
            emu_proc.terminate()
            emu_proc.wait(10)
            report = _process_report(emu_proc)
        if live is not None:
            live.stop()
    wall = time.monotonic() - t0
    names = cfg.joint_names
    summary = dict(result.summary)
    log, truth = read_log(log_path), read_log(truth_path)
    ran = len(data_rows(log)) > 1 and len(truth["t_s"]) > 1
    ev = evaluate_run(log, truth, names) if ran else None
    if ev is not None:
        summary["emulator_truth"] = ev.as_dict()
        summary["tau_hat_error"] = torque_error(log, truth, names, offset_s=ev.clock_offset_s)
    if live is not None:
        summary["live"] = live.stats()
    summary["bus"] = {"interface": interface, "channels": cmap, "emulator": "process" if emu_proc else "thread",
                      "emulator_prefix": emu_prefix}     # taskset / chrt, as process_pinning granted
    summary["plant"] = {"mirror": emulator_config(emu_cfg).plant is None, "randomize": args.randomize, "set": plant_values}
    if report is not None:
        summary["emulator"] = {"emulated_s": report.emulated_s, "wall_s": report.wall_s,
                               "real_time_factor": report.real_time_factor,
                               # periods it started more than one late, and its longest lag: a
                               # process without CPU for that long answers nothing meanwhile
                               "overruns": report.overruns, "max_lag_s": report.max_lag_s,
                               "stats": report.stats}   # frame counts, bus load, reply latency
    figures = plot_run(log, out, names, truth) if ran else []
    landing = None
    if args.markdown and ev is not None:
        landing = landing_comparison(cfg, emu_cfg, out / "baselines", args.controller, ev)
        summary["landing_comparison"] = landing
    summary["files"] = {"telemetry": str(log_path), "truth": str(truth_path), "figures": [str(f) for f in figures]}
    summary["wall_s"] = wall
    with open(out / "summary.json", "w") as f:
        json.dump(summary, f, indent=2, default=float)
    if args.json:
        json.dump(summary, sys.stdout, indent=2, default=float)
        print()
    elif args.markdown and ev is not None:
        print(markdown(ev, summary["tau_hat_error"], names, args, landing))
    else:
        print_summary(result.summary, False)
        if report is not None and not lockstep:
            # a controller that hears nothing for 10 cycles while the emulator's own loop lagged
            # as long: the emulated drives had no CPU (a loaded machine), not a lost link
            print(f"emulator          {report.overruns} periods started late, longest lag "
                  f"{report.max_lag_s * 1e3:.1f} ms; replies sent after their wire time by at most "
                  f"{(report.stats.get('send_late_max_s') or 0.0) * 1e3:.1f} ms")
            rt = result.summary.get("realtime") or {}
            print(f"scheduling        emulator {' '.join(emu_prefix) or 'floating'}; controller "
                  + (f"CPU {rt['cpu']}, {'SCHED_FIFO' if rt.get('sched_fifo') else 'normal priority'}"
                     if rt else "floating"))
        if ev is not None:
            print_truth(ev, summary["tau_hat_error"], names)
        print(f"files in {out}/: {log_path.name}, {truth_path.name}, summary.json"
              + "".join(f", {Path(f).name}" for f in figures))
    if result.error is not None:
        print(f"hil demo: {stop_message(result.error, summary)}", file=sys.stderr)
        return 1
    return 0


def print_truth(ev, tau_error: dict, names) -> None:
    """What the emulator measured, stage by stage (evaluate_run)."""
    print("measured by the emulator (truth log):")
    if ev.bringup is not None:
        print(f"  bring-up {ev.bringup.duration_s:.2f} s (power-on to the first descent), peaks: {ev.bringup.peaks()}")
    for i, h in enumerate(ev.hops, 1):
        land = f"landing peak GRF {h.landing_peak_grf:.0f} N" if h.landing_peak_grf else "no landing"
        print(f"  hop {i}: lift-off {h.liftoff_speed:.3f} m/s, apex rise {h.apex_rise:.3f} m, {land}"
              f"{', BOUNCED' if h.bounced else ''}")
    print("  peak torque at take-off: " + ", ".join(f"{k} {v:.1f} N*m" for k, v in ev.peak_tau.items()))
    print(f"  standing height after the last landing {ev.stand_z_m:.4f} m")
    if ev.lowering is not None:
        print(f"  lowering {ev.lowering.duration_s:.2f} s, peaks: {ev.lowering.peaks()}")
    print(f"  fastest fall after the last landing {ev.max_fall_speed_m_s:.3f} m/s; at rest at {ev.rest_z_m:.4f} m "
          f"({ev.truth_after_log_s:.2f} s of truth after the controller's last cycle)")
    print("  tau_hat error (RMS over the run): " + ", ".join(
        f"{j} {tau_error[j]['all']['rms_Nm']:.2f} N*m (raw reading {tau_error[j]['all']['raw_rms_Nm']:.2f})" for j in names))


def landing_comparison(cfg, emu_cfg, out: Path, mode: str, ev) -> dict:
    """The landing peak ground force (truth log, after its first 5 ms) of the three controllers:
    this run's (`mode`, `ev`: the highest of its hops) and the other two's, each run here for
    BASELINE_HOPS hop(s) in lockstep against an emulator of `emu_cfg` (this run's leg).
    The softening stiff -> compliant splits into the landing buffer's share (stiff ->
    stiff-buffered) and the impedance's (stiff-buffered -> compliant)."""
    from hil.hop import buffered_damping_from_config
    from hil.model import load_model

    runs = {mode: _landing(ev, None)}
    for other in LANDING_MODES:
        if other != mode:
            runs[other] = _baseline_landing(cfg, emu_cfg, out / other, other)
    peak = {m: runs[m]["peak_N"] for m in LANDING_MODES}
    comparison = {"runs": runs, "baseline_hops": BASELINE_HOPS}
    if None not in peak.values():
        total = peak["stiff"] - peak["compliant"]
        comparison.update(compliant_over_stiff=peak["compliant"] / peak["stiff"], reduction_N=total,
                          buffer_share_N=peak["stiff"] - peak["stiff-buffered"],        # stiff -> stiff-buffered
                          impedance_share_N=peak["stiff-buffered"] - peak["compliant"])  # -> compliant
    bd = buffered_damping_from_config(cfg, load_model(cfg))
    comparison["stiff_buffered_damping"] = {"k_dq_Nm_s_per_rad": bd.k_dq.tolist(),
                                            "critical_Nm_s_per_rad": bd.critical.tolist(),
                                            "zeta_at_touchdown": bd.zeta, "capped_at_kd_max": bd.capped}
    return comparison


def _landing(ev, error: str | None) -> dict:
    """A run's landings: the highest peak ground force, bounces, touchdown speeds (truth)."""
    hops = [h for h in ev.hops if h.landing_peak_grf] if ev is not None else []
    return {"peak_N": max(h.landing_peak_grf for h in hops) if hops else None,
            "bounces": sum(h.bounced for h in hops), "hops": len(hops),
            "touchdown_speed_m_s": [h.touchdown_speed for h in hops], "error": error}


def _baseline_landing(cfg, emu_cfg, out: Path, mode: str) -> dict:
    """One comparison run: `mode` for BASELINE_HOPS hop(s), lockstep, its own emulator thread of
    emu_cfg on its own virtual channels; logs in `out`, no figures."""
    from hil.evaluate import evaluate_run
    from hil.run import fault_text, run_hop
    from hil.telemetry import data_rows, read_log
    from sim_backend.server import EmulatorThread

    out.mkdir(parents=True, exist_ok=True)
    log_path, truth_path = out / "telemetry.csv", out / "truth.csv"
    cmap = {c: f"hil-demo-{os.getpid()}-{mode}-{c}" for c in cfg.channels}
    with EmulatorThread(emu_cfg, interface="virtual", channel_map=cmap, lockstep=True, truth_log=truth_path):
        res = run_hop(cfg, interface="virtual", channel_map=cmap, mode=mode, hops=BASELINE_HOPS,
                      log_path=log_path, lockstep=True, handle_signals=True)
    if isinstance(res.error, (KeyboardInterrupt, SystemExit)):
        raise res.error
    log, truth = read_log(log_path), read_log(truth_path)
    ev = evaluate_run(log, truth, cfg.joint_names) if len(data_rows(log)) > 1 and len(truth["t_s"]) > 1 else None
    return _landing(ev, None if res.error is None else fault_text(res.error))


def _landing_row(landing: dict | None, ev, bounced: int) -> str:
    """The landing row's measured cell: the three peaks, then the two shares of the softening."""
    grf = [h.landing_peak_grf for h in ev.hops if h.landing_peak_grf]
    if landing is None:
        return f"{max(grf):.0f} N, {bounced} bounce(s)" if grf else "-"
    runs = landing["runs"]

    def one(m):
        r = runs[m]
        if r["peak_N"] is None:
            return f"{m} - ({r['error'] or 'no landing'})"
        return f"{m} {r['peak_N']:.0f} N" + (f" ({r['bounces']} bounce(s))" if r["bounces"] else "")

    cell = ", ".join(one(m) for m in LANDING_MODES)
    if "reduction_N" in landing:
        total = landing["reduction_N"]
        pct = lambda x: f" ({x / total:.0%})" if total else ""  # noqa: E731
        cell += (f"; compliant / stiff {landing['compliant_over_stiff']:.2f}: of the {total:.0f} N softening the "
                 f"buffer's share {landing['buffer_share_N']:.0f} N{pct(landing['buffer_share_N'])}, the "
                 f"impedance's {landing['impedance_share_N']:.0f} N{pct(landing['impedance_share_N'])}")
    return cell


def markdown(ev, tau_error: dict, names, args, landing: dict | None = None) -> str:
    """The README's table of a demo run: what the emulator measured beside the paper's targets."""
    hops = ev.hops
    lo = [h.liftoff_speed for h in hops]
    apex = [h.apex_rise for h in hops]
    spread = (max(apex) - min(apex)) / (sum(apex) / len(apex)) if apex else float("nan")
    bounced = sum(h.bounced for h in hops)
    te = " ".join(f"{n.split('_')[0]} {tau_error[n]['all']['rms_Nm']:.1f} N*m ({tau_error[n]['all']['raw_rms_Nm']:.1f})"
                  for n in names)
    mode = "real time, emulator and controller as processes" if args.realtime else "lockstep"
    span = lambda xs, unit: f"{min(xs):.3f}-{max(xs):.3f} {unit}" if xs else "-"  # noqa: E731
    rows = [
        (f"lift-off speed ({len(hops)} hops)", span(lo, "m/s"), "2.0 +- 0.1 m/s"),
        ("apex rise above lift-off", f"{span(apex, 'm')} (spread {spread:.1%})",
         "0.204 m +- 10 %, within 2 % of each other"),
        ("standing height after the last landing", f"{ev.stand_z_m:.4f} m", "0.68 +- 0.01 m"),
        ("peak knee torque (take-off)", f"{ev.peak_tau.get('knee', float('nan')):.0f} N*m", "680 N*m +- 15 %"),
        ("peak hip torque", f"{ev.peak_tau.get('hip', float('nan')):.0f} N*m at take-off, "
                            f"{ev.peak_tau_all.get('hip', float('nan')):.0f} N*m from the first descent on",
         "under a fifth of the knee's"),
        (f"landing peak ground force (after the first 5 ms; the baselines {BASELINE_HOPS} hop each, lockstep)"
         if landing else "landing peak ground force (after the first 5 ms)", _landing_row(landing, ev, bounced),
         "compliant <= 0.5 x stiff, below stiff-buffered" if landing else "below the stiff baseline's"),
        ("tau_hat error, RMS over the run (raw reading)", te, "below the raw reading's"),
        ("bring-up: power-on to the first descent", f"{ev.bringup.duration_s:.2f} s; peaks {ev.bringup.peaks()}"
         if ev.bringup else "-", "bounded speed and torque"),
        ("lowering: the last stand's end to the last cycle", f"{ev.lowering.duration_s:.2f} s; peaks {ev.lowering.peaks()}"
         if ev.lowering else "-", ""),
        ("fastest fall after the last landing", f"{ev.max_fall_speed_m_s:.3f} m/s", "<= 0.5 m/s"),
        ("body at rest at the end", f"{ev.rest_z_m:.4f} m", "on the stand's stop (0.30 m)"),
    ]
    ctrl = f" --controller {args.controller}" if args.controller != "compliant" else ""
    from hil.commands.emulate import as_arguments

    plant = " ".join(as_arguments(args))
    leg = ("the controller's mirror" if args.mirror else "the leg as built, [emulator.plant]"
           + (" varied" if plant else ""))
    out = [f"`hil demo --hops {args.hops}{ctrl}{' --realtime' if args.realtime else ''}{' ' + plant if plant else ''}` "
           f"({mode}; {leg}; figures from the emulator's truth log):", "",
           "| figure | measured | the paper / target |", "|---|---|---|"]
    out += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    return "\n".join(out)
