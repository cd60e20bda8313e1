"""`hil sweep` end to end: real 1-hop runs (a few seconds each) of the controller against the
emulator, a deliberately failing plant among them; the same results.csv on 1 and 2 local workers
and on Ray; Ctrl-C keeps the finished runs."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hil.cli import main
from hil.sweep import engine
from hil.sweep.results import read_csv
from hil.sweep.spec import load_spec
from sim_backend.inprocess import InProcess

LEG = Path(__file__).resolve().parents[2] / "config" / "leg.toml"
# two plants: the leg as built, and a body twice as heavy as the controller's model (the leg,
# loaded with the model's weight, never takes it off the rig: a failure with its reason); each
# with a torque noise drawn from a range
SPEC = f"""[sweep]
config = "{LEG.as_posix()}"
hops = 1
seed = 7
runs = 1
[sweep.grid]
"emulator.plant.links.body.mass_scale" = [1.0, 2.0]
[sweep.random]
"emulator.torque_noise_Nm" = [2.0, 6.0]
"""
MASS, NOISE = "emulator.plant.links.body.mass_scale", "emulator.torque_noise_Nm"


def assert_same(a: list[dict], b: list[dict]) -> None:
    """Row for row, every column equal but the run's own wall time."""
    assert len(a) == len(b) and [list(r) for r in a] == [list(r) for r in b]
    for ra, rb in zip(a, b):
        assert {k: v for k, v in ra.items() if k != "wall_s"} == {k: v for k, v in rb.items() if k != "wall_s"}


@pytest.fixture(scope="module")
def spec_path(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("sweep") / "two.toml"
    p.write_text(SPEC)
    return p


@pytest.fixture(scope="module")
def two_workers(spec_path, tmp_path_factory):
    """The spec on the local engine, 2 workers, through the command line."""
    out = tmp_path_factory.mktemp("two-workers")
    rc = main(["sweep", str(spec_path), "-o", str(out), "--workers", "2", "--quiet"])
    return rc, out


def test_sweep_writes_rows_with_failures_as_results(two_workers):
    rc, out = two_workers
    assert rc == 0        # a failed run is a result: the sweep completed
    rows = read_csv(out / "results.csv")
    assert [r["run"] for r in rows] == ["0", "1"]
    cols = list(rows[0])
    assert cols[:6] == ["run", "seed", MASS, NOISE, "ok", "reason"] and cols[-1] == "wall_s"
    for fig in ("liftoff_speed_m_s", "apex_rise_m", "landing_peak_force_N", "stand_height_m",
                "peak_tau_knee_Nm", "peak_qdot_knee_rad_s", "tau_hat_rms_knee_Nm"):
        assert fig in cols
    good, heavy = rows
    assert float(good[MASS]) == 1.0 and float(heavy[MASS]) == 2.0
    assert 2.0 <= float(good[NOISE]) <= 6.0 and good[NOISE] == heavy[NOISE]   # draw 0 at both points
    assert good["ok"] == "True" and good["reason"] == ""
    assert float(good["liftoff_speed_m_s"]) == pytest.approx(2.0, abs=0.2)
    assert float(good["apex_rise_m"]) > 0.1
    # the whole run's peak speed: the push's (about 9 rad/s at the knee), not the bring-up's 0.6
    assert 5.0 < float(good["peak_qdot_knee_rad_s"]) < 10.5
    # the hip's peak is at the landing (tens of N*m), its take-off's about 20
    assert float(good["hops_peak_tau_hip_Nm"]) > 2 * float(good["peak_tau_hip_Nm"])
    assert float(good["hops_peak_tau_knee_Nm"]) >= float(good["peak_tau_knee_Nm"])
    # twice the model's weight: the bring-up's lift (up to 1.5 m g) never raises it off the rig,
    # and says so before any take-off against the rig
    assert heavy["ok"] == "False" and heavy["reason"].startswith("BringUpError: the body did not rise off the rig")
    assert float(good["rig_release_s"]) < float(heavy["rig_release_s"]) or math.isnan(float(heavy["rig_release_s"]))
    assert math.isnan(float(heavy["apex_rise_m"]))           # no hop was begun: no apex

    import pyarrow.parquet as pq

    t = pq.read_table(out / "results.parquet").to_pylist()
    assert [r["run"] for r in t] == [0, 1] and t[1]["ok"] is False and t[1]["reason"] == heavy["reason"]
    assert t[0]["apex_rise_m"] == float(good["apex_rise_m"])

    s = json.loads((out / "summary.json").read_text())
    assert s["runs"] == 2 and s["ok"] == 1 and s["success_rate"] == 0.5
    assert list(s["failures"].values()) == [1] and "did not rise off the rig" in next(iter(s["failures"]))
    apex = s["figures"]["apex_rise_m"]
    assert apex["n"] == 1 and apex["min"] == apex["p50"] == apex["max"] > 0.1   # the heavy run has none
    assert MASS not in s["figures"] and "wall_s" not in s["figures"] and "run" not in s["figures"]
    assert [p["ok"] for p in s["grid_points"]] == [1, 0]
    assert 50 < s["worker_peak_rss_MB"] < 2000 and not any(c.startswith("_") for c in cols)
    for png in ("histograms.png", "success.png", "pareto.png"):
        assert (out / png).stat().st_size > 5_000, png


def test_same_results_on_one_worker(two_workers, spec_path, tmp_path):
    _, out2 = two_workers
    assert main(["sweep", str(spec_path), "-o", str(tmp_path), "--workers", "1", "--quiet"]) == 0
    a, b = read_csv(out2 / "results.csv"), read_csv(tmp_path / "results.csv")
    assert_same(a, b)
    assert all(math.isfinite(float(r["wall_s"])) for r in a + b)


def test_same_results_on_ray(two_workers, spec_path, tmp_path):
    if not os.environ.get("CI"):
        pytest.importorskip("ray")      # CI installs it (tools/test.sh: .[test,ray]): no skip there
    _, out2 = two_workers
    assert main(["sweep", str(spec_path), "-o", str(tmp_path), "--engine", "ray", "--workers", "2", "--quiet"]) == 0
    assert_same(read_csv(out2 / "results.csv"), read_csv(tmp_path / "results.csv"))
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["engine_engine"] == "ray" and s["engine_cpus"] == 2


def test_engine_rows_come_in_any_order_and_sort_by_run(spec_path):
    spec = load_spec(spec_path, InProcess)
    jobs = engine.jobs_of(spec)
    assert [j.run for j in jobs] == [0, 1] and jobs[0].config_path == str(LEG)
    assert engine.jobs_of(spec) == jobs           # decided from the spec alone


def test_ctrl_c_stops_the_workers_and_keeps_the_finished_runs(tmp_path):
    spec = tmp_path / "six.toml"
    spec.write_text(f'[sweep]\nconfig = "{LEG.as_posix()}"\nhops = 1\nseed = 1\nruns = 6\n'
                    '[sweep.random]\n"emulator.torque_noise_Nm" = [2.0, 6.0]\n')
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "hil.cli", "sweep", str(spec), "-o", str(out), "--workers", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    line = ""
    while "1/6 runs" not in line:         # the first run finished
        line = proc.stderr.readline()
        assert line or proc.poll() is None, "hil sweep ended before its first run"
        assert time.monotonic() - t0 < 120
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=15)   # the workers are ended, not waited for
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr
    rows = read_csv(out / "results.csv")
    assert 1 <= len(rows) < 6 and [int(r["run"]) for r in rows] == sorted(int(r["run"]) for r in rows)
    assert json.loads((out / "summary.json").read_text())["interrupted"] is True


def test_a_run_leaves_no_reference_cycles():
    # A run's emulator, its Pinocchio model and its logs (about 8 MB) went free only in a full
    # garbage collection, which a sweep's worker seldom runs (the loop pauses the collector,
    # hil.loop.gc_paused): a worker grew 175 -> 276 MB over 20 runs. A closed MotorBus now lets
    # go of its buses, so reference counting frees the run the moment it ends.
    import collections
    import gc

    from hil.config import load_config
    from hil.sweep.run import run_config, simulate

    cfg = run_config(load_config(LEG), {}, seed=1, emulator=InProcess)
    simulate(cfg, hops=1, emulator=InProcess)   # a worker's first: the hop plan's memoised durations
    gc.collect()
    gc.set_debug(gc.DEBUG_SAVEALL)
    try:
        res, tel, truth = simulate(cfg, hops=1, emulator=InProcess)
        assert res.error is None and res.summary["hops_completed"] == 1
        del res, tel, truth
        gc.collect()
        left = collections.Counter(type(o).__qualname__ for o in gc.garbage
                                   if type(o).__module__.split(".")[0] in ("hil", "drivers", "sim_backend"))
    finally:
        gc.set_debug(0)
        gc.garbage.clear()
    assert not left, f"a run left these in reference cycles: {dict(left)}"
