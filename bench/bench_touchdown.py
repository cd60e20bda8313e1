"""When the controller sees touchdown, against the emulator's truth: hop.touchdown_foot_speed_m_s
off (F_hat_z or compression only, hil.hop) and on, over the first N plants of a sweep spec's
draws (config/sweeps/touchdown.toml's: the config's [emulator.randomize] ranges), one hop each,
offline (hil.sweep.run.simulate: the real loop, the emulator through the codec, lockstep).

    .venv/bin/python bench/bench_touchdown.py [--runs N] [--speeds 0 0.3] [--spec SPEC.toml]

Per setting, over the runs (min / median / max):
  switch after contact  the landing phase's first tick less the truth's touchdown (the hop's
                        in hil.evaluate), ms (the telemetry's clock put on the truth's:
                        align_offset_s)
  hip peak              |tau_hip| in the truth from 20 ms before that contact to 80 ms after, N*m
  landing peak          the truth's ground force peak of the landing (hil.evaluate's), N
and, for the foot-speed criterion's margin, the foot's speed V_a,z (up, towards the hip) in the
air: after MIN_FLIGHT_S until 3.5 ms before the contact (the readings lag the truth by a period
or two), anywhere and where the criterion counts (falling, the foot within
TOUCHDOWN_ARM_CLEARANCE_M of the predicted ground).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def one(args) -> dict:
    spec_path, speed, task = args
    from hil.evaluate import evaluate_run
    from hil.hop import MIN_FLIGHT_S, TOUCHDOWN_ARM_CLEARANCE_M
    from hil.model import load_model
    from hil.sweep.run import run_config, simulate
    from hil.sweep.spec import load_spec, resolve
    from hil.telemetry import data_rows
    from sim_backend.inprocess import InProcess

    spec = load_spec(spec_path, InProcess)
    values = {**resolve(spec.base, task.values, InProcess), "hop.touchdown_foot_speed_m_s": speed}
    cfg = run_config(spec.base, values, task.seed, InProcess)
    res, log, tr = simulate(cfg, hops=1, emulator=InProcess)
    ev = evaluate_run(log, tr, cfg.joint_names)
    rows = data_rows(log)
    col = lambda k: np.array([float(log[k][i]) for i in rows])  # noqa: E731
    t = col("t_s") + ev.clock_offset_s
    phase = [log["phase"][i] for i in rows]
    if "flight" not in phase or "landing" not in phase:
        return {"fault": res.summary["fault"] or "no flight or no landing"}
    i_lo, i_sw = phase.index("flight"), phase.index("landing")
    t_td = ev.hops[0].touchdown_t                 # the truth's (hil.evaluate)
    tt = np.asarray(tr["t_s"])
    near = (tt > t_td - 0.02) & (tt < t_td + 0.08)
    model = load_model(cfg)
    q = np.c_[col("q_a_hip_pitch"), col("q_a_knee")]
    qdot = np.c_[col("qdot_a_hip_pitch"), col("qdot_a_knee")]
    air = range(i_lo, i_sw)
    Vz = np.array([model.leg_state(tuple(q[i].tolist()), tuple(qdot[i].tolist()))[1][1] for i in air])
    clearance = (col("z_hat") + col("P_a_z"))[i_lo:i_sw]
    falling = col("zdot_hat")[i_lo:i_sw] < 0.0
    ta = t[i_lo:i_sw]
    in_air = (ta - t[i_lo] > MIN_FLIGHT_S) & (ta < t_td - 0.0035)
    armed = in_air & falling & (clearance < TOUCHDOWN_ARM_CLEARANCE_M)
    grf = [h.landing_peak_grf for h in ev.hops if h.landing_peak_grf is not None]
    return {"fault": res.summary["fault"],
            "switch after contact, ms": (t[i_sw] - t_td) * 1e3,
            "hip peak, N*m": float(np.abs(np.asarray(tr["tau_hip_Nm"]))[near].max()),
            "landing peak, N": max(grf) if grf else float("nan"),
            "V_a,z in the air, m/s": float(Vz[in_air].max()) if in_air.any() else float("nan"),
            "V_a,z where it counts, m/s": float(Vz[armed].max()) if armed.any() else float("nan")}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=40)
    p.add_argument("--speeds", type=float, nargs="+", default=[0.0, 0.3])
    p.add_argument("--spec", default=str(ROOT / "config" / "sweeps" / "touchdown.toml"))
    p.add_argument("--workers", type=int, default=None)
    args = p.parse_args(argv)

    from concurrent.futures import ProcessPoolExecutor

    from hil.sweep.spec import load_spec
    from sim_backend.inprocess import InProcess

    tasks = [t for t in load_spec(args.spec, InProcess).tasks() if t.grid_point == 0][:args.runs]
    jobs = [(args.spec, s, t) for s in args.speeds for t in tasks]
    with ProcessPoolExecutor(args.workers) as pool:
        out = list(pool.map(one, jobs))
    print(f"{len(tasks)} plants of {args.spec} (one hop each, lockstep); min / median / max over the runs")
    for k, s in enumerate(args.speeds):
        rows = out[k * len(tasks):(k + 1) * len(tasks)]
        ok = [r for r in rows if len(r) > 1]
        faults = sorted({r["fault"] for r in rows if r["fault"]})
        print(f"hop.touchdown_foot_speed_m_s = {s:g}: {len(ok)} of {len(rows)} runs landed"
              + (f"; faults: {'; '.join(faults)}" if faults else ""))
        for key in [k for k in (ok[0] if ok else {}) if k != "fault"]:
            v = np.array([r[key] for r in ok], dtype=float)
            print(f"  {key:28s} {np.nanmin(v):8.3f} {np.nanmedian(v):8.3f} {np.nanmax(v):8.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
