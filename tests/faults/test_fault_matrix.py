"""The fault matrix (issue 8), in-process rows: each fault injected during a hop against the
emulated leg over a python-can virtual bus; what the controller detects, after how many cycles,
and that every motor then received damping and disable frames, as a tap on the bus saw them;
the telemetry complete up to the fault, parseable, ending with the fault and its reason.

hil.faults does the measuring and checks (result.problems lists what failed); these tests add
each row's expected figures. Lockstep: cycles are counted in frames, never in wall time. The
processes-and-kernel rows are in tests/vcan/test_faults_vcan.py."""

from __future__ import annotations

import dataclasses

import pytest

from hil.config import load_config
from hil.commands.faults import emulated_leg
from hil.faults import CASES, FAULT_T_S, HOOK_CYCLE, case, run_case
from hil.telemetry import data_rows, read_log

WATCHDOG = 10   # config/leg.toml control.watchdog_cycles
IN_PROCESS = [c.key for c in CASES if c.transport == "virtual"]
HOLD_S = 0.05   # a short safe-stop hold keeps the matrix fast; bench/bench_safe_stop.py is about the hold
JOINTS = ["hip_pitch", "knee"]


def short_hold(cfg):
    return dataclasses.replace(cfg, control=cfg.control.model_copy(update={"safe_stop_damp_s": HOLD_S}))


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    return {}, tmp_path_factory.mktemp("faults")


def result(results, key):
    cache, work = results
    if key not in cache:
        cache[key] = run_case(case(key), cfg=short_hold(load_config()), workdir=work, emulator=emulated_leg)
    return cache[key]


def check_stop(r, kind: str, detected_after: int | None = None, unacknowledged=()):
    assert r.ok, r.problems      # includes: the controller's stop report agrees with the bus
    assert r.outcome == "stopped" and r.detected_by.startswith(kind + ":"), r.detected_by
    assert r.rows_lost == 0
    assert r.damped_after is not None and r.damped_after <= 2      # the bound
    assert r.hold_ms is not None and r.hold_ms >= HOLD_S * 1e3 - 1  # never shorter than the hold
    assert r.not_acknowledged == list(unacknowledged)
    if detected_after is not None:
        assert r.detected_after == detected_after, (r.onset_cycle, r.fault_cycle)
    log = read_log(r.log)
    assert log["event"][-1] == "fault: " + r.detected_by
    assert int(log["cycle"][-1]) == r.fault_cycle
    assert [int(log["cycle"][i]) for i in data_rows(log)] == list(range(r.fault_cycle))


def test_every_in_process_case_is_a_test():
    assert set(IN_PROCESS) == {"loss-1", "loss-5", "loss-20", "delay-20ms", "delay-5ms", "bus-off", "error-frame",
                               "overtemp", "soft-limit", "overspeed", "exception", "limit", "sigint", "sigterm"}


@pytest.mark.parametrize("key", ["loss-1", "loss-5"])
def test_small_loss_is_ridden_through_and_counted(results, key):
    r = result(results, key)
    assert r.ok, r.problems
    assert r.outcome == "rode through" and r.hops_completed == 1
    assert r.replies_lost > 0 and r.replies_lost == r.replies_lost_bus   # every loss counted
    assert r.replies_lost <= r.extra["emulator"]["dropped"]   # it also drops the stop's replies
    assert r.rows_lost == 0
    assert r.extra["peak_window_loss"] < 0.10
    assert r.damped_after == 1          # the hop's end: damping, then disable, as after a fault


def test_20_percent_loss_stops_on_the_loss_window(results):
    r = result(results, "loss-20")
    check_stop(r, "LinkFault")
    assert "replies lost" in r.detected_by
    assert 2 <= r.detected_after <= 200       # the 200-cycle window fills at about 100 cycles


def test_the_loss_limit_is_the_configs(tmp_path):
    # the same 20 % loss under control.max_reply_loss_fraction = 0.35: ridden through and counted
    cfg = short_hold(load_config())
    cfg = dataclasses.replace(cfg, control=cfg.control.model_copy(update={"max_reply_loss_fraction": 0.35}))
    ride = dataclasses.replace(case("loss-20"), expect="ride", expect_fault=())
    r = run_case(ride, cfg=cfg, workdir=tmp_path, emulator=emulated_leg)
    assert r.ok, r.problems
    assert r.outcome == "rode through" and r.hops_completed == 1
    assert 0.10 < r.extra["peak_window_loss"] < 0.35
    assert r.replies_lost == r.replies_lost_bus


def test_bus_off_silent_emulator_is_the_watchdog(results):
    check_stop(result(results, "bus-off"), "WatchdogFault", WATCHDOG, unacknowledged=JOINTS)


def test_replies_delayed_beyond_the_watchdog(results):
    r = result(results, "delay-20ms")
    check_stop(r, "WatchdogFault", WATCHDOG)
    assert r.extra["emulator"]["delayed"] > 0


def test_replies_delayed_within_the_watchdog_are_not_seen_as_a_delay(results):
    """A limitation, pinned exactly. MIT replies carry no sequence number, so in lockstep a 5 ms
    delay (5 cycles at 1 kHz) is on the wire what 5 lost replies per joint followed by one reply
    every cycle would be: the host counts the 5 cycles without a reply (under the watchdog's 10:
    neither WatchdogFault nor LinkFault), then takes every reply, 5 cycles old, as fresh. The hop
    goes on, on that stale data: the controller keeps its references inside the joint limits
    (speed references scaled down, the feed-forward saturated and counted), so nothing stops it.
    (Before the controller saturated its references, the landing's command left the limits: a
    LimitFault.)"""
    r = result(results, "delay-5ms")
    assert r.ok, r.problems
    assert r.extra["emulator"]["delayed"] > 0
    log = read_log(r.log)
    rows = data_rows(log)
    lost_in = [int(log["cycle"][i]) for i, prev in zip(rows[1:], rows)
               if log["missing"][i] > log["missing"][prev] and int(log["cycle"][i]) >= FAULT_T_S * 1000 - 10]
    assert len(lost_in) == 5 and lost_in == list(range(lost_in[0], lost_in[0] + 5)), lost_in
    # counted from 10 cycles before the fault: a reply a loaded machine missed elsewhere in the
    # run (its 10 ms lockstep deadline) is not the delay's (15 missing, 5 late seen in a CI run)
    i0 = next(i for i in rows if int(log["cycle"][i]) >= FAULT_T_S * 1000 - 10)
    assert log["missing"][rows[-1]] - log["missing"][i0] == 2 * 5, (log["missing"][i0], log["missing"][rows[-1]])
    assert log["late"][rows[-1]] - log["late"][i0] == 0
    assert r.replies_lost >= 2 * 5 and r.replies_lost_bus >= 2 * 5
    assert r.outcome == "rode through" and r.hops_completed == 1
    assert r.rows_lost == 0


def test_can_error_frame_bus_off(results):
    check_stop(result(results, "error-frame"), "BusFault", 1)


def test_over_temperature_error_code(results):
    r = result(results, "overtemp")
    check_stop(r, "MotorErrorFault", 1)
    assert "knee" in r.detected_by and "over-temperature" in r.detected_by


def test_soft_limit_crossing(results):
    r = result(results, "soft-limit")
    check_stop(r, "SoftLimitFault", 1)
    assert "knee" in r.detected_by and "0.8" in r.detected_by


def test_overspeed(results):
    # the knee's qdot_max lowered to 6 rad/s: the hop's knee passes 1.2 x 6 = 7.2 rad/s; the
    # onset is the tap's first reply beyond it, decoded from the bus, and the reply's own cycle
    # stops the run
    r = result(results, "overspeed")
    check_stop(r, "OverspeedFault", 1)
    assert "knee" in r.detected_by and "beyond +-7.200" in r.detected_by


def test_exception_inside_the_controller(results):
    r = result(results, "exception")
    check_stop(r, "RuntimeError", 1)
    assert r.fault_cycle == HOOK_CYCLE
    log = read_log(r.log)                 # the matrix's timeline still puts the hook in the push
    assert log["phase"][data_rows(log)[-1]] == "push"


def test_command_outside_the_limits_never_reaches_the_motors(results):
    r = result(results, "limit")
    check_stop(r, "LimitFault", 1)
    # damping went out in the refused command's place: the round after the fault cycle's, as
    # hil.run sends a tick's command at the end of that tick, where the bus refused it
    assert r.damped_after == 1


@pytest.mark.parametrize("key,kind", [("sigint", "KeyboardInterrupt"), ("sigterm", "Terminated")])
def test_signals_to_the_controller(results, key, kind):
    r = result(results, key)
    check_stop(r, kind, 1)
    assert r.fault_cycle == HOOK_CYCLE


def test_a_tap_that_lost_frames_is_a_problem_of_the_row(tmp_path, monkeypatch):
    """A tap that loses frames (a SocketCAN receive buffer overrun while its thread waits: a
    fresh-clone CI run's tap lost 93 cycles of them in the guest) cuts fewer rounds than there
    were, and every onset it gives is early: the row says so rather than report its figures.
    The loss is made here by taking 40 of the tap's frames out of the middle of a real run."""
    import hil.faults as faults

    stop = faults.BusTap.stop

    def lossy_stop(self):
        frames = stop(self)
        k = len(frames) // 2
        return frames[:k] + frames[k + 40:]

    monkeypatch.setattr(faults.BusTap, "stop", lossy_stop)
    r = run_case(case("sigint"), cfg=short_hold(load_config()), workdir=tmp_path, emulator=emulated_leg)
    lost = [p for p in r.problems if "the tap lost frames" in p]
    assert len(lost) == len(JOINTS), r.problems
    assert all(f"from {j}" in p for j, p in zip(JOINTS, lost)), lost
