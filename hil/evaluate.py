"""Evaluate a run against the emulator's truth log (evaluation only: never used in control).

From the truth CSV (sim_backend.truth: t_s, z_m, zdot_m_s, q/qdot/tau per joint, grf_z_N, ...):
lift-off (the ground force falls to zero after a push), touchdown (it rises again), lift-off
speed, apex rise above the lift-off height, peak joint torques over the take-offs, landing
peak ground force (ignoring the first `ignore_s` after touchdown: the foot-mass spike depends on
the integrator), bounces (contact lost again during a landing), and the final height.

`evaluate_run` reads the controller's phases from its telemetry, puts them on the truth's clock
(`align_offset_s`: the emulator's clock starts with its process, the controller's at its first
cycle) and evaluates each stage of the run from the truth: the bring-up (its duration, peak
joint speeds and torques), the hops (from the first descent on), the standing height after the
last landing, the lowering (duration, peaks, the fastest fall of the body from the end of the
last landing to the end of the truth log: the emulator keeps stepping after the controller has
gone), and where the body came to rest.

`torque_error` compares the controller's tau_hat (telemetry) with the true joint torques,
per phase, on the same aligned clock.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from hil.telemetry import data_rows, read_log


@dataclass
class Hop:
    liftoff_t: float
    liftoff_speed: float
    liftoff_z: float
    apex_rise: float
    touchdown_t: float | None
    touchdown_speed: float | None
    landing_peak_grf: float | None
    bounced: bool


@dataclass
class Evaluation:
    hops: list = field(default_factory=list)
    peak_tau: dict = field(default_factory=dict)        # over the take-offs (stance before lift-off)
    peak_tau_all: dict = field(default_factory=dict)    # over the log, or [t_from_s, t_to_s]
    peak_qdot_all: dict = field(default_factory=dict)   # |qdot|, the same span
    final_z: float = float("nan")

    def as_dict(self) -> dict:
        return asdict(self)


def _col(log: dict, name: str) -> np.ndarray:
    return np.asarray(log[name], dtype=float)


def evaluate_truth(truth: dict | str, joints=("hip", "knee"), ignore_s: float = 0.005,
                   landing_window_s: float = 0.4, min_flight_s: float = 0.05,
                   t_from_s: float = -np.inf, t_to_s: float = np.inf) -> Evaluation:
    """Hops in the truth log from `t_from_s` to `t_to_s` (evaluate_run: the first descent's start
    and the lowering's, so that the foot finding the ground in the bring-up, or leaving it as
    the body settles on the stand's stop, is not a hop)."""
    tr = read_log(truth) if isinstance(truth, str) else truth
    t, z, zdot, grf = _col(tr, "t_s"), _col(tr, "z_m"), _col(tr, "zdot_m_s"), _col(tr, "grf_z_N")
    keep = (t >= t_from_s) & (t <= t_to_s)
    tr = {k: np.asarray(v)[keep] for k, v in tr.items()}
    t, z, zdot, grf = t[keep], z[keep], zdot[keep], grf[keep]
    air = grf <= 0.0
    # peaks from every physics substep where the truth log has them (sim_backend.truth)
    grf_peak = _col(tr, "grf_z_peak_N") if "grf_z_peak_N" in tr else grf
    ev = Evaluation(final_z=float(z[-1]) if len(z) else float("nan"))
    taus = {j: _col(tr, f"tau_peak_{j}_Nm" if f"tau_peak_{j}_Nm" in tr else f"tau_{j}_Nm")
            for j in joints if f"tau_{j}_Nm" in tr}
    ev.peak_tau_all = {j: float(np.max(np.abs(v))) if len(v) else float("nan") for j, v in taus.items()}
    ev.peak_qdot_all = {j: float(np.max(np.abs(_col(tr, f"qdot_{j}_rad_s")))) if len(t) else float("nan")
                        for j in joints if f"qdot_{j}_rad_s" in tr}
    takeoff_mask = np.zeros(len(t), bool)
    i = 1
    last_td = 0
    while i < len(t):
        if air[i] and not air[i - 1]:  # a lift-off candidate
            j = i
            while j < len(t) and air[j]:
                j += 1
            if j < len(t) and t[j] - t[i] < min_flight_s:
                i = j  # a chatter, not a flight
                continue
            takeoff_mask[last_td:i] = True
            apex = float(np.max(z[i:j])) if j > i else float(z[i])
            if j >= len(t):
                ev.hops.append(Hop(float(t[i]), float(zdot[i]), float(z[i]), apex - float(z[i]), None, None, None, False))
                break
            w = (t >= t[j] + ignore_s) & (t <= t[j] + landing_window_s)
            peak = float(np.max(grf_peak[w])) if np.any(w) else float("nan")
            win = (t > t[j]) & (t <= t[j] + landing_window_s)
            bounced = bool(np.any(air[win] & (t[win] > t[j] + ignore_s)))
            ev.hops.append(Hop(float(t[i]), float(zdot[i]), float(z[i]), apex - float(z[i]),
                               float(t[j]), float(zdot[j]), peak, bounced))
            # a bounce's own short flight is not a new hop: skip past the landing window
            k = j
            while k < len(t) and t[k] <= t[j] + landing_window_s:
                k += 1
            last_td = k
            i = k
            continue
        i += 1
    ev.peak_tau = {j: float(np.max(np.abs(v[takeoff_mask]))) if np.any(takeoff_mask) else 0.0
                   for j, v in taus.items()}
    return ev


def align_offset_s(log: dict, truth: dict, joint: str, short: str) -> float:
    """The clock offset (truth time - telemetry time) that best matches the joint angle: the
    emulator's clock starts with its process (real time) or its first frame (lockstep). Any
    offset that keeps the run inside the truth log; coarse on every 10th sample, then fine."""
    rows = data_rows(log)
    t_log = np.asarray([log["t_s"][i] for i in rows], float)
    q_log = np.asarray([log[f"q_a_{joint}"][i] for i in rows], float)
    t_tr, q_tr = _col(truth, "t_s"), _col(truth, f"q_{short}_rad")
    dt = float(np.median(np.diff(t_tr)))
    lo = int(np.floor((t_tr[0] - t_log[0]) / dt))
    hi = max(lo, int(np.ceil((t_tr[-1] - t_log[-1]) / dt)))

    def err(shift: int, step: int = 1) -> float:
        return float(np.mean((np.interp(t_log[::step] + shift * dt, t_tr, q_tr) - q_log[::step]) ** 2))

    coarse = min(range(lo, hi + 1, 10), key=lambda k: err(k, 10))
    best = min(range(coarse - 10, coarse + 11), key=err)
    return best * dt


def torque_error(log: dict | str, truth: dict | str, joints: tuple[str, ...], offset_s: float | None = None) -> dict:
    """RMS and peak |tau_hat - tau_true| per joint and per phase (N*m)."""
    log = read_log(log) if isinstance(log, str) else log
    truth = read_log(truth) if isinstance(truth, str) else truth
    shorts = [j.split("_")[0] for j in joints]
    offset = align_offset_s(log, truth, joints[-1], shorts[-1]) if offset_s is None else offset_s
    rows = data_rows(log)
    t_log = np.asarray([log["t_s"][i] for i in rows], float)
    phase = np.asarray([log["phase"][i] for i in rows])
    out: dict = {"clock_offset_s": offset}
    t_tr = _col(truth, "t_s")
    for j, s in zip(joints, shorts):
        est = np.asarray([log[f"tau_hat_{j}"][i] for i in rows], float)
        meas = np.asarray([log[f"tau_meas_{j}"][i] for i in rows], float)
        true = np.interp(t_log + offset, t_tr, _col(truth, f"tau_{s}_Nm"))
        e, r = est - true, meas - true
        per = {}
        for ph in dict.fromkeys(phase):
            m = phase == ph
            per[str(ph)] = {"rms_Nm": float(np.sqrt(np.mean(e[m] ** 2))), "peak_Nm": float(np.max(np.abs(e[m]))),
                            "raw_rms_Nm": float(np.sqrt(np.mean(r[m] ** 2)))}
        per["all"] = {"rms_Nm": float(np.sqrt(np.mean(e ** 2))), "peak_Nm": float(np.max(np.abs(e))),
                      "raw_rms_Nm": float(np.sqrt(np.mean(r ** 2)))}
        out[j] = per
    return out


# --- a whole run: its stages on the truth's clock ----------------------------------------------

LOWERING_STAGES = ("lower", "unload")


@dataclass
class Stage:
    """One stage of a run, from the truth: when (truth clock), how long, the peak joint speeds
    and torques (|.|, per joint)."""

    t0_s: float
    t1_s: float
    duration_s: float
    peak_qdot_rad_s: dict
    peak_tau_Nm: dict

    def peaks(self) -> str:
        """'hip 0.51 rad/s, 21 N*m; knee ...': the peaks as one line."""
        return "; ".join(f"{j} {self.peak_qdot_rad_s[j]:.2f} rad/s, {self.peak_tau_Nm[j]:.0f} N*m"
                         for j in self.peak_qdot_rad_s)


@dataclass
class RunEvaluation:
    hops: list                         # Hop per hop, from the first descent on
    peak_tau: dict                     # over the take-offs
    peak_tau_all: dict                 # from the first descent to the lowering's start
    peak_qdot_all: dict                # |qdot|, the same span
    clock_offset_s: float
    bringup: Stage | None              # power-on to the first descent (move, reach, load, stand up)
    lowering: Stage | None             # the last stand's end to the end of the controller's log
    stand_z_m: float                   # the body over the last 0.1 s of the last stand
    rest_z_m: float                    # the body at the end of the truth log
    max_fall_speed_m_s: float          # fastest downward body speed after the last landing
    truth_after_log_s: float           # how long the truth log goes on after the controller's last row

    def as_dict(self) -> dict:
        return asdict(self)


def phase_spans(log: dict) -> list[tuple[str, float, float]]:
    """(phase, t_start, t_end) of the telemetry's cycle rows, controller clock."""
    rows = data_rows(log)
    spans: list[list] = []
    for i in rows:
        ph, t = str(log["phase"][i]), float(log["t_s"][i])
        if spans and spans[-1][0] == ph:
            spans[-1][2] = t
        else:
            spans.append([ph, t, t])
    return [tuple(sp) for sp in spans]


def _stage(tr: dict, t0: float, t1: float, shorts) -> Stage:
    t = _col(tr, "t_s")
    m = (t >= t0) & (t <= t1)
    peak = lambda key: {s: float(np.max(np.abs(_col(tr, key.format(s))[m]))) if np.any(m) else float("nan")  # noqa: E731
                        for s in shorts}
    tau = "tau_peak_{}_Nm" if shorts and f"tau_peak_{shorts[0]}_Nm" in tr else "tau_{}_Nm"
    return Stage(t0, t1, t1 - t0, peak("qdot_{}_rad_s"), peak(tau))


def evaluate_run(log: dict | str, truth: dict | str, joints: tuple[str, ...]) -> RunEvaluation:
    log = read_log(log) if isinstance(log, str) else log
    tr = read_log(truth) if isinstance(truth, str) else truth
    shorts = [j.split("_")[0] for j in joints]
    offset = align_offset_s(log, tr, joints[-1], shorts[-1])
    spans = [(ph, a + offset, b + offset) for ph, a, b in phase_spans(log)]
    t, z, zdot = _col(tr, "t_s"), _col(tr, "z_m"), _col(tr, "zdot_m_s")
    first_descent = next((a for ph, a, _ in spans if ph == "descent"), None)
    landings = [b for ph, _, b in spans if ph == "landing"]
    stands = [(a, b) for ph, a, b in spans if ph == "stand"]
    lower = next((a for ph, a, _ in spans if ph in LOWERING_STAGES), None)
    end = spans[-1][2] if spans else float(t[-1])
    ev = evaluate_truth(tr, tuple(shorts), t_from_s=first_descent if first_descent is not None else np.inf,
                        t_to_s=lower if lower is not None else np.inf)
    bringup = _stage(tr, spans[0][1], first_descent, shorts) if spans and first_descent is not None else None
    lowering = _stage(tr, lower, end, shorts) if lower is not None else None
    stand_z = float("nan")
    if stands:
        a, b = stands[-1]
        m = (t >= max(a, b - 0.1)) & (t <= b)
        stand_z = float(np.mean(z[m])) if np.any(m) else float("nan")
    after = t >= landings[-1] if landings else np.zeros(len(t), bool)
    fall = float(max(0.0, -np.min(zdot[after]))) if np.any(after) else float("nan")
    return RunEvaluation(ev.hops, ev.peak_tau, ev.peak_tau_all, ev.peak_qdot_all, offset, bringup, lowering, stand_z, float(z[-1]),
                         fall, float(t[-1] - end))
