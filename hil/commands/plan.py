"""`hil plan`: the hop plan from config (eq. 1-7), as JSON, CSV and a plot."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np


def register(sub, common) -> None:
    from hil.args import POSITIVE, new_file

    p = sub.add_parser("plan", parents=[common], help="plan a hop (minimum jerk) and report it",
                       description="Plan the hop of the config (take-off P1->P2->P3, flight, landing "
                                   "P4->P5) and report phases, apex and the planned joint torques.")
    p.add_argument("--csv", metavar="FILE", type=new_file, help="write t,phase,z,zdot,zddot,zdddot sampled every --dt")
    p.add_argument("--dt", metavar="S", type=POSITIVE, default=0.005,
                   help="CSV sample period (default 0.005 s, as the paper logs)")
    p.add_argument("--plot", metavar="FILE.png", type=new_file, help="draw z, zdot, zddot with phase bands")
    p.set_defaults(func=run)


def plan_summary(cfg, plan) -> dict:
    """The plan as plain data (phases, boundary conditions, peaks, planned joint torque peaks)."""
    from hil.model import load_model

    p = plan.params
    d = plan.durations
    segments = {"descent": plan.takeoff.segment(0), "push": plan.takeoff.segment(1), "landing": plan.landing}
    phases = []
    for name, t0, t1 in plan.phase_spans():
        entry = {"name": name, "start_s": round(t0, 6), "duration_s": round(t1 - t0, 6)}
        if name in segments:
            tr = segments[name]
            k0, k1 = tr.knots
            entry["from"] = {"z_m": k0.z, "v_m_s": k0.v, "a_m_s2": k0.a}
            entry["to"] = {"z_m": k1.z, "v_m_s": k1.v, "a_m_s2": k1.a}
            entry["peak_abs_acc_m_s2"] = round(tr.peak_abs_acc(), 6)
            entry["jerk_cost"] = round(tr.jerk_cost(), 6)
        phases.append(entry)
    model = load_model(cfg)
    t = np.arange(plan.takeoff.t0, plan.takeoff.t_end, 0.001)
    tau = model.stance_torques(plan.takeoff.evaluate(t, 0), plan.takeoff.evaluate(t, 1), plan.takeoff.evaluate(t, 2))
    peaks = {f"{name}_Nm": round(float(np.max(np.abs(tau[:, i]))), 3) for i, name in enumerate(model.joint_names)}
    return {
        "config": str(cfg.path),
        "order": p.order,
        "durations_s": {"descent": d.descent, "push": d.push, "flight": p.flight_s, "landing": d.landing},
        "phases": phases,
        "takeoff_jerk_cost": plan.takeoff.jerk_cost(),
        "apex_rise_m": round(p.apex_rise, 6),
        "apex_height_m": round(p.h2 + p.apex_rise, 6),
        "planned_takeoff_torque_peaks": peaks,
    }


def run(args) -> int:
    from hil.config import load_config
    from hil.hop_plan import HopParams, plan_hop

    cfg = load_config(args.config)
    plan = plan_hop(HopParams.from_config(cfg.hop))
    summary = plan_summary(cfg, plan)
    if args.csv:
        t = np.round(np.arange(0.0, plan.t_end + 1e-12, args.dt), 9)
        s = plan.sample(t)
        with open(args.csv, "w") as f:
            f.write("t,phase,z,zdot,zddot,zdddot\n")
            for i, ti in enumerate(t):
                f.write(f"{ti:.6f},{s['phase'][i]},{s['z'][i]:.6f},{s['zdot'][i]:.6f},{s['zddot'][i]:.6f},{s['zdddot'][i]:.6f}\n")
    if args.plot:
        from hil.plots import plot_plan
        plot_plan(plan, Path(args.plot))
    if args.json:
        json.dump(summary, sys.stdout, indent=2)
        print()
    else:
        print(f"hop plan ({cfg.path}), polynomial order {summary['order']}")
        for ph in summary["phases"]:
            extra = f"  peak |a| {ph['peak_abs_acc_m_s2']:.3f} m/s^2, jerk cost {ph['jerk_cost']:.1f}" if "jerk_cost" in ph else ""
            print(f"  {ph['name']:<8} t = {ph['start_s']:.3f} s for {ph['duration_s']:.3f} s{extra}")
        print(f"  apex {summary['apex_rise_m']:.3f} m above take-off ({summary['apex_height_m']:.3f} m)")
        print("  planned take-off torque peaks: " + ", ".join(f"{k} {v:.1f}" for k, v in summary["planned_takeoff_torque_peaks"].items()))
    return 0
