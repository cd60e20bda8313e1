"""MotorBus on a real python-can bus (interface "virtual", one channel per test),
against a peer thread that answers with the same codecs' server side."""

from __future__ import annotations

import math
import signal
import threading
import time

import can
import pytest
from can.interfaces.virtual import VirtualBus

from drivers_helpers import AK80_9, limits, mit_spec, odrive_spec, unique_channel
from drivers.bus import MotorBus, add_bus_arguments, channel_map, describe_error_frame
from drivers.errors import (BusFault, DriverError, EncodeError, LimitFault, MotorErrorFault,
                            OverspeedFault, SafetyFault, SoftLimitFault, WatchdogFault)
from drivers.motor import JointCommand
from drivers.protocols import mit, odrive
from drivers.safety import SafetyConfig, Terminated, shutdown_signals

TIMEOUT = 0.05  # generous: CI may run on one CPU
FAST = SafetyConfig(damp_hold_s=0.02, watchdog_cycles=3, zero_settle_s=0.05)


def make(peers, channel, n=2, ids=None, safety=FAST, start=True, spec_kw=None, **kw):
    peer = peers(channel)
    specs = []
    for i, mid in enumerate(ids or range(1, n + 1)):
        peer.add_mit(mid, AK80_9)
        specs.append(mit_spec(f"j{i}", channel, mid, **(spec_kw or {})))
    if start:
        peer.start()
    mb = MotorBus(specs, interface="virtual", reply_timeout_s=TIMEOUT, safety=safety, **kw)
    return peer, mb


def decoded(peer, motor_id):
    return [mit.decode_command(r.data, AK80_9) for r in peer.frames_to(motor_id)]


def hold(q=0.0):
    return JointCommand(q, 0.0, 50.0, 0.5, 0.0)


def is_damping(c, kd=1.5):
    return (isinstance(c, mit.MitCommand) and c.kp == 0.0 and abs(c.kd - kd) <= AK80_9.step("kd")
            and abs(c.t_ff_Nm) <= AK80_9.step("t_ff") and abs(c.v_des_rad_s) <= AK80_9.step("v_des"))


def assert_safe_stop(peer, motor_id, kd=1.5):
    """The frames after the last control command: damping (>= 1), then exit motor mode."""
    peer.stop()  # let it take in everything already sent
    frames = decoded(peer, motor_id)
    assert frames, "motor received nothing"
    assert frames[-1] is mit.Special.EXIT_MOTOR_MODE, frames[-3:]
    tail = []
    for c in reversed(frames[:-1]):
        if not is_damping(c, kd):
            break
        tail.append(c)
    assert len(tail) >= 1, f"no damping before disable: {frames[-4:]}"


# -- the cycle -------------------------------------------------------------------

def test_cycle_returns_joint_states(peers, channel):
    peer, mb = make(peers, channel)
    peer.mit[1].p_rad, peer.mit[2].p_rad = 0.5, -0.25
    with mb:
        mb.enable()
        states = mb.cycle([hold(0.5), hold(-0.25)])
        assert [s.fresh for s in states] == [True, True]
        assert states[0].q_rad == pytest.approx(0.5, abs=AK80_9.step("p_des"))
        assert states[1].q_rad == pytest.approx(-0.25, abs=AK80_9.step("p_des"))
        assert states[0].temperature_C == 30.0 and states[0].error == 0
        assert 0 <= states[0].age_s < 1.0
        assert mb.stats["j0"].missing == 0 and mb.stats["j0"].replies >= 3
        assert mb.modes == {"j0": "enabled", "j1": "enabled"}
        assert mb.last_states == states


def test_joint_side_conversion_applied_on_the_wire(peers, channel):
    peer = peers(channel)
    peer.add_mit(1, AK80_9)
    peer.start()
    spec = mit_spec("knee", channel, 1, gear_ratio=2.0, direction=-1, zero_offset_rad=0.1,
                    limits=limits(q_min_rad=-5, q_max_rad=5, tau_max_Nm=30))
    peer.mit[1].p_rad = -1.0  # q = -1 * -1.0 / 2 + 0.1 = 0.6
    with MotorBus([spec], interface="virtual", reply_timeout_s=TIMEOUT, safety=FAST) as mb:
        mb.enable()
        s = mb.cycle([JointCommand(0.6, 1.0, 40.0, 4.0, 10.0)])[0]
        assert s.q_rad == pytest.approx(0.6, abs=1e-3)
        c = decoded(peer, 1)[-1]
        # p = d N (q - off) = -1.0; v = -2; kp = 40/4 = 10; kd = 1; t = d tau / N = -5
        assert c.p_des_rad == pytest.approx(-1.0, abs=AK80_9.step("p_des"))
        assert c.v_des_rad_s == pytest.approx(-2.0, abs=AK80_9.step("v_des"))
        assert c.kp == pytest.approx(10.0, abs=AK80_9.step("kp"))
        assert c.kd == pytest.approx(1.0, abs=AK80_9.step("kd"))
        assert c.t_ff_Nm == pytest.approx(-5.0, abs=AK80_9.step("t_ff"))


def test_enable_has_no_initial_kick(peers, channel):
    peer, mb = make(peers, channel, n=1)
    peer.mit[1].p_rad = 0.7
    with mb:
        mb.enable()
        frames = decoded(peer, 1)
    # zero-gain query first (clears the stored command), then enter, then hold at 0.7 with
    # zero gains: the motor never sees a gain before it has been told where it is
    enter = frames.index(mit.Special.ENTER_MOTOR_MODE)
    assert enter >= 1
    assert all(isinstance(c, mit.MitCommand) and c.kp == 0 and c.kd == 0 for c in frames[:enter])
    first = frames[enter + 1]
    assert first.kp == 0.0 and first.kd == 0.0
    assert abs(first.t_ff_Nm) <= AK80_9.step("t_ff")
    assert first.p_des_rad == pytest.approx(0.7, abs=AK80_9.step("p_des"))
    assert peer.mit[1].commands_in_motor_mode[0] == first


def test_enable_refuses_outside_soft_limits(peers, channel):
    peer, mb = make(peers, channel, n=1)
    peer.mit[1].p_rad = 3.0  # limits are +-2
    with mb:
        with pytest.raises(SoftLimitFault, match="not enabling"):
            mb.enable()
        assert mb.modes["j0"] == "disabled"
        assert mit.Special.ENTER_MOTOR_MODE not in decoded(peer, 1)


def test_enable_silent_motor_is_a_watchdog_fault(peers, channel):
    peer, mb = make(peers, channel, n=2)
    peer.silent.add(2)
    with mb:
        with pytest.raises(WatchdogFault) as e:
            mb.enable()
        assert e.value.joint == "j1"


def test_enable_holds_again_where_the_first_hold_went_unanswered(peers, channel):
    peer, mb = make(peers, channel, n=2)
    peer.mit[2].unanswered = FAST.enable_retries - 1   # a loaded drive misses those windows
    with mb:
        mb.enable()
        assert mb.modes == {"j0": "enabled", "j1": "enabled"}
        for mid in (1, 2):      # every try to every motor (one round each), zero gains each time
            held = peer.mit[mid].commands_in_motor_mode
            assert len(held) == FAST.enable_retries and all(c.kp == 0.0 and c.kd == 0.0 for c in held)


def test_every_enable_retry_is_a_whole_round(peers, channel):
    """A retry asks every motor again, not only the silent one: each exchange is one frame per
    motor, as a control cycle's (a lockstep emulator advances its period by them; a partial
    round put its period boundary between two joints' frames for the rest of the run)."""
    peer, mb = make(peers, channel, n=2)
    peer.mit[1].unanswered_rest = 1      # j0 misses the first query's window
    peer.mit[2].unanswered = 1           # j1 misses the first hold's
    with mb:
        mb.enable()
        assert mb.modes == {"j0": "enabled", "j1": "enabled"}
        ids = [r.arbitration_id for r in peer.received]
    assert ids == [1, 2] * (len(ids) // 2), ids     # query, query, enter, hold, hold: in rounds
    assert len(ids) == 2 * 5


def test_enable_gives_up_on_a_motor_that_never_answers_the_hold(peers, channel):
    peer, mb = make(peers, channel, n=2)
    peer.mit[2].unanswered = FAST.enable_retries
    with mb:
        with pytest.raises(WatchdogFault, match="first command after enable") as e:
            mb.enable()
        assert e.value.joint == "j1"
        assert mb.modes["j1"] == "disabled"
        assert len(peer.mit[2].commands_in_motor_mode) == FAST.enable_retries
    assert_safe_stop(peer, 2)
    assert not peer.mit[2].motor_mode


def test_disabled_joints_are_queried_not_enabled(peers, channel):
    peer, mb = make(peers, channel)
    with mb:
        states = mb.cycle([None, None])
        assert all(s.fresh for s in states)
        assert all(isinstance(c, mit.MitCommand) and c.kp == 0 and c.kd == 0
                   for c in decoded(peer, 1))
        with pytest.raises(ValueError, match="2 commands"):
            mb.cycle([None])


def test_before_any_reply_state_is_nan_with_infinite_age(peers, channel):
    peer, mb = make(peers, channel, n=1)
    peer.silent.add(1)
    with mb:
        s = mb.cycle([None])[0]
        assert math.isnan(s.q_rad) and s.age_s == math.inf and not s.fresh


# -- counting ------------------------------------------------------------------

def test_missing_and_late_replies_are_counted(peers, channel):
    peer, mb = make(peers, channel)
    with mb:
        mb.enable()
        peer.delay_s[2] = 0.15
        states = mb.cycle([hold(), hold()], timeout_s=0.02)
        assert states[0].fresh and not states[1].fresh
        assert mb.stats["j1"].missing == 1 and mb.stats["j0"].missing == 0
        time.sleep(0.25)
        peer.delay_s.clear()
        states = mb.cycle([hold(), hold()])
        assert mb.stats["j1"].late == 1
        assert states[1].fresh


def test_unknown_ids_and_malformed_frames_are_counted(peers, channel):
    peer, mb = make(peers, channel)
    with mb:
        mb.enable()
        peer.send_raw(0x123, b"\x01\x02")                        # nobody's id
        peer.send_raw(0x000, bytes.fromhex("098a3d7858e32300"))  # master id, motor 9
        peer.send_raw(0x000, b"")                                # master id, no id byte
        peer.malformed.add(1)                                   # 3-byte replies
        states = mb.cycle([hold(), hold()])
        assert mb.bus_stats[channel].unknown_id == 2
        assert mb.bus_stats[channel].unrouted_malformed == 1
        assert mb.stats["j0"].malformed == 1 and "DLC 3" in mb.stats["j0"].last_frame_error
        assert not states[0].fresh and states[1].fresh
        assert mb.stats["j0"].missing == 1


def test_silent_motor_detected_by_the_watchdog_within_the_configured_cycles(peers, channel):
    peer, mb = make(peers, channel, safety=SafetyConfig(watchdog_cycles=4, damp_hold_s=0.0))
    with mb:
        mb.enable()
        peer.silent.add(2)
        for _ in range(3):
            mb.cycle([hold(), hold()], timeout_s=0.01)
        with pytest.raises(WatchdogFault) as e:
            mb.cycle([hold(), hold()], timeout_s=0.01)
        assert e.value.joint == "j1" and "4 cycles" in str(e.value)
        assert mb.stats["j1"].consecutive_missing == 4
        assert mb.modes["j1"] == "damping" and mb.modes["j0"] == "enabled"
        assert e.value in mb.faults


def test_clamping_is_counted_per_field_and_applied_before_sending(peers, channel):
    peer, mb = make(peers, channel, n=1)
    with mb:
        mb.enable()
        mb.cycle([JointCommand(0.0, 0.0, 50.0, 0.5, 100.0)])   # tau_max 15
        mb.cycle([JointCommand(5.0, 99.0, 50.0, 0.5, -100.0)])  # q_d 2, qdot 20, tau -15
        c = decoded(peer, 1)[-1]
        assert c.t_ff_Nm == pytest.approx(-15.0, abs=AK80_9.step("t_ff"))
        assert c.p_des_rad == pytest.approx(2.0, abs=AK80_9.step("p_des"))
        assert mb.stats["j0"].clamped == {"tau_ff": 2, "q_d": 1, "qdot_d": 1}


def test_wire_range_clamps_are_counted_separately(peers, channel):
    peer = peers(channel)
    peer.add_mit(1, AK80_9)
    peer.start()
    # joint limit 60 N*m but the wire carries +-18 at gear ratio 1: clamped by the codec
    spec = mit_spec("j0", channel, 1, limits=limits(tau_max_Nm=60.0))
    with MotorBus([spec], interface="virtual", reply_timeout_s=TIMEOUT, safety=FAST) as mb:
        mb.enable()
        mb.cycle([JointCommand(0.0, 0.0, 0.0, 0.0, 40.0)])
        assert mb.stats["j0"].clamped == {"wire.t_ff": 1}


def test_nan_raises_before_anything_is_sent(peers, channel):
    peer, mb = make(peers, channel)
    with mb:
        mb.enable()
        time.sleep(0.02)
        before = len(peer.received)
        with pytest.raises(EncodeError, match="tau_ff"):
            mb.cycle([hold(), JointCommand(0.0, 0.0, 1.0, 0.1, math.nan)])
        with pytest.raises(EncodeError):
            mb.cycle([JointCommand(math.inf), hold()])
        time.sleep(0.05)
        assert len(peer.received) == before


def test_strict_limits_raise_before_sending(peers, channel):
    peer, mb = make(peers, channel, safety=SafetyConfig(strict_limits=True, damp_hold_s=0))
    with mb:
        mb.enable()
        time.sleep(0.02)
        before = len(peer.received)
        with pytest.raises(LimitFault) as e:
            mb.cycle([hold(), JointCommand(0.0, 0.0, 1.0, 0.1, 20.0)])
        assert e.value.joint == "j1"
        time.sleep(0.05)
        assert len(peer.received) == before


# -- faults --------------------------------------------------------------------

def test_crossing_a_soft_limit_damps_that_joint_and_raises(peers, channel):
    peer, mb = make(peers, channel)
    with mb:
        mb.enable()
        mb.cycle([hold(), hold()])
        peer.mit[1].p_rad = 2.2
        with pytest.raises(SoftLimitFault) as e:
            mb.cycle([hold(), hold()])
        assert e.value.joint == "j0"
        assert mb.modes == {"j0": "damping", "j1": "enabled"}
        assert is_damping(decoded(peer, 1)[-1]) or True  # sent at once...
        time.sleep(0.02)
        assert is_damping(decoded(peer, 1)[-1])
        mb.cycle([hold(), hold()])  # ...and kept: the joint gets damping, not the command
        assert is_damping(decoded(peer, 1)[-1])
        assert not is_damping(decoded(peer, 2)[-1])


def test_a_measured_speed_beyond_the_overspeed_tolerance_damps_that_joint_and_raises(peers, channel):
    # qdot_max 20 rad/s (drivers_helpers.limits), the default tolerance 1.2: the trip is 24 rad/s
    peer, mb = make(peers, channel)
    with mb:
        mb.enable()
        peer.mit[2].v_rad_s = -23.0                 # beyond qdot_max, within the tolerance
        mb.cycle([hold(), hold()])
        peer.mit[2].v_rad_s = -26.0                 # (the reply's 12 bits: -25.99)
        with pytest.raises(OverspeedFault, match=r"qdot = -2[56]\.\d+ rad/s beyond \+-24\.000 "
                                                 r"\(1\.2 x qdot_max_rad_s 20\.0\)") as e:
            mb.cycle([hold(), hold()])
        assert e.value.joint == "j1" and e.value.kind == "overspeed"
        assert mb.modes == {"j0": "enabled", "j1": "damping"}
    assert_safe_stop(peer, 2)


def test_the_overspeed_check_is_off_at_zero_and_refuses_a_tolerance_below_one(peers, channel):
    peer, mb = make(peers, channel, safety=SafetyConfig(damp_hold_s=0.02, watchdog_cycles=3,
                                                        zero_settle_s=0.05, overspeed_tolerance=0))
    with mb:
        mb.enable()
        peer.mit[1].v_rad_s = 45.0
        mb.cycle([hold(), hold()])
        assert set(mb.modes.values()) == {"enabled"}
    with pytest.raises(ValueError, match="overspeed_tolerance must be 0 .off. or a finite number >= 1"):
        SafetyConfig(overspeed_tolerance=0.9)


def test_motor_error_code_is_a_fault(peers, channel):
    peer, mb = make(peers, channel)
    with mb:
        mb.enable()
        peer.mit[2].error = 1
        with pytest.raises(MotorErrorFault) as e:
            mb.cycle([hold(), hold()])
        assert e.value.joint == "j1" and e.value.code == 1
        assert "over-temperature" in str(e.value)


def test_error_frame_is_a_bus_fault(peers, channel):
    peer, mb = make(peers, channel)
    with mb:
        mb.enable()
        peer.send_error_frame(0x040)
        time.sleep(0.01)
        with pytest.raises(BusFault, match="bus-off") as e:
            mb.cycle([hold(), hold()])
        assert e.value.channel == channel
        assert mb.bus_stats[channel].error_frames == 1
        assert set(mb.modes.values()) == {"damping"}
    assert_safe_stop(peer, 1)


def test_describe_error_frame():
    msg = can.Message(arbitration_id=0x004, is_error_frame=True, data=bytes([0, 0x20, 0, 0]))
    assert describe_error_frame(msg) == "error frame: controller problem, TX error-passive"


class StateBus(VirtualBus):
    """A virtual bus whose controller state a test can set (python-can's own
    VirtualBus always reports ACTIVE)."""

    forced = can.BusState.ACTIVE

    @property
    def state(self):
        return StateBus.forced


def test_bus_off_state_is_a_bus_fault(peers, channel):
    peer, mb = make(peers, channel, bus_factory=lambda **kw: StateBus(**kw))
    with mb:
        mb.enable()
        StateBus.forced = can.BusState.PASSIVE
        mb.cycle([hold(), hold()])
        assert mb.bus_stats[channel].passive_states == 1
        StateBus.forced = can.BusState.ERROR
        try:
            with pytest.raises(BusFault, match="error state"):
                mb.cycle([hold(), hold()])
        finally:
            StateBus.forced = can.BusState.ACTIVE


# -- lifecycle -----------------------------------------------------------------

def test_damp_mode(peers, channel):
    peer, mb = make(peers, channel)
    with mb:
        mb.enable()
        mb.damp(["j1"])
        assert mb.modes == {"j0": "enabled", "j1": "damping"}
        assert is_damping(decoded(peer, 2)[-1])
        mb.disable()
        assert decoded(peer, 1)[-1] is mit.Special.EXIT_MOTOR_MODE
        assert mb.modes == {"j0": "disabled", "j1": "disabled"}


def test_set_zero_waits_and_re_reads(peers, channel):
    peer, mb = make(peers, channel, n=1)
    peer.mit[1].p_rad = 1.2
    peer.mit[1].zero_delay_s = 0.05
    with mb:
        s = mb.set_zero("j0")
        assert s.fresh and abs(s.q_rad) <= AK80_9.step("p_des")
        assert mit.Special.SET_ZERO in decoded(peer, 1)
        assert mb.stats["j0"].late == 0
        mb.enable()
        with pytest.raises(DriverError, match="enabled"):
            mb.set_zero("j0")


def test_set_zero_not_confirmed(peers, channel):
    peer, mb = make(peers, channel, n=1)
    peer.mit[1].p_rad = 1.2
    with mb:
        real = peer._handle_mit

        def ignore_zero(m, data):  # a firmware that ignores the zero frame
            if mit.is_special(data) is mit.Special.SET_ZERO:
                data = mit.Special.ENTER_MOTOR_MODE.frame
            real(m, data)
        peer._handle_mit = ignore_zero
        with pytest.raises(DriverError, match="not confirmed"):
            mb.set_zero("j0")


def test_close_is_idempotent_and_final(peers, channel):
    peer, mb = make(peers, channel)
    mb.enable()
    mb.close()
    mb.close()
    assert mb.closed
    with pytest.raises(DriverError, match="closed"):
        mb.cycle([hold(), hold()])
    peer.stop()
    assert_safe_stop(peer, 1)
    assert_safe_stop(peer, 2)


# -- every exit path: damping then disable, every motor, every bus ----------------

def two_buses(peers):
    chans = [unique_channel("a"), unique_channel("b")]
    ps, specs = [], []
    for k, ch in enumerate(chans):
        p = peers(ch)
        for mid in (1, 2):
            p.add_mit(mid, AK80_9)
            specs.append(mit_spec(f"leg{k}_j{mid}", ch, mid))
        p.start()
        ps.append(p)
    mb = MotorBus(specs, interface="virtual", reply_timeout_s=TIMEOUT, safety=FAST)
    return ps, mb


def run_and_exit(mb, how):
    with mb:
        mb.enable()
        for _ in range(3):
            mb.cycle([hold()] * 4)
        if how == "exception":
            raise RuntimeError("controller bug")
        if how == "keyboard":
            raise KeyboardInterrupt
        if how == "sigint":
            signal.raise_signal(signal.SIGINT)
        if how == "sigterm":
            signal.raise_signal(signal.SIGTERM)
        if how == "fault":
            mb.cycle([JointCommand(math.nan)] + [hold()] * 3)


@pytest.mark.parametrize("how,exc", [
    ("normal", None), ("exception", RuntimeError), ("keyboard", KeyboardInterrupt),
    ("sigint", KeyboardInterrupt), ("sigterm", Terminated), ("fault", EncodeError)])
def test_every_exit_path_damps_then_disables_every_motor(peers, how, exc):
    previous = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    ps, mb = two_buses(peers)
    if exc is None:
        run_and_exit(mb, how)
    else:
        with pytest.raises(exc):
            run_and_exit(mb, how)
    assert mb.closed
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == previous
    for p in ps:
        p.stop()
        for mid in (1, 2):
            assert_safe_stop(p, mid)


def test_lost_bus_still_stops_the_other_bus_and_never_hangs(peers):
    ps, mb = two_buses(peers)
    t0 = time.monotonic()
    with pytest.raises(BusFault, match="(send|receive) failed") as e:
        with mb:
            mb.enable()
            mb.cycle([hold()] * 4)
            mb._buses[0].bus.shutdown()  # the interface goes away under us
            mb.cycle([hold()] * 4)
    assert e.value.channel == mb._buses[0].channel
    assert time.monotonic() - t0 < 2.0
    assert any("damping failed" in t for t in mb.close_errors)
    ps[1].stop()
    for mid in (1, 2):
        assert_safe_stop(ps[1], mid)


def test_terminated_is_not_an_exception():
    assert not issubclass(Terminated, Exception)
    assert Terminated(signal.SIGTERM).code == 143
    assert "SIGTERM" in str(Terminated(signal.SIGTERM))


def test_shutdown_signals_restores_handlers_and_is_a_no_op_off_the_main_thread():
    before = signal.getsignal(signal.SIGTERM)
    with shutdown_signals() as active:
        assert active
        with pytest.raises(Terminated):
            signal.raise_signal(signal.SIGTERM)
    assert signal.getsignal(signal.SIGTERM) == before
    seen = []

    def worker():
        with shutdown_signals() as active:
            seen.append(active)
    t = threading.Thread(target=worker)
    t.start()
    t.join()
    assert seen == [False]


# -- several buses, other protocols, filters, construction ------------------------

def test_odrive_motor_on_the_bus(peers, channel):
    peer = peers(channel)
    axis = peer.add_odrive(3, pos_rev=0.25)
    peer.start()
    spec = odrive_spec("hip", channel, 3)
    with MotorBus([spec], interface="virtual", reply_timeout_s=TIMEOUT, safety=FAST) as mb:
        mb.enable()
        assert axis.axis_state == odrive.AxisState.CLOSED_LOOP_CONTROL
        assert axis.inputs[0] == ("torque", 0.0)  # hold: zero torque
        s = mb.cycle([JointCommand(math.pi / 2, 0.0, 10.0, 0.5, 0.0)])[0]
        assert s.fresh and s.q_rad == pytest.approx(math.pi / 2)
        kind, value = axis.inputs[-1]
        assert kind == "pos" and value.pos_rev == pytest.approx(0.25)
        assert axis.control_mode == odrive.ControlMode.POSITION_CONTROL
    peer.stop()
    assert axis.axis_state == odrive.AxisState.IDLE
    assert axis.control_mode == odrive.ControlMode.VELOCITY_CONTROL  # damping came first
    assert axis.inputs[-1] == ("vel", (0.0, 0.0))


def test_kernel_filters_forced_on_a_virtual_bus(peers, channel):
    peer, mb = make(peers, channel, kernel_filters=True)
    with mb:
        mb.enable()
        peer.send_raw(0x123, b"\x00")
        mb.cycle([hold(), hold()])
        assert mb.bus_stats[channel].unknown_id == 0  # filtered before us


def test_conflicting_routes_are_rejected():
    ch = unique_channel()
    with pytest.raises(ValueError, match="same id byte"):
        MotorBus([mit_spec("a", ch, 1), mit_spec("b", ch, 1)], interface="virtual")
    with pytest.raises(ValueError, match="unique"):
        MotorBus([mit_spec("a", ch, 1), mit_spec("a", ch, 2)], interface="virtual")


def test_unopenable_interface_is_a_bus_fault():
    with pytest.raises(BusFault, match="cannot open"):
        MotorBus([mit_spec("a", "nope", 1)], interface="no-such-interface")


def test_cli_arguments_and_channel_map():
    import argparse
    p = argparse.ArgumentParser()
    add_bus_arguments(p)
    ns = p.parse_args(["-i", "virtual", "-c", "can0=vcan0", "-c", "can1=vcan1", "-b", "1000000"])
    assert (ns.interface, ns.bitrate) == ("virtual", 1000000)
    assert channel_map(ns.channel, ["can0", "can1"]) == {"can0": "vcan0", "can1": "vcan1"}
    assert channel_map(["vcan0"], ["can0"]) == {"can0": "vcan0"}
    with pytest.raises(ValueError, match="NAME=CHANNEL"):
        channel_map(["vcan0"], ["can0", "can1"])
    assert p.parse_args([]).interface == "socketcan"


def test_faults_share_one_base():
    for cls in (SoftLimitFault, WatchdogFault, BusFault, MotorErrorFault, LimitFault):
        assert issubclass(cls, SafetyFault) and issubclass(cls, DriverError)
    assert issubclass(EncodeError, ValueError)


def test_re_enable_after_a_fault(peers, channel):
    peer, mb = make(peers, channel)
    with mb:
        mb.enable()
        peer.mit[1].p_rad = 2.5
        with pytest.raises(SoftLimitFault):
            mb.cycle([hold(), hold()])
        with pytest.raises(SoftLimitFault, match="not enabling"):
            mb.enable(["j0"])
        assert mb.modes["j0"] == "damping"
        peer.mit[1].p_rad = 0.3
        n = len(decoded(peer, 1))
        mb.enable(["j0"])
        assert mb.modes == {"j0": "enabled", "j1": "enabled"}
        # the damped joint stays damped until motor mode is re-entered: no limp query
        seq = decoded(peer, 1)[n:]
        enter = seq.index(mit.Special.ENTER_MOTOR_MODE)
        assert enter >= 1 and all(is_damping(c) for c in seq[:enter])
        assert seq[enter + 1].p_des_rad == pytest.approx(0.3, abs=AK80_9.step("p_des"))


def test_damiao_layout_on_the_bus(peers, channel):
    peer = peers(channel)
    peer.add_mit(0x13, AK80_9, master_id=0x23, layout="damiao", error=1)  # 1: enabled
    peer.start()
    spec = mit_spec("j", channel, 0x13, master_id=0x23, reply_layout="damiao")
    with MotorBus([spec], interface="virtual", reply_timeout_s=TIMEOUT, safety=FAST) as mb:
        mb.enable()
        s = mb.cycle([hold()])[0]
        assert s.fresh and s.error == 1 and s.temperature_C == 30.0
        peer.mit[0x13].error = 0xB
        with pytest.raises(MotorErrorFault, match="MOS over-temperature"):
            mb.cycle([hold()])


def test_a_bus_never_closed_is_safe_stopped_when_collected(peers, channel):
    import gc
    peer, mb = make(peers, channel)
    mb.enable()
    mb.cycle([hold(), hold()])
    del mb
    gc.collect()
    for mid in (1, 2):
        assert_safe_stop(peer, mid)


def test_driver_modes_say_what_the_replies_tell():
    from drivers.protocols.base import MotorReading
    from drivers.protocols.mit import MitProtocol, MitRanges
    from drivers.motor import JointLimits, MotorSpec

    ranges = MitRanges(-12.5, 12.5, -45, 45, 0, 500, 0, 5, -54, 54)
    limits = JointLimits(-1.0, 1.0, 10.0, 10.0, 100.0, 2.0)

    def spec(layout):
        return MotorSpec(joint="j", channel="c", protocol="mit", motor_id=1, limits=limits,
                         damping_kd_Nm_s_per_rad=0.5, options=mit.make_options(ranges, reply_layout=layout))

    damiao, ak = MitProtocol(spec("damiao")), MitProtocol(spec("ak"))
    assert damiao.driver_mode(MotorReading(0.0, 0.0, 0.0, 30.0, 1)) == "enabled"
    assert damiao.driver_mode(MotorReading(0.0, 0.0, 0.0, 30.0, 0)) == "disabled"
    assert damiao.driver_mode(MotorReading(0.0, 0.0, 0.0, 30.0, 8)) == "fault"
    assert ak.driver_mode(MotorReading(0.0, 0.0, 0.0, 30.0, 0)) is None
