"""`hil demo`: the main job. Start the emulator, hop against it over a CAN bus, write the logs
and the paper's figures, print the summary measured by the emulator.

With no bus arguments the emulator runs beside the controller on python-can's `virtual` bus
(in this process, its own thread: nothing to set up). With `-i socketcan -c vcan0` it runs as
its own process (`hil emulate`) on that bus, as on the test bench. Either way they share
nothing but the bus, and lockstep makes the run deterministic on a loaded machine.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path


def register(sub, common) -> None:
    p = sub.add_parser("demo", parents=[common], help="emulated hop end to end, with figures (the main job)",
                       description=__doc__.splitlines()[0])
    p.add_argument("--hops", metavar="N", type=int, default=5, help="number of hops (default 5)")
    p.add_argument("-o", "--out", metavar="DIR", default="out/demo", help="output folder (default out/demo)")
    p.add_argument("--controller", choices=("compliant", "stiff"), default="compliant")
    p.add_argument("--realtime", action="store_true",
                   help="pace controller and emulator with the wall clock instead of lockstep")
    p.set_defaults(func=run)


def _spawn_emulator(args, cfg_path: str, truth: Path, lockstep: bool) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "sim_backend", "-i", args.interface, "--truth-log", str(truth)]
    for c in args.channel or ():
        cmd += ["-c", c]
    if args.config:
        cmd += ["--config", cfg_path]
    if lockstep:
        cmd.append("--lockstep")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    if not line.startswith("ready"):
        proc.kill()
        err = proc.stderr.read().strip().splitlines()
        from hil.errors import CommandError
        raise CommandError(f"the emulator did not start: {(err or [line.strip() or 'no output'])[-1]}")
    return proc


def run(args) -> int:
    from hil.cli import bus_options
    from hil.commands.hop import print_summary
    from hil.config import load_config
    from hil.evaluate import evaluate_truth, torque_error
    from hil.plots import plot_run
    from hil.run import run_hop
    from hil.telemetry import read_log

    if args.hops < 1:
        raise ValueError("--hops must be at least 1")
    cfg = load_config(args.config)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log_path, truth_path = out / "telemetry.csv", out / "truth.csv"
    lockstep = not args.realtime
    in_process = args.interface in (None, "virtual") and not args.channel
    emu_proc = None
    t0 = time.monotonic()
    if in_process:
        from sim_backend.server import EmulatorThread

        channel = f"hil-demo-{os.getpid()}"
        cmap = {c: f"{channel}-{c}" for c in cfg.channels}
        interface = "virtual"
        emu = EmulatorThread(cfg, interface="virtual", channel_map=cmap, lockstep=lockstep,
                             truth_log=truth_path).start()
    else:
        opts = bus_options(args, cfg)
        interface, cmap = opts["interface"], opts["channel_map"]
        emu_proc = _spawn_emulator(args, args.config, truth_path, lockstep)
    try:
        result = run_hop(cfg, interface=interface, channel_map=cmap, mode=args.controller,
                         hops=args.hops, log_path=log_path, lockstep=lockstep, handle_signals=True)
    finally:
        if in_process:
            report = emu.stop()
        else:
            emu_proc.terminate()
            emu_proc.wait(10)
            report = None
    wall = time.monotonic() - t0
    ev = evaluate_truth(str(truth_path))
    names = cfg.joint_names
    summary = dict(result.summary)
    summary["emulator_truth"] = ev.as_dict()
    summary["tau_hat_error"] = torque_error(str(log_path), str(truth_path), names)
    if report is not None:
        summary["emulator"] = {"emulated_s": report.emulated_s, "wall_s": report.wall_s,
                               "real_time_factor": report.real_time_factor}
    figures = plot_run(read_log(log_path), out, names, read_log(truth_path))
    summary["files"] = {"telemetry": str(log_path), "truth": str(truth_path), "figures": [str(f) for f in figures]}
    summary["wall_s"] = wall
    with open(out / "summary.json", "w") as f:
        json.dump(summary, f, indent=2, default=float)
    if args.json:
        json.dump(summary, sys.stdout, indent=2, default=float)
        print()
    else:
        print_summary(result.summary, False)
        print("measured by the emulator (truth log):")
        for i, h in enumerate(ev.hops, 1):
            land = f"landing peak GRF {h.landing_peak_grf:.0f} N" if h.landing_peak_grf else "no landing"
            print(f"  hop {i}: lift-off {h.liftoff_speed:.3f} m/s, apex rise {h.apex_rise:.3f} m, {land}"
                  f"{', BOUNCED' if h.bounced else ''}")
        print("  peak torque at take-off: " + ", ".join(f"{k} {v:.1f} N*m" for k, v in ev.peak_tau.items()))
        print(f"  final standing height {ev.final_z:.4f} m")
        te = summary["tau_hat_error"]
        print("  tau_hat error (RMS over the run): " + ", ".join(
            f"{j} {te[j]['all']['rms_Nm']:.2f} N*m (raw reading {te[j]['all']['raw_rms_Nm']:.2f})" for j in names))
        print(f"files in {out}/: telemetry.csv, truth.csv, summary.json, " + ", ".join(Path(f).name for f in figures))
    if result.error is not None:
        print(f"hil demo: stopped: {type(result.error).__name__}: {result.error}", file=sys.stderr)
        return 1
    return 0
