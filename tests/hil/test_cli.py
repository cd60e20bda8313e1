"""The `hil` command line: plan, demo, plot (argv lists, as python-can's own CLI tests do)."""

import csv
import json
import os

import pytest

from hil.cli import main


def test_no_arguments_prints_help_and_fails(capsys):
    assert main([]) != 0
    assert "usage: hil" in capsys.readouterr().err


def test_plan_json_reports_apex_and_torque_peaks(capsys):
    assert main(["plan", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["apex_rise_m"] == pytest.approx(0.204, abs=5e-4)
    peaks = out["planned_takeoff_torque_peaks"]
    assert peaks["knee_Nm"] == pytest.approx(680, rel=0.10)
    assert peaks["hip_pitch_Nm"] < peaks["knee_Nm"] / 10
    names = [p["name"] for p in out["phases"]]
    assert names == ["stand", "descent", "push", "flight", "landing", "stand"]
    push = out["phases"][2]
    assert push["to"] == {"z_m": 0.9, "v_m_s": 2.0, "a_m_s2": 0.0}
    assert push["peak_abs_acc_m_s2"] == pytest.approx(6.46, abs=0.01)


def test_plan_csv_and_plot(tmp_path, capsys):
    csv_path, png = tmp_path / "plan.csv", tmp_path / "plan.png"
    assert main(["plan", "--csv", str(csv_path), "--dt", "0.005", "--plot", str(png)]) == 0
    rows = list(csv.DictReader(open(csv_path)))
    assert list(rows[0]) == ["t", "phase", "z", "zdot", "zddot", "zdddot"]
    assert float(rows[1]["t"]) == pytest.approx(0.005)
    assert {r["phase"] for r in rows} == {"stand", "descent", "push", "flight", "landing"}
    assert max(float(r["z"]) for r in rows) == pytest.approx(0.9 + 0.204, abs=2e-3)
    assert png.stat().st_size > 10_000


def test_demo_writes_logs_figures_and_truth_summary(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--hops", "1", "-o", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    hop = summary["emulator_truth"]["hops"][0]
    assert hop["liftoff_speed"] == pytest.approx(2.0, abs=0.1)
    for name in ("telemetry.csv", "truth.csv", "summary.json", "fig5_joints.png", "fig6_body.png", "fig7_foot.png"):
        assert (out / name).stat().st_size > 0
    # hil plot redraws the figures from the logs
    again = tmp_path / "again"
    assert main(["plot", str(out / "telemetry.csv"), "--truth", str(out / "truth.csv"), "-o", str(again)]) == 0
    assert sorted(p.name for p in again.iterdir()) == ["fig5_joints.png", "fig6_body.png", "fig7_foot.png"]


def test_demo_mcap_and_live(tmp_path, capsys):
    """--mcap: the logs as MCAP, evaluated and plotted from them; --live (port 0: any free one)
    serves them meanwhile, and stops with the run."""
    out = tmp_path / "demo"
    assert main(["demo", "--hops", "1", "--mcap", "--live", "127.0.0.1:0", "-o", str(out), "--json"]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert summary["emulator_truth"]["hops"][0]["liftoff_speed"] == pytest.approx(2.0, abs=0.1)
    assert summary["files"]["telemetry"].endswith("telemetry.mcap") and summary["files"]["truth"].endswith("truth.mcap")
    assert not (out / "telemetry.csv").exists() and len(summary["files"]["figures"]) == 3
    live = summary["live"]
    assert live["port"] > 0 and live["subscribed"] == [] and live["messages"] == 0 and f"ws://127.0.0.1:{live['port']}" in captured.err
    import socket
    with pytest.raises(OSError):       # the server stopped with the run
        socket.create_connection(("127.0.0.1", live["port"]), timeout=1).close()


def test_hop_refuses_without_confirmation(capsys):
    assert main(["hop", "-i", "virtual", "-c", "nobody-home"]) != 0
    err = capsys.readouterr().err
    assert "not confirmed" in err and "--yes" in err and len(err.strip().splitlines()) == 1


def test_demo_realtime_runs_the_emulator_as_its_own_process(tmp_path, capsys, realtime_short_hold_leg):
    """`hil demo --realtime`: the emulator a process of its own on the local bus, idle first,
    the run from where the leg fell, the truth going on after the controller's last frame."""
    out = tmp_path / "rt"
    before = os.sched_getscheduler(0), os.sched_getaffinity(0)
    rc = main(["demo", "--realtime", "--hops", "1", "--idle", "1", "--settle", "0.5", "--config",
               str(realtime_short_hold_leg), "-o", str(out), "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert rc == 0, (summary.get("fault"), summary.get("emulator", {}).get("max_lag_s"))
    ev = summary["emulator_truth"]
    assert len(ev["hops"]) == 1 and ev["hops"][0]["liftoff_speed"] == pytest.approx(2.0, abs=0.1)
    assert ev["max_fall_speed_m_s"] <= 0.5 and ev["truth_after_log_s"] > 0.3
    assert summary["bus"]["interface"] == "local"                # processes, not an in-process thread
    # set up as a control computer, as far as this machine grants it (hil.loop.process_pinning)
    from hil.loop import process_pinning
    prefix, cpu = process_pinning()
    assert summary["bus"]["emulator_prefix"] == prefix
    assert summary["realtime"] == ({} if cpu is None else {"sched_fifo": os.geteuid() == 0, "cpu": cpu})
    assert (os.sched_getscheduler(0), os.sched_getaffinity(0)) == before    # put back after the run
