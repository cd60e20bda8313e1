"""Where one offline tick goes: a ``hil sweep`` run (hil.sweep.run.simulate) with a timer around
the emulator (its frames, and the period each round of frames completes), the controller's step,
and MotorBus's send and collect; the rest is the loop around them. Microseconds per 1 kHz tick,
CPU time over N runs one after another (after one untimed run): a run's garbage collection
happens where it falls, inside a run or between two, so the span counts it wherever it lands.

    .venv/bin/python bench/bench_offline.py [--repeat N]

It runs whichever build is installed: an editable install's pure Python, or a wheel's compiled
tick (CMakeLists.txt HIL_COMPILE_TICK; about 1.5x faster); the first line says which.

The timers cost about 0.3 us each, five of them a tick, and are counted in their parts.
"""

from __future__ import annotations

import argparse
import sys
import time


def _timed(module, cls_name: str, methods: dict[str, str], acc: dict) -> None:
    """Time ``methods`` (name -> label) of ``module.cls_name`` by a subclass put in its place in
    the module that builds it: a wheel's compiled classes are extension types, whose own
    methods cannot be replaced (sim_backend/server.pxd and the others)."""
    cls = getattr(module, cls_name)
    pc = time.perf_counter

    def timing(f, label):
        def timed(*a, **k):
            t = pc()
            try:
                return f(*a, **k)
            finally:
                acc[label] = acc.get(label, 0.0) + pc() - t
        return timed
    setattr(module, cls_name, type(cls_name, (cls,), {name: timing(getattr(cls, name), label)
                                                      for name, label in methods.items()}))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args(argv)

    import hil.run as run
    import hil.sequence as sequence
    import sim_backend.inprocess as inprocess
    from hil.benchmark import tick_build
    from hil.benchmark.components import offline_cpu
    from hil.config import load_config

    acc: dict[str, float] = {}
    _timed(inprocess, "Emulator", {"handle": "emulator"}, acc)       # advance() runs inside handle()
    _timed(sequence, "RunSequence", {"step": "controller"}, acc)
    _timed(run, "MotorBus", {"send": "send", "collect": "collect"}, acc)   # handle() runs inside send()
    n, cpu = offline_cpu(load_config(), args.repeat, inprocess.InProcess, warmed=acc.clear)   # the untimed run out
    us = {k: v / n * 1e6 for k, v in acc.items()}
    loop = cpu / n * 1e6
    parts = {"the controller's step (hil.sequence)": us["controller"],
             "the emulator: its frames and periods (sim_backend.server)": us["emulator"],
             "MotorBus send + collect, the emulator's share out": us["send"] - us["emulator"] + us["collect"],
             "the loop around them (hil.run: readings, Kalman, kinematics, links, telemetry)":
                 loop - us["controller"] - us["send"] - us["collect"]}
    print(f"{args.repeat} runs, {n} ticks, {cpu:.2f} s CPU: {loop:.1f} us a tick, {1e3 / loop:.1f}x real time at 1 kHz "
          f"(the emulator's settle after the run included); {tick_build()}")
    for k, v in parts.items():
        print(f"  {v:6.1f} us  {k}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
