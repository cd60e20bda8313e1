"""Evaluate a run against the emulator's truth log (evaluation only: never used in control).

From the truth CSV (sim_backend.truth: t_s, z_m, zdot_m_s, q/qdot/tau per joint, grf_z_N, ...):
lift-off (the ground force falls to zero after a push), touchdown (it rises again), lift-off
speed, apex rise above the lift-off height, peak joint torques over the take-offs, landing
peak ground force (ignoring the first `ignore_s` after touchdown: the foot-mass spike depends on
the integrator), bounces (contact lost again during a landing), and the final standing height.

`torque_error` compares the controller's tau_hat (telemetry) with the true joint torques,
per phase, after aligning the two clocks on the joint angles (the emulator's clock starts
with the first frame, the controller's at its first cycle).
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
    peak_tau_all: dict = field(default_factory=dict)    # over the whole run
    final_z: float = float("nan")

    def as_dict(self) -> dict:
        return asdict(self)


def _col(log: dict, name: str) -> np.ndarray:
    return np.asarray(log[name], dtype=float)


def evaluate_truth(truth: dict | str, joints=("hip", "knee"), ignore_s: float = 0.005,
                   landing_window_s: float = 0.4, min_flight_s: float = 0.05) -> Evaluation:
    tr = read_log(truth) if isinstance(truth, str) else truth
    t, z, zdot, grf = _col(tr, "t_s"), _col(tr, "z_m"), _col(tr, "zdot_m_s"), _col(tr, "grf_z_N")
    air = grf <= 0.0
    ev = Evaluation(final_z=float(z[-1]))
    taus = {j: _col(tr, f"tau_{j}_Nm") for j in joints if f"tau_{j}_Nm" in tr}
    ev.peak_tau_all = {j: float(np.max(np.abs(v))) for j, v in taus.items()}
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
            peak = float(np.max(grf[w])) if np.any(w) else float("nan")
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


def align_offset_s(log: dict, truth: dict, joint: str, short: str, max_shift_s: float = 5.0) -> float:
    """The clock offset (truth time - telemetry time) that best matches the joint angle: the
    emulator's clock starts with its process (real time) or its first frame (lockstep)."""
    rows = data_rows(log)
    t_log = np.asarray([log["t_s"][i] for i in rows], float)
    q_log = np.asarray([log[f"q_a_{joint}"][i] for i in rows], float)
    t_tr, q_tr = _col(truth, "t_s"), _col(truth, f"q_{short}_rad")
    dt = float(np.median(np.diff(t_tr)))
    max_shift = int(max_shift_s / dt)

    def err(shift: int) -> float:
        return float(np.mean((np.interp(t_log + shift * dt, t_tr, q_tr) - q_log) ** 2))

    coarse = min(range(-max_shift, max_shift + 1, 10), key=err)
    best = min(range(coarse - 10, coarse + 11), key=err)
    return best * dt


def torque_error(log: dict | str, truth: dict | str, joints: tuple[str, ...]) -> dict:
    """RMS and peak |tau_hat - tau_true| per joint and per phase (N*m)."""
    log = read_log(log) if isinstance(log, str) else log
    truth = read_log(truth) if isinstance(truth, str) else truth
    shorts = [j.split("_")[0] for j in joints]
    offset = align_offset_s(log, truth, joints[-1], shorts[-1])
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
