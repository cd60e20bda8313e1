"""SIGTERM / SIGINT to a child process running a control loop: the frames the
motors saw (recorded by the child's in-process peer) end with damping, then
exit motor mode, for every motor.  python-can's virtual bus is in-process only,
so the peer lives in the child and writes what it receives to a file."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from drivers_child_loop import HOLD_S
from drivers_helpers import AK80_9
from drivers.protocols import mit

CHILD = Path(__file__).with_name("drivers_child_loop.py")
STEP_KD, STEP_T = AK80_9.step("kd"), AK80_9.step("t_ff")


def frames_by_motor(path: Path) -> dict[int, list]:
    out: dict[int, list] = {}
    for line in path.read_text().splitlines():
        aid, kind, data = (line.split(" ") + [""])[:3]
        if kind == "D":
            out.setdefault(int(aid, 16), []).append(mit.decode_command(bytes.fromhex(data),
                                                                       AK80_9))
    return out


def check_safe_stop(frames: list) -> None:
    assert frames[-1] is mit.Special.EXIT_MOTOR_MODE, frames[-3:]
    before = frames[-2]
    assert isinstance(before, mit.MitCommand) and before.kp == 0.0
    assert abs(before.kd - 1.5) <= STEP_KD and abs(before.t_ff_Nm) <= STEP_T
    # the loop's own commands (kp = 50) came before the damping
    assert any(isinstance(c, mit.MitCommand) and c.kp > 40 for c in frames)


def run_child(tmp_path: Path, mode: str = "forever") -> tuple[subprocess.Popen, Path]:
    record = tmp_path / "frames.txt"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, str(CHILD), str(record), mode],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    line = proc.stdout.readline()
    if "READY" not in line:
        proc.kill()
        out, err = proc.communicate(timeout=10)
        pytest.fail(f"child did not get ready: {line!r} {out!r} {err!r}")
    return proc, record


@pytest.mark.parametrize("signum,codes", [(signal.SIGTERM, (143,)),
                                          (signal.SIGINT, (-signal.SIGINT, 130, 1))])
def test_signal_to_a_child_loop_damps_then_disables(tmp_path, signum, codes):
    proc, record = run_child(tmp_path)
    proc.send_signal(signum)
    try:
        _, err = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail("child did not exit after the signal")
    assert proc.returncode in codes, err
    frames = frames_by_motor(record)
    assert set(frames) == {1, 2}
    for mid in (1, 2):
        check_safe_stop(frames[mid])


def test_exception_in_a_child_loop_damps_then_disables(tmp_path):
    proc, record = run_child(tmp_path, "raise")
    _, err = proc.communicate(timeout=20)
    assert proc.returncode == 1 and "controller bug" in err
    for mid in (1, 2):
        check_safe_stop(frames_by_motor(record)[mid])


def damping_frames_to(record: Path, mid: int) -> int:
    """Damping frames motor `mid` received after its last control command (kp 50)."""
    frames = frames_by_motor(record).get(mid, [])
    tail = []
    for c in reversed(frames):
        if isinstance(c, mit.MitCommand) and c.kp > 40:
            break
        tail.append(c)
    return sum(1 for c in tail if isinstance(c, mit.MitCommand) and c.kp == 0 and c.kd > 1)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_second_signal_during_the_hold_disables_at_once(tmp_path, signum):
    """The first signal starts the safe stop (a HOLD_S damping hold); a second one, while the
    hold runs, cuts it short: straight to the disable, every motor, and the process ends (the
    signal is delivered again after the stop) long before the hold would have."""
    proc, record = run_child(tmp_path, "hold")
    proc.send_signal(signum)
    deadline = time.monotonic() + 20
    while damping_frames_to(record, 1) < 3:     # 3 re-sends: the hold is under way
        if time.monotonic() > deadline or proc.poll() is not None:
            proc.kill()
            pytest.fail(f"the hold did not start: {proc.communicate(timeout=10)}")
        time.sleep(0.01)
    proc.send_signal(signum)
    try:
        out, err = proc.communicate(timeout=HOLD_S / 2)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail("the second signal did not cut the hold short")
    assert proc.returncode != 0, err
    report = json.loads(out.strip().splitlines()[-1])
    assert report["cut_short_by"] == signal.Signals(signum).name
    assert report["held_s"] < HOLD_S
    assert report["not_acknowledged"] == [], report
    frames = frames_by_motor(record)
    for mid in (1, 2):
        check_safe_stop(frames[mid])
