"""Lockstep determinism over a virtual bus, real-time mode, the offline mode, the drivers'
MotorBus on the emulator (SimBus seam and virtual bus), and the truth log."""

from __future__ import annotations

import csv
import io
import math

import pytest

from sim_helpers import Host, unique_channel, weight_torques

from drivers.bus import MotorBus
from drivers.motor import JointCommand, JointMap
from drivers.protocols import mit
from hil.config import G
from sim_backend.server import Emulator, EmulatorThread, Offline, Out, SimBus
from sim_backend.truth import columns
from sim_backend.config import emulator_config


def stand_pose(emu) -> list[float]:
    """The joint angles of standing at h0 with the foot sunk into the ground under the weight."""
    import numpy as np

    p = emu.plant
    sink = p.weight_N / emulator_config(emu.cfg).ground_stiffness_N_per_m
    return p.leg.inverse_kinematics(np.array([0.0, -(emu.cfg.hop.h0_m + sink)])).tolist()


def stand_pd(emu_specs, q_d, kp=2000.0, kd=60.0, tau_ff=(0.0, 0.0)):
    """Frames of one joint PD command per motor (what a controller would send)."""
    frames = []
    for i, s in enumerate(emu_specs):
        p, v, kp_m, kd_m, t = JointMap(s).to_motor(q_d[i], 0.0, kp, kd, tau_ff[i])
        frames.append((s.motor_id, mit.pack_command(p, v, kp_m, kd_m, t, mit.spec_ranges(s))[0]))
    return frames


def scripted_run(cfg, periods=300):
    """Enter motor mode, then hold the standing pose with PD; every reply byte, and the truth."""
    channel = unique_channel()
    truth = io.StringIO()
    with EmulatorThread(cfg, channel_map={"can0": channel}, truth_log=truth) as emu, Host(channel) as host:
        specs = emu.emulator.specs
        q0 = emu.emulator.plant.q_joint        # test set-up only: the controller gets no such thing
        seen = []
        for s in specs:
            host.send(s.motor_id, mit.Special.ENTER_MOTOR_MODE.frame)
        seen += [bytes(m.data) for m in host.replies(len(specs))]
        frames = stand_pd(specs, q0)
        for _ in range(periods):
            for aid, data in frames:
                host.send(aid, data)
            seen += [bytes(m.data) for m in host.replies(len(specs))]
        text = truth.getvalue()
    return seen, text, emu.report


def test_lockstep_is_deterministic(leg_cfg):
    a_replies, a_truth, a_rep = scripted_run(leg_cfg)
    b_replies, b_truth, _ = scripted_run(leg_cfg)
    assert a_replies == b_replies              # noise is seeded; time is the frames' count
    assert a_truth == b_truth
    assert a_rep.mode == "lockstep" and a_rep.stats["periods"] == 300
    assert len(set(a_replies)) > 100           # and not trivially constant


def test_truth_log_columns_and_rows(leg_cfg):
    _, text, _ = scripted_run(leg_cfg, periods=50)
    rows = list(csv.reader(io.StringIO(text)))
    head = rows[0]
    assert head[:12] == ["t_s", "z_m", "zdot_m_s", "q_hip_rad", "q_knee_rad", "qdot_hip_rad_s",
                         "qdot_knee_rad_s", "tau_hip_Nm", "tau_knee_Nm", "grf_z_N", "grf_x_N",
                         "contact"]
    assert len(rows) == 1 + 50
    assert float(rows[1][0]) == pytest.approx(0.001) and float(rows[-1][0]) == pytest.approx(0.05)
    assert columns(["shaft"], False, False) == ["t_s", "q_shaft_rad", "qdot_shaft_rad_s",
                                                "tau_shaft_Nm", "tau_em_shaft_Nm", "tau_peak_shaft_Nm"]
    assert head[-3:] == ["tau_peak_hip_Nm", "tau_peak_knee_Nm", "grf_z_peak_N"]


def test_real_time_mode_paces_with_the_clock_and_reports(leg_cfg, channel):
    with EmulatorThread(leg_cfg, channel_map={"can0": channel}, lockstep=False, duration_s=0.3) as emu, \
            Host(channel) as host:
        host.send(1, mit.Special.ENTER_MOTOR_MODE.frame)
        (r,) = host.replies(1)
        assert r.data[0] == 1
        emu._thread.join(10.0)
    rep = emu.report
    assert rep.mode == "realtime" and rep.end_reason == "duration 0.3 s"
    assert rep.emulated_s == pytest.approx(0.3)
    assert rep.real_time_factor > 0 and rep.overruns >= 0
    assert "real-time factor" in rep.line()


def test_offline_stands_the_leg_and_releases_the_rig(leg_cfg):
    with Offline(leg_cfg) as off:
        emu = off.emulator
        specs = emu.specs
        off.cycle([(s.motor_id, mit.Special.ENTER_MOTOR_MODE.frame) for s in specs])
        # joint PD around the standing pose, lengthened by what the ground gives under the
        # weight, and the weight as feed-forward: the rig lets go as the leg takes the load
        q_d = stand_pose(emu)
        frames = stand_pd(specs, q_d, kp=3000.0, kd=80.0, tau_ff=weight_torques(emu.plant.leg, q_d))
        replies = []
        for _ in range(1500):
            replies = off.cycle(frames)
        assert len(replies) == len(specs)
        assert 0.0 < emu.stats.released_at_s < 0.02
        assert not emu.plant.held and emu.plant.contact
        assert emu.plant.grf_z_N == pytest.approx(emu.plant.leg.mass_kg * G, rel=0.02)
        assert abs(emu.plant.zdot) < 0.01
        assert off.t_s == pytest.approx(1.501)


def test_motorbus_runs_on_the_emulator_through_simbus(leg_cfg):
    emu = Emulator(leg_cfg)
    with MotorBus(emu.specs, interface="sim", bus_factory=SimBus.factory(emu),
                  handle_signals=False) as bus:
        bus.enable()
        states = bus.query()
        q0 = [s.q_rad for s in states]
        true_q = emu.plant.q_joint
        assert q0 == pytest.approx(true_q, abs=2e-3)      # wire quantisation only
        q_d = stand_pose(emu)
        ff = weight_torques(emu.plant.leg, q_d)
        for _ in range(500):
            states = bus.cycle([JointCommand(q_d[i], 0.0, 3000.0, 80.0, ff[i]) for i in range(2)])
        assert all(s.fresh for s in states)
        assert [s.q_rad for s in states] == pytest.approx(emu.plant.q_joint, abs=0.02)
        assert not emu.plant.held
        assert bus.stats["knee"].missing == 0
    emu.close()


def test_simio_hands_the_replies_over_as_received_frames(leg_cfg):
    """SimIO (drivers.rawio.frame_io on a SimBus) returns the emulator's Out frames: they carry
    the fields FrameIO.recv promises (a RawFrame's), standard ids, no error or remote frame."""
    from drivers.rawio import RawFrame, frame_io
    from drivers.protocols.base import Frame

    emu = Emulator(leg_cfg)
    bus = SimBus.factory(emu)(emu.channels[0])
    fio = frame_io(bus)
    assert fio.kind == "sim-raw"
    spec = emu.specs[0]
    fio.send(Frame(spec.motor_id, mit.Special.ENTER_MOTOR_MODE.frame), None)
    f = fio.recv(0.0)
    assert fio.recv(0.0) is None
    assert f == Out(spec.channel, spec.master_id, f.data) and f.data[0] == spec.motor_id
    assert (f.arbitration_id, f.data, f.is_error_frame, f.is_extended_id, f.is_remote_frame) == tuple(
        RawFrame(spec.master_id, f.data, False, False, False))
    assert Out(spec.channel, 0x800, b"").is_extended_id
    bus.shutdown()
    emu.close()


def test_motorbus_over_a_virtual_bus(leg_cfg, channel):
    with EmulatorThread(leg_cfg, channel_map={"can0": channel}) as emu:
        specs = emu.emulator.specs
        with MotorBus(specs, interface="virtual", handle_signals=False, reply_timeout_s=5.0) as bus:
            bus.enable()
            q0 = [s.q_rad for s in bus.query()]
            for _ in range(100):
                states = bus.cycle([JointCommand(q0[i], 0.0, 3000.0, 80.0, 0.0) for i in range(2)])
            assert all(s.fresh and s.error == 0 for s in states)
            assert all(math.isfinite(s.tau_Nm) for s in states)
    assert emu.report.stats["replies_out"] == emu.report.stats["frames_in"]


def test_real_time_delayed_replies_still_arrive(leg_cfg, channel):
    with EmulatorThread(leg_cfg, channel_map={"can0": channel}, lockstep=False,
                        faults=["delay=0.02"]) as emu, Host(channel) as host:
        host.send(2, mit.Special.ENTER_MOTOR_MODE.frame)
        (r,) = host.replies(1)
        assert r.data[0] == 2
    assert emu.report.stats["delayed"] == 1 and emu.report.stats["replies_out"] == 1


def test_offline_hop_takes_off_and_lands(leg_cfg):
    """A crude push-off (stiff extension for 0.12 s): the foot leaves the ground, the leg lands
    on the compliant ground and settles back to standing; nothing blows up."""
    import numpy as np

    with Offline(leg_cfg) as off:
        emu = off.emulator
        specs, leg = emu.specs, emu.plant.leg
        off.cycle([(s.motor_id, mit.Special.ENTER_MOTOR_MODE.frame) for s in specs])
        q_stand = leg.inverse_kinematics(np.array([0.0, -leg_cfg.hop.h0_m]))
        q_ext = leg.inverse_kinematics(np.array([0.0, -0.92]))
        stand, push = stand_pd(specs, q_stand, 3000.0, 80.0), stand_pd(specs, q_ext, 6000.0, 100.0)
        z_max, flight = 0.0, 0
        for k in range(3000):
            off.cycle(push if 500 <= k < 620 else stand)
            z_max = max(z_max, emu.plant.z)
            flight += not emu.plant.contact
        assert z_max > leg_cfg.hop.h2_m                # it went up past the take-off height
        assert 100 < flight < 1500                     # and came down
        assert emu.plant.contact and abs(emu.plant.zdot) < 0.05
        assert all(d.error == 0 for d in emu.devices)


def _decoded(specs, maps, out):
    """Joint-side (q, qdot, tau) of reply frames, as the host decodes them."""
    res = []
    for s, m, o in zip(specs, maps, out):
        r = mit.decode_reply(o.data, mit.spec_ranges(s))
        res.append(m.to_joint(r.p_rad, r.v_rad_s, r.t_Nm))
    return res


def test_offline_step_equals_the_frame_path_bit_for_bit(leg_cfg):
    """Offline.step (no bytes) and Offline.cycle (the codec's frames) are the same emulator:
    same command quantisation, same replies, same noise, same leg, for a whole stand-up."""
    a, b = Offline(leg_cfg), Offline(leg_cfg)
    a.enable()
    for s in b.emulator.specs:                  # enter motor mode without simulating a period
        b.emulator.handle(s.motor_id, mit.Special.ENTER_MOTOR_MODE.frame)
    specs = b.emulator.specs
    maps = [JointMap(s) for s in specs]
    q_d = stand_pose(a.emulator)
    ff = weight_torques(a.emulator.plant.leg, q_d)
    cmds = [JointCommand(q_d[i] + 0.01 * (-1) ** i, 0.1, 3000.0, 80.0, ff[i] + 5.0) for i in range(2)]
    frames = [(s.motor_id, mit.pack_command(*m.to_motor(c.q_d_rad, c.qdot_d_rad_s, c.kp_Nm_per_rad,
                                                        c.kd_Nm_s_per_rad, c.tau_ff_Nm),
                                            mit.spec_ranges(s))[0]) for s, m, c in zip(specs, maps, cmds)]
    for _ in range(800):
        sa = a.step(cmds)
        sb = _decoded(specs, maps, b.cycle(frames))
        assert [(s.q_rad, s.qdot_rad_s, s.tau_Nm) for s in sa] == sb
        assert all(s.fresh and s.age_s == 0.0 for s in sa)
    assert not a.emulator.plant.held                              # the rig let go: a real run
    assert a.emulator.plant.full_state()[0].tolist() == b.emulator.plant.full_state()[0].tolist()
    assert a.emulator.stats.frames_in == b.emulator.stats.frames_in
    assert a.emulator.stats.replies_out == b.emulator.stats.replies_out


def test_offline_step_dropped_replies_are_stale_and_odrive_or_delay_refused(leg_cfg):
    off = Offline(leg_cfg, faults=["drop=0.5"])
    off.enable()
    q0 = off.emulator.plant.q_joint
    stale = 0
    for _ in range(200):
        states = off.step([JointCommand(q0[i], 0.0, 3000.0, 80.0, 0.0) for i in range(2)])
        for s in states:
            if not s.fresh:
                stale += 1
                assert s.age_s > 0.0
    assert 100 < stale < 300                           # about half of 400
    assert off.emulator.stats.dropped >= stale         # enable's replies may be dropped too
    with pytest.raises(ValueError, match="needs 2 commands"):
        off.step([JointCommand()])
    with pytest.raises(ValueError, match="delay.*Offline.cycle"):
        Offline(leg_cfg, faults=["delay=0.002"]).step([JointCommand(), JointCommand()])
