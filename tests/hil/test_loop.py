"""The loop clock: absolute deadlines, overruns, the slot-skipping rule (a fake monotonic clock
at the lowest seam, so nothing depends on this machine's timing)."""

import pytest

import hil.loop as loop


class FakeTime:
    def __init__(self):
        self.now = 100.0

    def monotonic(self):
        self.now += 1e-6            # reading the clock takes time: the spin-wait ends
        return self.now

    def sleep(self, s):
        self.now += s

    def perf_counter(self):
        return self.now


@pytest.fixture
def fake(monkeypatch):
    ft = FakeTime()
    monkeypatch.setattr(loop.time, "monotonic", ft.monotonic)
    monkeypatch.setattr(loop.time, "sleep", ft.sleep)
    monkeypatch.setattr(loop.time, "perf_counter", ft.perf_counter)
    return ft


def test_on_time_cycles_keep_absolute_deadlines(fake):
    clock = loop.Clock(0.001)
    ts = []
    for _ in range(5):
        ts.append(clock.wait())
        fake.now += 0.0003          # the cycle's work
    assert ts == pytest.approx([0.0, 0.001, 0.002, 0.003, 0.004])
    assert clock.stats.overruns == 0 and clock.stats.consecutive_overruns == 0


def test_overruns_skip_slots_and_count_in_a_row(fake):
    clock = loop.Clock(0.001)
    clock.wait()
    fake.now += 0.0035              # a cycle that ran 3.5 periods
    t = clock.wait()
    assert clock.stats.overruns == 1 and clock.stats.consecutive_overruns == 1
    assert t == pytest.approx(0.003)  # the schedule is kept: missed slots are skipped
    fake.now += 0.0025
    clock.wait()
    assert clock.stats.consecutive_overruns == 2
    fake.now += 0.0001              # back on time
    clock.wait()
    assert clock.stats.consecutive_overruns == 0 and clock.stats.overruns == 2


def test_percentiles():
    p = loop.percentiles([1.0, 2.0, 3.0, 4.0])
    assert p["max"] == 4.0 and p["p50"] == pytest.approx(2.5)
    assert all(v != v for v in loop.percentiles([]).values())   # NaN for no samples
