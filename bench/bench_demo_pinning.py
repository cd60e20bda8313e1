"""`hil demo --realtime` on a loaded machine, pinned (the default: hil.loop.process_pinning) and
floating (`--no-pin`): how many of the emulator's periods and of the controller's cycles started
late, while busy loops (one per CPU by default) compete for the CPUs.

    .venv/bin/python bench/bench_demo_pinning.py [--runs N] [--hogs K] [--hops H]

Each run is a whole demo (bring-up, hops, lowering: about 30 s); the two settings alternate.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path


def demo(out: Path, hops: int, pin: bool) -> dict:
    cmd = [sys.executable, "-m", "hil.cli", "demo", "--realtime", "--hops", str(hops), "--json", "-o", str(out)]
    done = subprocess.run(cmd + ([] if pin else ["--no-pin"]), capture_output=True, text=True, timeout=600)
    s = json.loads(done.stdout)
    emu = s.get("emulator") or {}
    return {"setting": "pinned" if pin else "floating (--no-pin)", "rc": done.returncode, "fault": s.get("fault"),
            "emulator late periods": emu.get("overruns"), "emulator max lag ms": 1e3 * emu.get("max_lag_s", float("nan")),
            "controller overruns": s.get("overruns"), "cycle lateness p99 us": s["cycle_lateness_us"]["p99"],
            "granted": f"{' '.join(s['bus']['emulator_prefix']) or '-'} / {s['realtime'] or '-'}"}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=3, help="runs of each setting (default 3)")
    p.add_argument("--hogs", type=int, default=os.cpu_count() or 1, help="busy loops beside it (default: one per CPU)")
    p.add_argument("--hops", type=int, default=1)
    args = p.parse_args(argv)
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.hogs)]
    rows = []
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for i in range(args.runs):
                for pin in (True, False):
                    r = demo(Path(tmp) / f"{i}{pin}", args.hops, pin)
                    print(json.dumps(r), file=sys.stderr, flush=True)
                    rows.append(r)
    finally:
        for h in hogs:
            h.kill()
    cols = list(rows[0])
    print(f"{args.hogs} busy loops on {os.cpu_count()} CPUs, {args.runs} runs each\n")
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for r in sorted(rows, key=lambda r: r["setting"], reverse=True):
        print("| " + " | ".join(f"{v:.1f}" if isinstance(v, float) else str(v) for v in r.values()) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
