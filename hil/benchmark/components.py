"""Component figures, each beside its reference (in-process, median of many calls). The
emulator's figures run the in-process emulator the command module passes in (``emulator``:
``sim_backend.inprocess.InProcess``), so this module does not import it (the layer rule)."""

from __future__ import annotations

import time

import numpy as np
from hil.benchmark.timing import median_us  # noqa: E402


def components(quick: bool = False, *, emulator) -> list[dict]:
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

    # the tick's data as hil.run hands them over: plain floats
    q, zero = tuple(leg.inverse_kinematics(np.array([0.0, -0.6])).tolist()), (0.0, 0.0)
    P_a, V_a, J, g = leg.leg_state(q, zero)
    data = LegData(0.0, q, zero, zero, zero, P_a, V_a, J, [True, True], g)
    ctrl = controller_from_config(cfg, leg)
    ref = LegReference((0.0, -0.6), zero, 0.0, True)
    add("impedance + hybrid step (eq. 8-11)", median_us(
        lambda: compliant_step(data, ref, q, zero, ctrl.gains, 97.0), r), "us")
    ctrl.step(0.0, data)
    add("hop controller step (state machine, IK, eq. 8-11)", median_us(lambda: ctrl.step(0.01, data), r), "us")
    add("leg kinematics: P, V, J, g(q) (LegModel.leg_state)", median_us(lambda: leg.leg_state(q, zero), r), "us")

    ranges = mit.MitRanges(-12.5, 12.5, -65, 65, 0, 500, 0, 5, -150, 150)
    cmd = mit.MitCommand(1.0, 0.5, 20.0, 0.5, 3.0)
    frame, _ = mit.encode_command(cmd, ranges)
    reply = mit.encode_reply(mit.MitReply(1, 1.0, 0.5, 3.0, 30, 0), ranges, dlc=8)
    add("MIT command encode", median_us(lambda: mit.encode_command(cmd, ranges), r), "us",
        "wire time of the frame at 1 Mbit/s", 111.0)
    add("MIT reply decode", median_us(lambda: mit.decode_reply(reply, ranges), r), "us",
        "wire time of the frame at 1 Mbit/s", 111.0)

    leg = emulator(cfg, truth=False)
    emu = leg.emulator
    add(f"emulated control period ({emu.substeps} physics steps: motors, contact, aba)",
        median_us(leg.advance, r), "us", "control period", emu.period_s * 1e6)
    leg.close()
    rows.append(offline_speed(cfg, quick, emulator))
    return rows


def offline_cpu(cfg, runs: int, emulator, warmed=None) -> tuple[int, float]:
    """(controller cycles, CPU seconds) of ``runs`` ``hil sweep`` runs (hil.sweep.run.simulate) one
    after another, after an untimed one (imports, the memoised hop plan, warm caches): a run's
    garbage collection happens where it falls, inside a run or between two, so the span counts it
    wherever it lands (a best-of span would not). ``warmed()``, if given, is called between the
    untimed run and the timed ones. The one timing of the offline loop: the offline row below and
    bench/bench_offline.py (which splits it into its parts) both take it."""
    from hil.sweep.run import run_config, simulate

    cfg = run_config(cfg, {}, seed=1, emulator=emulator)
    simulate(cfg, hops=1, emulator=emulator)
    if warmed is not None:
        warmed()
    cycles = 0
    t0 = time.process_time()
    for _ in range(runs):
        res, _, _ = simulate(cfg, hops=1, emulator=emulator)
        cycles += res.summary["cycles"]
        del res
    return cycles, time.process_time() - t0


def offline_speed(cfg, quick: bool, emulator) -> dict:
    """Offline emulated seconds (the controller's cycles) per CPU second of ``hil sweep`` runs
    (offline_cpu): the whole hil.run loop (MotorBus, the MIT codec both ways, Kalman, the hop's
    sequence, telemetry) against the in-process emulator (SimBus: no thread, no bus, no wall
    clock), the logs in memory, the emulator's settle after each run counted; one core."""
    from hil.benchmark import tick_build

    cycles, cpu = offline_cpu(cfg, 1 if quick else 3, emulator)
    return {"component": "offline emulated hop, one hil sweep run (hil.run's loop: MotorBus on SimBus, "
                         f"codec, Kalman, hop sequence, telemetry; logs in memory; CPU time; {tick_build()})",
            "value": cycles / cfg.control.rate_Hz / cpu,
            "unit": "x real time", "reference": "target >= 20x (issue 16)", "reference_value": 20.0}
