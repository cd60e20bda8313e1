"""The safe stop, per motor: failed sends retried for that motor while the others keep getting
their frames, the drivers' replies confirming damping and disable (MotorBus.stop_report), the
signal window of close(), and bus-off / error-passive told by error frames.  A virtual bus
against the peer thread (tests/drivers/drivers_peer.py); the exit paths of a whole process are
in test_motorbus_exit_paths.py."""

from __future__ import annotations

import contextlib
import errno
import json
import time

import can
import pytest
from can.interfaces.virtual import VirtualBus

from drivers_helpers import AK80_9, mit_spec, odrive_spec
from drivers import bus as bus_module
from drivers.bus import MotorBus
from drivers.errors import BusFault
from drivers.motor import JointCommand, JointLimits, MotorSpec
from drivers.protocols import mit, odrive
from drivers.protocols.base import MotorReading
from drivers.safety import SafetyConfig

TIMEOUT = 0.05
SAFETY = SafetyConfig(damp_hold_s=0.05, watchdog_cycles=3)


def hold():
    return JointCommand(0.0, 0.0, 50.0, 0.5, 0.0)


def decoded(peer, motor_id):
    return [mit.decode_command(r.data, AK80_9) for r in peer.frames_to(motor_id)]


def stop_frames(peer, motor_id):
    """What the motor received after its last control command (kp 50)."""
    frames = decoded(peer, motor_id)
    last = max(i for i, c in enumerate(frames) if isinstance(c, mit.MitCommand) and c.kp > 40)
    return frames[last + 1:]


def damped_then_disabled(frames) -> bool:
    n = next(i for i, c in enumerate(frames) if c is mit.Special.EXIT_MOTOR_MODE)
    damping = frames[:n]
    return (n >= 1 and all(isinstance(c, mit.MitCommand) and c.kp == 0 and c.kd > 1 for c in damping)
            and all(c is mit.Special.EXIT_MOTOR_MODE for c in frames[n:]))


def two_motors(peers, channel, safety=SAFETY, **kw):
    peer = peers(channel)
    for mid in (1, 2):
        peer.add_mit(mid, AK80_9)
    peer.start()
    specs = [mit_spec(f"j{mid}", channel, mid) for mid in (1, 2)]
    return peer, MotorBus(specs, interface="virtual", reply_timeout_s=TIMEOUT, safety=safety, **kw)


def run_a_little(mb):
    mb.enable()
    for _ in range(3):
        mb.cycle([hold(), hold()])


# -- what the replies confirmed ----------------------------------------------------------

def test_every_motor_acknowledges_damping_and_disable(peers, channel):
    peer, mb = two_motors(peers, channel)
    with mb:
        run_a_little(mb)
    r = mb.stop_report
    assert r.sent and r.ok and r.not_acknowledged == [] and r.message() is None
    for j in ("j1", "j2"):
        s = r.joints[j]
        assert s.damped_ack and s.disabled_ack and s.send_errors == 0
        assert s.damping_sent >= 1 and s.disable_sent == 1     # acknowledged: sent once
    assert r.held_s >= SAFETY.damp_hold_s and r.cut_short_by is None
    assert json.loads(json.dumps(r.as_dict()))["joints"]["j1"]["disabled_ack"] is True
    peer.stop()
    assert all(damped_then_disabled(stop_frames(peer, mid)) for mid in (1, 2))


def test_a_silent_motor_is_named_and_the_disable_retried_a_few_times(peers, channel):
    peer, mb = two_motors(peers, channel)
    with mb:
        run_a_little(mb)
        peer.silent.add(2)
    r = mb.stop_report
    assert r.not_acknowledged == ["j2"] and not r.ok
    assert r.joints["j1"].damped_ack and r.joints["j1"].disabled_ack
    s = r.joints["j2"]
    assert not s.damped_ack and not s.disabled_ack
    assert s.disable_sent == SAFETY.stop_attempts
    assert r.message() == f"j2 (ID 2 on {channel}): no damping or disable acknowledged"
    peer.stop()
    assert stop_frames(peer, 2).count(mit.Special.EXIT_MOTOR_MODE) == SAFETY.stop_attempts


def test_a_reader_bus_sends_nothing_and_reports_so(peers, channel):
    peer, mb = two_motors(peers, channel)
    with mb:
        mb.query()
    assert not mb.stop_report.sent and mb.stop_report.not_acknowledged == []
    peer.stop()
    assert all(isinstance(c, mit.MitCommand) and c.kd == 0 for c in decoded(peer, 1))


def test_odrive_disable_is_confirmed_by_its_heartbeat(peers, channel):
    peer = peers(channel)
    axis = peer.add_odrive(3)
    peer.start()
    with MotorBus([odrive_spec("hip", channel, 3)], interface="virtual", reply_timeout_s=TIMEOUT,
                  safety=SAFETY) as mb:
        mb.enable()
        mb.cycle([JointCommand(0.0, 0.0, 10.0, 0.5, 0.0)])
    s = mb.stop_report.joints["hip"]
    assert s.damped_ack and s.disabled_ack
    assert axis.axis_state == odrive.AxisState.IDLE


def test_confirms_per_protocol():
    lim = JointLimits(-1.0, 1.0, 10.0, 10.0, 100.0, 2.0)
    ak = mit.MitProtocol(mit_spec("a", "c", 1))
    damiao = mit.MitProtocol(MotorSpec(joint="d", channel="c", protocol="mit", motor_id=1, limits=lim,
                                       damping_kd_Nm_s_per_rad=0.5, options=mit.make_options(AK80_9, reply_layout="damiao")))
    reading = lambda status=None: MotorReading(0.0, 0.0, 0.0, 30.0, status)  # noqa: E731
    assert ak.confirms("damping", 0, reading()) and ak.confirms("disable", 0, reading())
    assert not ak.confirms("disable", 0, None)
    assert damiao.confirms("disable", 0, reading(0))          # status: disabled
    assert not damiao.confirms("disable", 0, reading(1))      # status: still enabled
    assert damiao.confirms("damping", 0, reading(1))
    od = odrive.ODriveProtocol(odrive_spec("o", "c", 3))
    hb = odrive.arbitration_id(3, odrive.CmdId.HEARTBEAT)
    od.parse(hb, odrive.encode_heartbeat(0, odrive.AxisState.CLOSED_LOOP_CONTROL))
    assert not od.confirms("disable", hb, None)
    od.parse(hb, odrive.encode_heartbeat(0, odrive.AxisState.IDLE))
    assert od.confirms("disable", hb, None)
    enc = odrive.arbitration_id(3, odrive.CmdId.GET_ENCODER_ESTIMATES)
    assert not od.confirms("disable", enc, reading()) and od.confirms("damping", enc, reading())


# -- a failed send: that motor, retried; the others go on ---------------------------------

class FlakyBus(VirtualBus):
    """A virtual bus whose sends to some ids fail (ENOBUFS, as a full TX queue): ``fail[id]``
    failures to come (-1: every one)."""

    fail: dict[int, int] = {}

    def send(self, msg, timeout=None):
        left = FlakyBus.fail.get(msg.arbitration_id, 0)
        if left:
            FlakyBus.fail[msg.arbitration_id] = left - 1 if left > 0 else left
            raise can.CanOperationError("Failed to transmit: No buffer space available",
                                        error_code=errno.ENOBUFS)
        super().send(msg, timeout)


@pytest.fixture
def flaky():
    FlakyBus.fail = {}
    yield lambda **kw: FlakyBus(**kw)
    FlakyBus.fail = {}


def test_a_transient_send_failure_is_retried_for_that_motor(peers, channel, flaky):
    peer, mb = two_motors(peers, channel, bus_factory=flaky)
    with mb:
        run_a_little(mb)
        FlakyBus.fail = {1: 3}       # the stop's first three frames to motor 1 fail
    r = mb.stop_report
    assert r.ok, r.message()
    assert r.joints["j1"].send_errors == 3 and r.joints["j2"].send_errors == 0
    assert mb.bus_stats[channel].send_errors == 3
    assert any("j1 (ID 1): damping failed" in e and "No buffer space" in e for e in mb.close_errors)
    peer.stop()
    for mid in (1, 2):
        assert damped_then_disabled(stop_frames(peer, mid))


def test_a_motor_that_can_never_be_reached_does_not_stop_the_others(peers, channel, flaky):
    peer, mb = two_motors(peers, channel, bus_factory=flaky)
    with mb:
        run_a_little(mb)
        FlakyBus.fail = {1: -1}
    r = mb.stop_report
    assert r.not_acknowledged == ["j1"]
    assert r.joints["j1"].damping_sent == 0 and r.joints["j1"].send_errors > 1
    assert r.joints["j2"].acknowledged and r.joints["j2"].damping_sent >= 2   # re-sent in the hold
    assert "sends failed" in r.message()
    peer.stop()
    assert stop_frames(peer, 1) == []
    assert damped_then_disabled(stop_frames(peer, 2))


def test_a_host_descheduled_past_the_deadline_still_waits_for_the_confirmations(peers, channel,
                                                                               monkeypatch):
    """The wait for the disable's confirmation is a budget of wall time and of wait slices: a
    process that wakes up past the deadline (a loaded host) still gives the drivers time."""
    peer, mb = two_motors(peers, channel, safety=SafetyConfig(damp_hold_s=0.0))
    run_a_little(mb)
    # the clock a second on from the moment the first disable frame has gone out (read back from
    # the stop's own count): the process descheduled right after sending it. A module attribute,
    # not a method of MotorBus patched, so that this runs on a wheel's compiled MotorBus too.
    def monotonic():
        return time.monotonic() + (1.0 if any(m.stop.disable_sent for m in mb._motors) else 0.0)

    monkeypatch.setattr(bus_module, "_monotonic", monotonic)
    mb.close()
    assert mb.stop_report.ok, mb.stop_report.message()


# -- close(): a signal before the deferral is in place does not skip the stop --------------

def test_a_signal_just_before_close_defers_signals_leaves_the_stop_to_do(peers, channel, monkeypatch):
    peer, mb = two_motors(peers, channel)
    run_a_little(mb)
    real = bus_module.signals_deferred
    calls = []

    @contextlib.contextmanager
    def signal_lands_first():
        calls.append(1)
        if len(calls) == 1:
            raise KeyboardInterrupt   # Ctrl-C in the instant before the handlers are replaced
        with real() as pending:
            yield pending

    monkeypatch.setattr(bus_module, "signals_deferred", signal_lands_first)
    with pytest.raises(KeyboardInterrupt):
        mb.close()
    assert not mb.closed and mb.stop_report is None    # nothing skipped: the stop is still due
    mb.close()                                          # atexit, __del__ or the caller
    assert mb.closed and mb.stop_report.ok
    peer.stop()
    for mid in (1, 2):
        assert damped_then_disabled(stop_frames(peer, mid))


# -- error frames: bus-off and error-passive -----------------------------------------------

def test_bus_off_error_frame_is_a_bus_fault_even_when_error_frames_are_not_fatal(peers, channel):
    peer, mb = two_motors(peers, channel, safety=SafetyConfig(error_frames_fatal=False,
                                                              damp_hold_s=0.0))
    with mb:
        run_a_little(mb)
        # controller problem, TX error-passive: counted, not a fault here
        peer.send_error_frame(0x004, bytes([0, 0x20, 0, 0, 0, 0, 0, 0]))
        mb.cycle([hold(), hold()])
        assert mb.bus_stats[channel].passive_states == 1
        peer.send_error_frame(0x040)
        with pytest.raises(BusFault, match="bus-off") as e:
            mb.cycle([hold(), hold()])
        assert e.value.channel == channel and channel in str(e.value)
        assert set(mb.modes.values()) == {"damping"}
    assert mb.bus_stats[channel].error_frames == 2
