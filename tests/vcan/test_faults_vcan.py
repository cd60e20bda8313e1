"""The fault matrix's rows that need processes and a kernel bus (issue 8): `hil emulate` and
`hil hop` as their own processes on vcan0 (lockstep), a tap socket in this process recording
every frame. The interface going away, the emulator process killed, SIGINT and SIGTERM to the
controller process; and `hil` on a channel that is down or does not exist: one line, non-zero.

hil.faults.run_vcan_case does the measuring and the checks (result.problems lists what failed),
the same code `hil faults --vcan vcan0` runs."""

from __future__ import annotations

import subprocess

import pytest

from drivers.rawio import LISTENER_RCVBUF_BYTES
from hil.config import load_config
from hil.faults import case, run_vcan_case

WATCHDOG = 10
JOINTS = ["hip_pitch", "knee"]


def run(key, vcan_channel, tmp_path, python, cfg_path):
    """One case with a short safe-stop hold (tests/conftest.py's short_hold_leg): fast, and the
    hold is bench/bench_safe_stop.py's subject, not these tests'."""
    r = run_vcan_case(case(key), vcan_channel, cfg_path=cfg_path, workdir=tmp_path, python=python)
    assert r.ok, (r.problems, r.extra)
    assert r.rows_lost == 0
    # the tap's socket as asked (drivers.rawio.LISTENER_RCVBUF_BYTES; the kernel reports twice the size):
    # 416 KiB, net.core.rmem_max's cap, lost frames in a CI run
    assert r.extra["tap_receive_buffer_bytes"] >= LISTENER_RCVBUF_BYTES, r.extra["tap_receive_buffer_bytes"]
    r.extra["hold_s"] = load_config(cfg_path).control.safe_stop_damp_s
    return r


def check_safe_stop(r, unacknowledged=()):
    assert r.damped_after is not None and r.damped_after <= 2
    # the hold as the tap's kernel timestamps show it: in the one-CPU guest a frame reaches the
    # tap up to a few ms after it was sent (48.97 of 50 ms seen in a CI run), so 5 ms of slack;
    # the host layer's lockstep matrix keeps 1 ms (tests/faults)
    assert r.hold_ms is not None and r.hold_ms >= r.extra["hold_s"] * 1e3 - 5, r.hold_ms
    assert r.not_acknowledged == list(unacknowledged)   # and the stop report agrees (r.ok)


@pytest.mark.parametrize("key,kind,code", [("vcan-sigint", "KeyboardInterrupt", 130),
                                           ("vcan-sigterm", "Terminated", 143)])
def test_signal_to_the_controller_process(vcan_channel, tmp_path, python, short_hold_leg, key, kind,
                                          code):
    r = run(key, vcan_channel, tmp_path, python, short_hold_leg)
    assert r.detected_by.startswith(kind + ":")
    assert r.extra["exit_status"] == code
    # caught in the cycle it arrived in, or the next. Fresh-clone CI runs once gave 13-113 here:
    # the tap's socket had 416 KiB of receive buffer, not 8 MiB (Python has no SO_RCVBUFFORCE:
    # drivers.rawio now sets Linux's), its thread stalled 185 ms in the guest and the kernel dropped
    # 93 cycles of frames, so the onset it counted was early. A tap that loses frames is now a
    # problem of the row (r.ok above: fewer replies seen than the controller got).
    assert 1 <= r.detected_after <= 2, r.detected_after
    check_safe_stop(r)


def test_emulator_process_killed(vcan_channel, tmp_path, python, short_hold_leg):
    r = run("emulator-killed", vcan_channel, tmp_path, python, short_hold_leg)
    assert r.detected_by.startswith("WatchdogFault:")
    assert r.detected_after == WATCHDOG
    check_safe_stop(r, unacknowledged=JOINTS)   # sent, and seen on vcan0, though no one obeys
    assert "not confirmed" in r.extra["stderr"][0] and "knee (ID 2" in r.extra["stderr"][0]


def test_interface_going_away(vcan_channel, vcan_link, tmp_path, python, short_hold_leg):
    """Nothing can leave a downed interface: the controller detects it at the next send, the log
    ends with the fault, and the summary says the safe stop could not reach the motors (the
    drivers' own command timeout is all that is left: see the README's note)."""
    r = run("vcan-down", vcan_channel, tmp_path, python, short_hold_leg)
    # the socket itself says so, at the next send or receive (not a watchdog's missing replies)
    assert r.detected_by.startswith("BusFault:") and "Network is down" in r.detected_by, r.detected_by
    # detected_after counts from the last command the tap saw; in the one-CPU guest the tap's
    # last frames can lag the controller's last good exchange by a few cycles (at most 3 on a
    # quiet host; 7 and 78 seen on loaded ones), so the bound is loose: the socket's error
    # above is what shows the detection is the link's own
    assert 1 <= r.detected_after <= 100, r.detected_after
    assert r.extra["close_errors"]
    assert "could not reach" in r.extra["stderr"][0]


def test_hil_on_a_channel_that_is_down(vcan_channel, vcan_link, python):
    vcan_link.down()
    try:
        for argv in (["hop", "-i", "socketcan", "-c", vcan_channel, "--yes"],
                     ["status", "-i", "socketcan", "-c", vcan_channel]):
            p = subprocess.run([python, "-m", "hil.cli", *argv], capture_output=True, text=True, timeout=120)
            lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
            assert p.returncode != 0, (argv, p.stdout, p.stderr)
            assert len(lines) == 1 and "Traceback" not in p.stderr, (argv, p.stderr)
            assert vcan_channel in lines[0] or "down" in lines[0].lower(), lines[0]
    finally:
        vcan_link.up()


@pytest.mark.parametrize("argv", [
    ["hop", "-i", "socketcan", "-c", "nosuchcan0", "--yes"],
    ["status", "-i", "socketcan", "-c", "nosuchcan0"],
])
def test_hil_on_a_channel_that_does_not_exist(vcan_channel, python, argv):
    p = subprocess.run([python, "-m", "hil.cli", *argv], capture_output=True, text=True, timeout=120)
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode != 0 and len(lines) == 1 and "Traceback" not in p.stderr, (argv, p.stderr)
    assert "nosuchcan0" in lines[0], lines[0]
