"""Planner figures: a full hop plan, an online landing re-plan, and the KKT solve against a
general QP solver (scipy SLSQP) on the same take-off problem.

    .venv/bin/python bench/bench_planner.py [--json FILE]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from scipy.optimize import minimize

from hil.hop_plan import HopParams, choose_durations, plan_hop, plan_landing
from hil.planning import Knot, _jerk_gram, _rhs, _structure, min_jerk
from hil.benchmark.timing import median_us  # noqa: E402


def general_qp(p: HopParams, d, order: int = 5, reduced: bool = True):
    """The same eq. 4 problem through a general-purpose constrained optimiser (SLSQP).

    With the paper's rows as they are (P2 fixed on both sides + continuity) SLSQP refuses the
    problem ("More equality constraints than independent variables"); `reduced` hands it the
    independent row set the KKT path found."""
    durations = (d.descent, d.push)
    knots = [p.P1, p.P2, p.P3]
    st = _structure(order, durations, tuple(k.mask for k in knots))
    A, b = st.A, _rhs(st, knots)
    if reduced:
        A, b = A[st.keep], b[st.keep]
    m = order + 1
    H = np.zeros((2 * m, 2 * m))
    for i, T in enumerate(durations):
        H[i * m:(i + 1) * m, i * m:(i + 1) * m] = _jerk_gram(order) / T ** 5
    H /= np.max(np.abs(H))
    res = minimize(lambda x: x @ H @ x, np.zeros(2 * m), jac=lambda x: 2 * H @ x, method="SLSQP",
                   constraints=[{"type": "eq", "fun": lambda x: A @ x - b, "jac": lambda x: A}],
                   options={"ftol": 1e-14, "maxiter": 500})
    return res


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    p = HopParams(h0=0.68, h1=0.46, h2=0.9, v1=2.0)
    d = choose_durations(p)
    kkt = min_jerk([p.P1, p.P2, p.P3], [d.descent, d.push]).coeffs.ravel()
    gen = general_qp(p, d)
    raw = general_qp(p, d, reduced=False)
    t_choose = median_us(lambda: choose_durations(p), repeat=20)
    figures = {
        "plan_full_hop_us": median_us(lambda: plan_hop(p, d)),
        "replan_landing_us": median_us(lambda: plan_landing(p, d, start=Knot(0.9, -1.97, 9.0))),
        "choose_durations_auto_us": t_choose,
        "takeoff_kkt_us": median_us(lambda: min_jerk([p.P1, p.P2, p.P3], [d.descent, d.push])),
        "takeoff_general_qp_slsqp_us": median_us(lambda: general_qp(p, d), repeat=50),
        "kkt_vs_general_max_coeff_diff": float(np.max(np.abs(kkt - gen.x))),
        "general_qp_on_redundant_rows": raw.message,
    }
    print("| figure | value |\n|---|---|")
    for k, v in figures.items():
        print(f"| {k} | {v:.4g} |" if isinstance(v, float) else f"| {k} | {v} |")
    print("\nreference: target full hop plan <= 100 us median (issue 2)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(figures, f, indent=2)
    return figures


if __name__ == "__main__":
    main()
