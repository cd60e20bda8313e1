"""The run as a leg is run, measured (issue 13): `hil emulate` idle for a while (motors off, the
leg falls on the held body), then `hil hop` in real time as its own process: bring-up, N hops,
lowering, safe stop; `hil record` on the bus. Prints the figures from the emulator's truth log
and the frames (hil.process_run, hil.evaluate.evaluate_run).

    .venv/bin/python bench/bench_run.py [--transport udp-netns|vcan|local] [--hops 3] [--idle 3]
                                        [--rate HZ | --guest] [--no-pin] [--markdown] [--json FILE] [-o DIR]

udp-netns needs root (a private network namespace with only loopback); vcan a kernel with CAN
(or run it inside the test bench's guest: tools/vcan/uml-run -- .venv/bin/python bench/...);
local needs nothing.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, is_dataclass
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def figures(run, cfg) -> dict:
    from hil.evaluate import evaluate_run

    s = run.summary or {}
    ev = evaluate_run(str(run.log), str(run.truth), cfg.joint_names)
    stop = run.stop_check()
    frames = s.get("frames", {}).values()
    return {
        "transport": run.transport, "exit_status": run.returncode, "stderr": run.stderr,
        "rate_Hz": cfg.control.rate_Hz, "hops_completed": s.get("hops_completed"),
        "liftoff_m_s": [h.liftoff_speed for h in ev.hops], "apex_rise_m": [h.apex_rise for h in ev.hops],
        "landing_peak_grf_N": [h.landing_peak_grf for h in ev.hops],
        "stand_z_m": ev.stand_z_m, "rest_z_m": ev.rest_z_m, "max_fall_after_landing_m_s": ev.max_fall_speed_m_s,
        "bringup": ev.bringup, "lowering": ev.lowering,
        "stages": s.get("sequence", {}).get("spans"),
        "damped_after_rounds": stop.damped_after, "hold_ms": stop.hold_ms,
        "not_acknowledged": stop.not_acknowledged, "stop_problems": stop.problems,
        "cycles": s.get("cycles"), "overruns": s.get("overruns"),
        "lateness_us": s.get("cycle_lateness_us"), "compute_us": s.get("compute_us"), "bus_us": s.get("bus_us"),
        "replies_missing": sum(f["missing"] for f in frames), "replies_late": sum(f["late"] for f in frames),
        "replies_lost": (s.get("link") or {}).get("replies_lost"),
        "realtime": s.get("realtime"),
        "emulator": (run.emulator or {}).get("stats"),   # its wire: bus load, reply latency (None: at once)
    }


def markdown(f: dict) -> str:
    fmt = lambda xs, p=3: ", ".join(f"{x:.{p}f}" for x in xs)  # noqa: E731
    stage = lambda st: f"{st.duration_s:.2f} s; peaks {st.peaks()}" if st else "-"  # noqa: E731
    rows = [
        ("exit status, hops", f"{f['exit_status']}, {f['hops_completed']}"),
        ("lift-off speed", f"{fmt(f['liftoff_m_s'])} m/s"),
        ("apex rise above lift-off", f"{fmt(f['apex_rise_m'])} m"),
        ("standing height after the last landing", f"{f['stand_z_m']:.4f} m"),
        ("bring-up (power-on to the first descent)", stage(f["bringup"])),
        ("lowering (the last stand's end to the last cycle)", stage(f["lowering"])),
        ("fastest fall after the last landing", f"{f['max_fall_after_landing_m_s']:.3f} m/s"),
        ("at rest (end of the truth log)", f"{f['rest_z_m']:.4f} m"),
        ("safe stop", f"damping {f['damped_after_rounds']} round(s) after the last command, held "
                      f"{f['hold_ms'] / 1e3:.2f} s, then disable; not acknowledged: {f['not_acknowledged'] or 'none'}"),
        ("loop", f"{f['cycles']} cycles at {f['rate_Hz']:g} Hz, {f['overruns']} overruns, lateness p99 "
                 f"{f['lateness_us']['p99']:.0f} us, compute p50/p99 {f['compute_us']['p50']:.0f}/"
                 f"{f['compute_us']['p99']:.0f} us"),
        ("replies", f"{f['replies_missing']} missed their cycle, {f['replies_late']} of them arrived late, "
                    f"{f['replies_lost']} lost"),
    ]
    emu = f["emulator"] or {}
    if emu.get("reply_latency_p50_s") is not None:
        load = ", ".join(f"{x:.0%}" for x in emu.get("bus_load", {}).values())
        rows.append(("the wire (the emulator's)", f"a reply {emu['reply_latency_p50_s'] * 1e6:.0f} us after its "
                     f"command at p50 (max {emu['reply_latency_max_s'] * 1e6:.0f}), bus load {load}"))
    else:
        rows.append(("the wire (the emulator's)", "not modelled: replies at once (emulator.bus_timing = false)"))
    out = ["| figure | measured |", "| --- | --- |"]
    out += [f"| {a} | {b} |" for a, b in rows]
    return "\n".join(out)


def main(argv=None) -> int:
    from hil.benchmark.closed_loop import case_config
    from hil.config import DEFAULT_CONFIG, load_config
    from hil.process_run import guest_config, run_realtime

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--transport", default="udp-netns", choices=("udp-netns", "vcan", "local"))
    ap.add_argument("--hops", type=int, default=3)
    ap.add_argument("--idle", type=float, default=3.0, metavar="S")
    ap.add_argument("--rate", type=float, default=None, metavar="HZ", help="control rate (default: the config's)")
    ap.add_argument("--guest", action="store_true",
                    help="the leg as the vcan layer's one-CPU guest runs it (hil.process_run.guest_config)")
    ap.add_argument("--no-pin", action="store_true", help="no CPU pinning / SCHED_FIFO")
    ap.add_argument("--markdown", action="store_true")
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("-o", "--out", metavar="DIR", default=None, help="keep the logs here (default: a temp folder)")
    args = ap.parse_args(argv)
    work = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="hil-run-"))
    work.mkdir(parents=True, exist_ok=True)
    cfg_path = guest_config(work) if args.guest else case_config(DEFAULT_CONFIG, args.rate, work) if args.rate else None
    run = run_realtime(args.transport, cfg_path=cfg_path, workdir=work, hops=args.hops, idle_s=args.idle,
                       pinned=not args.no_pin)
    f = figures(run, load_config(cfg_path))
    doc = json.dumps({k: asdict(v) if is_dataclass(v) else v for k, v in f.items()}, indent=2, default=float)
    if args.json:
        Path(args.json).write_text(doc)
    print(markdown(f) if args.markdown else doc)
    print(f"files in {work}", file=sys.stderr)
    return 0 if run.returncode == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
