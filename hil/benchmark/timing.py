"""Timing helpers shared by hil bench and the scripts under bench/ (one definition)."""

from __future__ import annotations

import statistics
import time


def median_us(fn, repeat: int = 2000, warm: int = 50) -> float:
    """Median wall time of one call, in us (robust to the odd preemption)."""
    for _ in range(warm):
        fn()
    samples = []
    for _ in range(repeat):
        t0 = time.perf_counter_ns()
        fn()
        samples.append(time.perf_counter_ns() - t0)
    return statistics.median(samples) / 1e3


def per_call_us(fn, repeat: int = 20000, rounds: int = 5) -> float:
    """Best of `rounds` mean call times over `repeat` calls, in us (for sub-microsecond calls,
    where timing each call alone would measure the clock)."""
    for _ in range(min(500, repeat)):
        fn()
    best = []
    for _ in range(rounds):
        t0 = time.perf_counter_ns()
        for _ in range(repeat):
            fn()
        best.append((time.perf_counter_ns() - t0) / repeat / 1e3)
    return min(best)
