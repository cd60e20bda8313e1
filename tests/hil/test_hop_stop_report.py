"""`hil hop` and the safe stop's report: a motor whose driver did not confirm the stop is named
(joint and motor ID) on the one stderr line, and the exit status is non-zero even when the hop
itself went well. run_hop is replaced by one returning a summary with a real StopReport."""

from __future__ import annotations

import json

import pytest

from drivers.bus import JointStop, StopReport
from hil.cli import main
from hil.run import RunResult


def summary(confirmed: bool, error: BaseException | None = None) -> dict:
    joints = {"hip_pitch": JointStop("hip_pitch", "can0", 1, True, True, 120, 1),
              "knee": JointStop("knee", "can0", 2, True, confirmed, 120, 1 if confirmed else 3)}
    report = StopReport(True, 2.0, joints, held_s=2.01)
    return {"controller": "compliant", "hops_planned": 1, "hops_completed": 0 if error else 1,
            "liftoff_speed_m_s": [], "apex_rise_est_m": [], "landing_peak_F_hat_N": [],
            "cycles": 10, "overruns": 0, "compute_us": {"p50": 1.0, "p99": 2.0},
            "fault": None if error is None else f"{type(error).__name__}: {error}",
            "safe_stop": {"closed": True, "errors": [], **report.as_dict()}}


@pytest.fixture
def hop_returns(monkeypatch):
    def set_result(s: dict, error=None):
        monkeypatch.setattr("hil.run.run_hop", lambda *a, **kw: RunResult(s, None, error))
    return set_result


def test_a_hop_that_went_well_but_a_stop_not_confirmed_fails_naming_the_motor(hop_returns, capsys):
    hop_returns(summary(confirmed=False))
    assert main(["hop", "-i", "virtual", "--yes", "--json"]) == 1
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "knee (ID 2 on can0)" in lines[0] and "hip_pitch" not in lines[0]
    assert "1/1 hops done" in lines[0] and "not confirmed" in lines[0]
    assert json.loads(out)["safe_stop"]["not_acknowledged"] == ["knee"]


def test_a_confirmed_stop_is_a_clean_exit(hop_returns, capsys):
    hop_returns(summary(confirmed=True))
    assert main(["hop", "-i", "virtual", "--yes"]) == 0
    out, err = capsys.readouterr()
    assert err == "" and "every driver confirmed" in out


def test_a_fault_and_an_unconfirmed_stop_are_one_line(hop_returns, capsys):
    from drivers.errors import WatchdogFault
    e = WatchdogFault("no reply for 10 cycles", "knee")
    hop_returns(summary(confirmed=False, error=e), e)
    assert main(["hop", "-i", "virtual", "--yes"]) == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1
    assert "WatchdogFault" in lines[0] or "watchdog" in lines[0]
    assert "not confirmed: knee (ID 2 on can0): no disable acknowledged" in lines[0]
