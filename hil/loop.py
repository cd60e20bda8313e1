"""The fixed-period control loop clock (robot side).

Absolute deadlines on the monotonic clock: cycle k starts at t0 + k * period, so timing
errors do not accumulate. A cycle that starts more than one period late is an overrun; after
an overrun the schedule is kept (the loop does not try to catch up by running cycles back to
back). Lockstep mode (tests, offline) has no wall clock at all: time is k * period.

`realtime_setup()` asks for SCHED_FIFO and pins the process to one CPU where the OS allows it,
and reports what it got (`restore_scheduling` undoes it); the garbage collector is kept out of
the cycle (`gc_paused`).
"""

from __future__ import annotations

import contextlib
import gc
import os
import time
from dataclasses import dataclass, field


@dataclass
class LoopStats:
    cycles: int = 0
    overruns: int = 0
    consecutive_overruns: int = 0
    late_us: list = field(default_factory=list)      # start lateness of each cycle, us
    bus_us: list = field(default_factory=list)       # sending and waiting for the replies
    compute_us: list = field(default_factory=list)   # everything else in the cycle: decode
                                                     # to plain data, Kalman, controller, log


class Clock:
    """Paces cycles; `wait()` returns the cycle's nominal time t_s."""

    def __init__(self, period_s: float, lockstep: bool = False, spin_s: float = 0.0002):
        self.period_s = period_s
        self.lockstep = lockstep
        self.spin_s = spin_s
        self.k = 0
        self.stats = LoopStats()
        self._t0 = None
        self._start = 0.0

    def wait(self) -> float:
        if self.lockstep:
            t = self.k * self.period_s
            self._start = time.perf_counter()
        else:
            now = time.monotonic()
            if self._t0 is None:
                self._t0 = now
            deadline = self._t0 + self.k * self.period_s
            # Sleep most of the way, spin the last bit: sleep() alone wakes 50-100 us late.
            remaining = deadline - now
            if remaining > self.spin_s:
                time.sleep(remaining - self.spin_s)
            while time.monotonic() < deadline:
                pass
            now = time.monotonic()
            late = now - deadline
            self.stats.late_us.append(late * 1e6)
            if late > self.period_s:
                self.stats.overruns += 1
                self.stats.consecutive_overruns += 1
                # Keep the schedule: skip the missed slots rather than bunching cycles.
                self.k += int(late // self.period_s)
            else:
                self.stats.consecutive_overruns = 0
            t = self.k * self.period_s
            self._start = time.perf_counter()
        self.k += 1
        self.stats.cycles += 1
        return t

    def io_done(self) -> None:
        """Mark the end of the bus exchange (send + collect) of this cycle."""
        now = time.perf_counter()
        self.stats.bus_us.append((now - self._start) * 1e6)
        self._start = now

    def sent(self) -> None:
        """Mark the end of the commands' send (after done()): added to this cycle's bus time."""
        now = time.perf_counter()
        self.stats.bus_us[-1] += (now - self._start) * 1e6
        self._start = now

    def done(self) -> float:
        """Mark the end of the cycle's work; returns its host compute time (after io_done) in us."""
        now = time.perf_counter()
        us = (now - self._start) * 1e6
        self.stats.compute_us.append(us)
        self._start = now
        return us


def percentiles(xs, ps=(50, 99)) -> dict:
    """{"p50": .., "p99": .., "max": ..} of a list of timings (NaN for an empty one)."""
    import math

    import numpy as np

    if not len(xs):
        return {f"p{p}": math.nan for p in ps} | {"max": math.nan}
    a = np.asarray(xs, dtype=float)
    return {f"p{p}": float(np.percentile(a, p)) for p in ps} | {"max": float(a.max())}


def scheduling_now() -> tuple | None:
    """This thread's scheduling policy, priority and CPUs, for restore_scheduling (None where the
    OS has no such calls)."""
    if not (hasattr(os, "sched_getscheduler") and hasattr(os, "sched_getaffinity")):
        return None
    return os.sched_getscheduler(0), os.sched_getparam(0), os.sched_getaffinity(0)


def restore_scheduling(saved: tuple | None) -> None:
    """Back to what scheduling_now() saw: a process that goes on after its run (``hil demo``
    plots) does not do so at SCHED_FIFO on one CPU."""
    if saved is None:
        return
    policy, param, cpus = saved
    with contextlib.suppress(OSError):
        os.sched_setscheduler(0, policy, param)
    with contextlib.suppress(OSError):
        os.sched_setaffinity(0, cpus)


def realtime_setup(cpu: int | None = None, priority: int = 80) -> dict:
    """Best effort: SCHED_FIFO and CPU affinity. Returns what was granted (for the summary);
    scheduling_now() before it and restore_scheduling() after the run undo it."""
    got = {"sched_fifo": False, "cpu": None}
    if cpu is not None and hasattr(os, "sched_setaffinity"):
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, {cpu})
            got["cpu"] = cpu
    if hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            got["sched_fifo"] = True
        except (OSError, PermissionError):
            pass
    return got


@contextlib.contextmanager
def gc_paused(collect: bool = True):
    """No garbage collection inside the loop: collect once, freeze, disable; restore after.
    collect=False only disables: a lockstep run keeps no time, and the collection of a large
    heap (a sweep's worker) costs tens of milliseconds a run."""
    was = gc.isenabled()
    if collect:
        gc.collect()
        gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        if collect:
            gc.unfreeze()
        if was:
            gc.enable()


def process_pinning() -> tuple[list[str], int | None]:
    """Two processes (an emulator and a controller) as a control computer is set up, where the OS
    grants it: with 2+ CPUs and taskset, the emulator on the first CPU (SCHED_FIFO 60 as root,
    by chrt) and the controller on the last (its own ``--cpu``, SCHED_FIFO 80 by
    realtime_setup). The emulator's command prefix and the controller's CPU; ([], None): both
    float."""
    import shutil

    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2 or not shutil.which("taskset"):
        return [], None
    emu = ["taskset", "-c", str(cpus[0])]
    if os.geteuid() == 0 and shutil.which("chrt"):
        emu += ["chrt", "-f", "60"]
    return emu, cpus[-1]
