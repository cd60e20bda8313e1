"""The fault matrix's own instruments: the bus trace (rounds, frame kinds, lost replies, the safe
stop check) on hand-made frame sequences, including broken safe stops it must catch; and the
controller's LinkMonitor."""

from __future__ import annotations

import random

import pytest

from drivers.protocols import mit
from hil.config import load_config
from hil.faults import BusTrace, CaseResult, Seen, _safe_stop, frame_kind
from hil.run import LinkFault, LinkMonitor

CFG = load_config()
SPECS = CFG.motor_specs({"can0": "x"})
R = mit.spec_ranges(SPECS[0])


def cmd(spec, kp=80.0, kd=4.0, t=10.0) -> bytes:
    return mit.pack_command(0.1, 0.0, kp / 36, kd / 36, t / 6, mit.spec_ranges(spec))[0]


def damping(spec) -> bytes:
    return mit.pack_command(0.0, 0.0, 0.0, 40.0 / 36, 0.0, mit.spec_ranges(spec))[0]


def reply(spec, p=0.0, err=0) -> bytes:
    return mit.encode_reply(mit.MitReply(spec.motor_id, p, 0.0, 0.0, 30, err), mit.spec_ranges(spec), 8)


class Bus:
    """Builds a frame sequence as the tap would see it."""

    def __init__(self):
        self.frames, self.t = [], 0.0

    def send(self, spec, data, answer=True, **reply_kw):
        self.t += 1e-4
        self.frames.append(Seen(self.t, "x", spec.motor_id, data))
        if answer:
            self.t += 1e-4
            self.frames.append(Seen(self.t, "x", spec.master_id, reply(spec, **reply_kw)))

    def enable(self):
        for data in (lambda s: mit.pack_command(0, 0, 0, 0, 0, mit.spec_ranges(s))[0],
                     lambda s: mit.Special.ENTER_MOTOR_MODE.frame,
                     lambda s: mit.pack_command(0, 0, 0, 0, 0, mit.spec_ranges(s))[0]):
            for s in SPECS:
                self.send(s, data(s))

    def cycles(self, n, drop=()):
        for k in range(n):
            for s in SPECS:
                self.send(s, cmd(s), answer=(k, s.joint) not in drop)

    def stop(self, damp_rounds=2):
        for _ in range(damp_rounds):
            for s in SPECS:
                self.send(s, damping(s))
        for s in SPECS:
            self.send(s, mit.Special.EXIT_MOTOR_MODE.frame)


def check(bus, fault_cycle):
    trace = BusTrace(bus.frames, SPECS)
    r = CaseResult("t", "t", "virtual", "stop")
    _safe_stop(trace, fault_cycle, r)
    return trace, r


def test_frame_kinds():
    s = SPECS[1]
    assert frame_kind(cmd(s), R) == "command"
    assert frame_kind(damping(s), R) == "damping"
    assert frame_kind(mit.pack_command(1.0, 0, 0, 0, 0, R)[0], R) == "hold"
    assert frame_kind(mit.pack_command(0, 5.0, 0, 1.0, 0, R)[0], R) == "command"   # kd toward a speed
    assert frame_kind(mit.Special.EXIT_MOTOR_MODE.frame, R) == "disable"
    assert frame_kind(mit.Special.ENTER_MOTOR_MODE.frame, R) == "enter"
    assert frame_kind(b"\x00" * 7, R) == "malformed"


def test_rounds_cycles_and_a_good_safe_stop():
    bus = Bus()
    bus.enable()
    bus.cycles(20, drop={(3, "knee"), (7, "hip_pitch")})
    bus.stop()
    trace, r = check(bus, fault_cycle=20)
    assert trace.first_command == 3 and trace.last_command == 22
    assert trace.cycle_of(trace.first_command) == 1
    assert trace.lost_replies() == 2 and trace.commands() == 40
    assert trace.cycle_of(trace.first_missing()) == 4
    assert r.problems == [] and r.damped_after == 1 and r.hold_ms is not None
    assert r.not_acknowledged == []


def test_a_command_after_the_damping_is_caught():
    bus = Bus()
    bus.enable()
    bus.cycles(5)
    for s in SPECS:
        bus.send(s, damping(s))
    bus.send(SPECS[1], cmd(SPECS[1]))            # the knee gets a command again
    bus.stop(damp_rounds=1)
    _, r = check(bus, fault_cycle=5)
    assert any("knee" in p for p in r.problems), r.problems


def test_a_motor_never_disabled_is_caught():
    bus = Bus()
    bus.enable()
    bus.cycles(5)
    for s in SPECS:
        bus.send(s, damping(s))
    bus.send(SPECS[0], mit.Special.EXIT_MOTOR_MODE.frame)
    _, r = check(bus, fault_cycle=5)
    assert r.problems == ["knee: last frame is 'damping', not disable"]


def test_disable_without_damping_first_is_caught():
    bus = Bus()
    bus.enable()
    bus.cycles(5)
    for s in SPECS:
        bus.send(s, mit.Special.EXIT_MOTOR_MODE.frame)
    _, r = check(bus, fault_cycle=5)
    assert len(r.problems) == 2 and all("not damping" in p for p in r.problems)


def test_damping_late_is_caught():
    bus = Bus()
    bus.enable()
    bus.cycles(10)
    _, r = check(bus, fault_cycle=6)              # detected at 6, still commanding to 10
    bus.stop()
    _, r = check(bus, fault_cycle=6)
    assert r.damped_after == 5 and any("> 2" in p for p in r.problems)


def test_error_code_and_soft_limit_onsets():
    bus = Bus()
    bus.enable()
    bus.cycles(3)
    bus.send(SPECS[0], cmd(SPECS[0]))
    bus.send(SPECS[1], cmd(SPECS[1]), err=1)
    bus.cycles(1)
    trace = BusTrace(bus.frames, SPECS)
    assert trace.cycle_of(trace.first_error()) == 4
    limits = {j.name: (j.q_min_rad, j.q_max_rad) for j in CFG.joints}
    assert trace.first_outside(limits) is None or trace.cycle_of(trace.first_outside(limits)) >= 1


# --- the LinkMonitor ----------------------------------------------------------------------

def test_a_joint_with_no_new_reading_for_the_watchdog_window_stops_the_run():
    mon = LinkMonitor(["a", "b"], stale_cycles=10)
    for _ in range(9):
        mon.update([True, False])               # b: nothing new, not even late
    with pytest.raises(LinkFault, match="no new reply for 10 cycles") as e:
        mon.update([True, False])
    assert e.value.joint == "b"


def test_five_percent_loss_rides_twenty_percent_stops():
    rnd = random.Random(3)
    mon = LinkMonitor(["a", "b"], stale_cycles=10)
    for _ in range(20000):
        mon.update([rnd.random() > 0.05, rnd.random() > 0.05])
    assert mon.peak_in_window < mon.limit and mon.as_dict()["loss_fraction"] == pytest.approx(0.05, abs=0.01)
    mon = LinkMonitor(["a", "b"], stale_cycles=10)
    with pytest.raises(LinkFault, match="replies lost"):
        for k in range(400):
            mon.update([rnd.random() > 0.2, rnd.random() > 0.2])
    assert 60 <= k <= 200


def test_the_loss_limit_and_window_are_the_monitors_own():
    # one stall of 21 cycles, both joints silent: 42 of a 200-cycle window's 400 replies
    for max_fraction, trips in ((0.10, True), (0.25, False)):
        mon = LinkMonitor(["a", "b"], stale_cycles=40, max_fraction=max_fraction)
        for _ in range(300):
            mon.update([True, True])
        stall = [[False, False]] * 21 + [[True, True]] * 300
        if trips:
            with pytest.raises(LinkFault, match="42 of the last 400 replies lost"):
                for new in stall:
                    mon.update(new)
        else:
            for new in stall:
                mon.update(new)
            assert mon.peak_in_window == 42 and mon.lost == 42
    mon = LinkMonitor(["a", "b"], stale_cycles=40, window=50)
    with pytest.raises(LinkFault, match="of the last 100 replies lost"):     # 10 % of 100
        for _ in range(6):
            mon.update([False, False])


def test_a_disable_re_sent_is_fine_and_a_silent_motor_is_seen_unacknowledged():
    bus = Bus()
    bus.enable()
    bus.cycles(5)
    for s in SPECS:
        bus.send(s, damping(s), answer=s.joint != "knee")
    bus.send(SPECS[0], mit.Special.EXIT_MOTOR_MODE.frame)
    for _ in range(3):                               # the knee does not answer: re-sent
        bus.send(SPECS[1], mit.Special.EXIT_MOTOR_MODE.frame, answer=False)
    _, r = check(bus, fault_cycle=5)
    assert r.problems == [] and r.not_acknowledged == ["knee"]
