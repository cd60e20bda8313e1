"""The run as a leg is run (issue 13): the emulated leg and `hil hop` as separate processes, in
real time at the config's 1 kHz, from an idle leg, over python-can's udp_multicast inside a
private network namespace that has only loopback (nothing leaves the machine; needs root, as
CI is). Every figure from the emulator's truth log or the frames on the bus (hil.process_run);
the vcan0 variant is tests/vcan/test_hop_realtime_vcan.py. The emulated leg is the one
config/leg.toml builds ([emulator.plant]), not the controller's mirror.
"""

from __future__ import annotations

import os
import shutil

import pytest

from hil.config import load_config
from hil.evaluate import evaluate_run
from hil.faults import BusTrace
from hil.process_run import run_realtime
from sim_backend.config import emulator_config

APEX = 2.0 ** 2 / (2 * 9.81)
CFG = load_config()
needs_netns = pytest.mark.skipif(os.geteuid() != 0 or shutil.which("ip") is None,
                                 reason="a private network namespace needs root and iproute2 (CI runs as root)")


def one_line(run) -> str:
    assert len(run.stderr) == 1 and "Traceback" not in run.stderr[0], run.stderr
    return run.stderr[0]


@needs_netns
def test_idle_leg_bring_up_three_hops_lowered_and_disabled(tmp_path, realtime_leg):
    run = run_realtime("udp-netns", cfg_path=realtime_leg, workdir=tmp_path, hops=3, idle_s=3.0)
    assert run.returncode == 0, run.stderr
    s = run.summary
    assert s["hops_completed"] == 3 and s["fault"] is None
    assert s["safe_stop"]["not_acknowledged"] == []                 # every driver confirmed the disable
    ev = evaluate_run(str(run.log), str(run.truth), CFG.joint_names)
    assert len(ev.hops) == 3
    for h in ev.hops:
        assert h.liftoff_speed == pytest.approx(2.0, abs=0.1)
        assert h.apex_rise == pytest.approx(APEX, rel=0.10)
    # the leg as built stands 13 mm low (its pad and mass are not the controller's: the xfail in
    # tests/hop/test_hop_built_plant.py says why), so 2 cm here
    assert ev.stand_z_m == pytest.approx(CFG.hop.h0_m, abs=0.02)
    assert ev.max_fall_speed_m_s <= 0.5                             # lowered, never dropped
    assert ev.rest_z_m == pytest.approx(emulator_config(CFG).rig_floor_m, abs=0.01)
    assert ev.truth_after_log_s > 0.5                               # the truth goes on after the last frame
    for stage in (ev.bringup, ev.lowering):
        assert max(stage.peak_tau_Nm.values()) < min(j.tau_max_Nm for j in CFG.joints)
    stop = run.stop_check()
    assert stop.problems == [] and stop.damped_after <= 2
    # the replies left as the wire delivers them: the drive's delay, then arbitration and wire time
    wire = run.emulator["stats"]
    assert wire["reply_latency_p50_s"] >= emulator_config(CFG).reply_delay_s + 100e-6, wire
    # a recording that lost frames is named, not judged as if whole: the knee's first 50 replies out
    knee = next(s for s in run.specs if s.joint == "knee")
    first = set([i for i, f in enumerate(run.frames) if f.arbitration_id == knee.master_id
                 and f.data[0] == knee.motor_id][:50])
    run.frames = [f for i, f in enumerate(run.frames) if i not in first]
    assert any("replies from knee" in p and "the tap lost frames" in p for p in run.stop_check().problems)


@needs_netns
def test_sigterm_mid_hop_damps_every_motor_within_two_periods(tmp_path, realtime_leg):
    run = run_realtime("udp-netns", cfg_path=realtime_leg, workdir=tmp_path, hops=2, idle_s=1.0,
                       action="sigterm", act_in="push")
    assert run.returncode == 143
    assert "Terminated" in one_line(run) or "SIGTERM" in one_line(run)
    stop = run.stop_check()
    assert stop.problems == [], stop.problems
    assert stop.damped_after is not None and stop.damped_after <= 2
    from hil.telemetry import data_rows, read_log
    log = read_log(run.log)
    assert log["event"][-1].startswith("fault: Terminated")
    assert len(data_rows(log)) >= run.summary["cycles"] - 1          # a row for every cycle up to the fault


@needs_netns
def test_the_emulator_killed_mid_hop_stops_the_controller(tmp_path, realtime_leg):
    # realtime_leg's 40-cycle watchdog, as the other runs here: with the default 10 a fresh-clone CI
    # run stopped on "no reply for 10 cycles" before the push, the emulator without CPU, not killed
    run = run_realtime("udp-netns", cfg_path=realtime_leg, workdir=tmp_path, hops=2, idle_s=1.0,
                       action="kill-emulator", act_in="push")
    assert run.returncode not in (0, None)
    line = one_line(run)
    assert "WatchdogFault" in line or "watchdog" in line or "link" in line, line
    trace = BusTrace(run.frames, run.specs)
    last_command_t = trace.rounds[trace.last_command].ts
    # the bound: no command after 1 s from the kill (the watchdog acts in 40 cycles here)
    assert last_command_t - run.t_action < 1.0
    assert run.summary["fault_kind"] in ("WatchdogFault", "LinkFault")
    assert run.summary["safe_stop"]["not_acknowledged"]            # nobody is there to confirm
    stop = run.stop_check()
    assert stop.damped_after is not None and stop.damped_after <= 2
