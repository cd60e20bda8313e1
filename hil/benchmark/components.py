"""Component figures, each beside its reference (in-process, median of many calls)."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from hil.benchmark.timing import median_us  # noqa: E402


def components(quick: bool = False) -> list[dict]:
    from filterpy.kalman import KalmanFilter

    from drivers.protocols import mit
    from hil.config import load_config
    from hil.control import LegData, LegReference, compliant_step
    from hil.estimation import TorqueKalman
    from hil.hop import controller_from_config
    from hil.hop_plan import HopParams, choose_durations, plan_hop, plan_landing
    from hil.model import load_model
    from hil.planning import Knot

    r = 200 if quick else 2000
    cfg = load_config()
    leg = load_model(cfg)
    rows: list[dict] = []

    def add(name, value, unit, reference="", ref_value=None):
        rows.append({"component": name, "value": value, "unit": unit, "reference": reference,
                     "reference_value": ref_value})

    p = HopParams.from_config(cfg.hop)
    d = choose_durations(p)
    add("plan a full hop (take-off QP + landing QP)", median_us(lambda: plan_hop(p, d), r), "us",
        "target <= 100 us")
    add("re-plan the landing from a measured state", median_us(
        lambda: plan_landing(p, d, start=Knot(0.9, -1.97, 9.0)), r), "us")

    kf = TorqueKalman(2, 1e-3, 4e-4, 3.0, 6.0)
    kf.reset(np.zeros(2))
    u, z, fresh = np.array([1.0, -300.0]), np.array([1.2, -301.0]), np.ones(2, bool)
    ref_kf = KalmanFilter(dim_x=2, dim_z=2, dim_u=2)
    ref_kf.F, ref_kf.B, ref_kf.H = np.eye(2) * 0.08, np.eye(2) * 0.92, np.eye(2)
    ref_kf.Q, ref_kf.R = np.eye(2) * 9.0, np.eye(2) * 36.0
    zc, uc = z.reshape(2, 1), u.reshape(2, 1)

    def filterpy_step():
        ref_kf.predict(u=uc)
        ref_kf.update(zc)

    add("Kalman step, all joints (hil.estimation)", median_us(lambda: kf.step(u, z, fresh), r), "us",
        "filterpy KalmanFilter predict+update", median_us(filterpy_step, r))

    q = leg.inverse_kinematics(np.array([0.0, -0.6]))
    J = leg.foot_jacobian(q)
    data = LegData(0.0, q, np.zeros(2), np.zeros(2), np.zeros(2), leg.foot_position(q), np.zeros(2), J,
                   fresh, leg.gravity_torques(q))
    ctrl = controller_from_config(cfg, leg)
    ref = LegReference(np.array([0.0, -0.6]), np.zeros(2), 0.0, True)
    add("impedance + hybrid step (eq. 8-11)", median_us(
        lambda: compliant_step(data, ref, q, np.zeros(2), ctrl.gains, 97.0), r), "us")
    ctrl.step(0.0, data)
    add("hop controller step (state machine, IK, eq. 8-11)", median_us(lambda: ctrl.step(0.01, data), r), "us")
    add("leg kinematics: P, J, g(q)", median_us(
        lambda: (leg.foot_position(q), leg.foot_jacobian(q), leg.gravity_torques(q)), r), "us")

    ranges = mit.MitRanges(-12.5, 12.5, -65, 65, 0, 500, 0, 5, -150, 150)
    cmd = mit.MitCommand(1.0, 0.5, 20.0, 0.5, 3.0)
    frame, _ = mit.encode_command(cmd, ranges)
    reply = mit.encode_reply(mit.MitReply(1, 1.0, 0.5, 3.0, 30, 0), ranges, dlc=8)
    add("MIT command encode", median_us(lambda: mit.encode_command(cmd, ranges), r), "us",
        "wire time of the frame at 1 Mbit/s", 111.0)
    add("MIT reply decode", median_us(lambda: mit.decode_reply(reply, ranges), r), "us",
        "wire time of the frame at 1 Mbit/s", 111.0)

    from sim_backend.server import Emulator
    emu = Emulator(cfg, lockstep=False)
    add(f"emulated control period ({emu.substeps} physics steps: motors, contact, aba)",
        median_us(emu.advance, r), "us", "control period", emu.period_s * 1e6)
    rows.append(offline_speed(cfg, quick))
    return rows


def offline_speed(cfg, quick: bool) -> dict:
    """Offline emulated seconds per wall second: the whole hop, controller in-process, the
    emulator's frames through the same codecs (sim_backend SimBus: no thread, no wall clock)."""
    from hil.run import run_hop
    from sim_backend.server import Emulator, SimBus

    # the safe stop's hold is wall time, not emulated work: leave it out of the figure
    cfg = dataclasses.replace(cfg, control=cfg.control.model_copy(update={"safe_stop_damp_s": 0.0}))
    emu = Emulator(cfg, lockstep=True)
    t0 = time.perf_counter()
    res = run_hop(cfg, interface="virtual", lockstep=True, hops=1, handle_signals=False,
                  bus_kwargs={"bus_factory": SimBus.factory(emu)})
    wall = time.perf_counter() - t0
    emulated = res.summary["cycles"] / cfg.control.rate_Hz
    return {"component": "offline emulated hop (the whole hil.run loop: MotorBus on SimBus, codec, "
                         "Kalman, hop controller, telemetry)", "value": emulated / wall,
            "unit": "x real time", "reference": "the emulator alone, Offline.step + joint PD "
                                                "(bench/bench_emulator.py): target >= 50x",
            "reference_value": 50.0}
