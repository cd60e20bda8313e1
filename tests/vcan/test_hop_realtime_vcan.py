"""The run as a leg is run, on vcan0 (issue 13): the emulated leg, candump and `hil hop` as
separate processes in real time from an idle leg, on SocketCAN inside the test bench's
user-mode Linux guest. The guest has one CPU for all three, so the leg runs at the rate the
guest holds, 250 Hz, with its eq. 11 damping and take-off speed scaled for that rate
(hil.process_run.GUEST_RATE_HZ says why). The 1 kHz run is tests/hop/test_hop_realtime.py (udp_multicast in a network
namespace, both CPUs)."""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.config import load_config
from hil.evaluate import evaluate_run
from hil.faults import BusTrace
from hil.process_run import guest_config, run_realtime
from sim_backend.config import emulator_config



@pytest.fixture
def cfg_path(tmp_path) -> Path:
    return guest_config(tmp_path)


def test_idle_leg_bring_up_three_hops_lowered_on_vcan(vcan_channel, cfg_path, tmp_path):
    run = run_realtime("vcan", cfg_path=cfg_path, workdir=tmp_path / "run", hops=3, idle_s=3.0)
    assert run.returncode == 0, run.stderr
    assert run.summary["hops_completed"] == 3 and run.summary["safe_stop"]["not_acknowledged"] == []
    cfg = load_config(cfg_path)
    ev = evaluate_run(str(run.log), str(run.truth), cfg.joint_names)
    assert len(ev.hops) == 3
    for h in ev.hops:       # at 250 Hz the push falls 0.1 m/s short of the plan (1 kHz: 0.04)
        assert h.liftoff_speed == pytest.approx(cfg.hop.v1_m_s, abs=0.15)
        assert h.apex_rise == pytest.approx(h.liftoff_speed ** 2 / (2 * 9.81), rel=0.10)
    assert ev.max_fall_speed_m_s <= 0.5
    assert ev.rest_z_m == pytest.approx(emulator_config(cfg).rig_floor_m, abs=0.01)
    stop = run.stop_check()
    assert stop.problems == [] and stop.damped_after <= 2
    # the replies left as the wire delivers them, as on the host: the drive's delay, then
    # arbitration and wire time
    wire = run.emulator["stats"]
    assert wire["reply_latency_p50_s"] >= emulator_config(cfg).reply_delay_s + 100e-6, wire


def test_sigterm_mid_hop_on_vcan(vcan_channel, cfg_path, tmp_path):
    run = run_realtime("vcan", cfg_path=cfg_path, workdir=tmp_path / "run", hops=2, idle_s=1.0,
                       action="sigterm", act_in="push")
    assert run.returncode == 143 and len(run.stderr) == 1 and "Traceback" not in run.stderr[0]
    stop = run.stop_check()
    assert stop.problems == [] and stop.damped_after <= 2


def test_the_emulator_killed_mid_hop_on_vcan(vcan_channel, cfg_path, tmp_path):
    run = run_realtime("vcan", cfg_path=cfg_path, workdir=tmp_path / "run", hops=2, idle_s=1.0,
                       action="kill-emulator", act_in="push")
    assert run.returncode not in (0, None) and len(run.stderr) == 1 and "Traceback" not in run.stderr[0]
    trace = BusTrace(run.frames, run.specs)
    assert trace.rounds[trace.last_command].ts - run.t_action < 1.0
    assert run.summary["fault_kind"] in ("WatchdogFault", "LinkFault")
