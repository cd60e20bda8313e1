"""One sweep run: ``hil.run.run_hop`` against an in-process emulator through the wire codec
(no bus, no thread, no wall clock), its figures from the emulator's truth, as ``hil demo``
measures them (``hil.evaluate``). The emulator is passed in (``emulator``: the class
``sim_backend.inprocess.InProcess``, which the sweep's command module gives), so this module does
not import it (the layer rule).

A run that faults is a result: ``ok`` False and the fault as its ``reason``; only a bug in the
sweep itself (not in the run) escapes as an exception.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

from hil.config import Config

SETTLE_S = 0.5        # the emulator goes on this long after the controller's last cycle (rest_z)


@dataclasses.dataclass(frozen=True)
class Success:
    """When a run's hop worked (``[sweep.success]``; the truth's figures against the config's
    plan): every hop's lift-off speed within ``liftoff_speed_tolerance`` (a fraction) of
    ``hop.v1_m_s``, the standing height after the last landing within
    ``stand_height_tolerance_m`` of ``hop.h0_m``, and no bounce unless ``bounce_ok``. A fault
    fails a run whatever its figures."""

    liftoff_speed_tolerance: float = 0.10
    stand_height_tolerance_m: float = 0.02
    bounce_ok: bool = False

    def __post_init__(self) -> None:
        for key in ("liftoff_speed_tolerance", "stand_height_tolerance_m"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v < math.inf:
                raise ValueError(f"sweep.success.{key}: expected a positive number, got {v!r}")
        if not isinstance(self.bounce_ok, bool):
            raise ValueError(f"sweep.success.bounce_ok: expected true or false, got {self.bounce_ok!r}")

    def judge(self, ev, cfg: Config, hops: int) -> str:
        """'' if the hop worked, else why not (the first criterion it failed)."""
        v1, h0 = cfg.hop.v1_m_s, cfg.hop.h0_m
        if len(ev.hops) < hops:
            return f"{len(ev.hops)} lift-off(s) in the truth, of {hops} hop(s)"
        for i, h in enumerate(ev.hops[:hops], 1):
            if abs(h.liftoff_speed - v1) > self.liftoff_speed_tolerance * v1:
                return (f"hop {i}: lift-off at {h.liftoff_speed:.2f} m/s, not within "
                        f"{self.liftoff_speed_tolerance:.0%} of hop.v1_m_s {v1:g}")
            if h.landing_peak_grf is None:
                return f"hop {i}: no landing in the truth"
            if h.bounced and not self.bounce_ok:
                return f"hop {i}: bounced on landing"
        if not abs(ev.stand_z_m - h0) <= self.stand_height_tolerance_m:
            return (f"stood at {ev.stand_z_m:.3f} m after the last landing, not within "
                    f"{self.stand_height_tolerance_m:g} m of hop.h0_m {h0:g}")
        return ""


def run_config(base: Config, values: dict[str, Any], seed: int, emulator) -> Config:
    """The run's Config: ``values`` (dotted keys) set on ``base``, the emulator's noise seeded by
    ``seed`` (unless the values set it), and no safe-stop hold: the hold is wall time, and an
    offline run has none (the emulator's settle after the run shows where the leg came to rest)."""
    v = {"emulator.seed": int(seed), **values, "control.safe_stop_damp_s": 0.0}
    return emulator.with_values(base, v)


def run_one(base: Config, values: dict[str, Any], *, seed: int, hops: int = 1,
            mode: str = "compliant", success: Success = Success(), emulator) -> dict[str, Any]:
    """One run: ``values`` set on ``base`` (controller and emulator alike: the controller never
    reads ``[emulator]``), ``hops`` hops against ``emulator`` (see the module doc), figures from the
    truth; the logs stay in memory. The row:
    ``ok``, ``reason`` ('' when ok), the figures (``figures``), ``hops_completed``, ``cycles``,
    ``torque_saturated_cycles``, ``wall_s``."""
    t0 = time.perf_counter()
    row: dict[str, Any] = {"ok": False, "reason": ""}
    try:
        cfg = run_config(base, values, seed, emulator)
    except ValueError as e:          # ConfigError: a value out of its table's range
        row["reason"] = f"config: {e}"
        row["wall_s"] = time.perf_counter() - t0
        return row
    row.update(_run(cfg, hops, mode, success, emulator))
    row["wall_s"] = time.perf_counter() - t0
    return row


def simulate(cfg: Config, hops: int, mode: str = "compliant", *, emulator):
    """The run itself: (run_hop's result, telemetry, truth), the logs as read_log's columns."""
    from hil.run import run_hop
    from hil.telemetry import TelemetryRecord

    tel = TelemetryRecord(cfg.joint_names)
    leg = emulator(cfg)
    try:
        res = run_hop(cfg, interface="sim", lockstep=True, hops=hops, mode=mode, telemetry=tel,
                      handle_signals=False, bus_kwargs={"bus_factory": leg.bus_factory})
        leg.settle(round(SETTLE_S * cfg.control.rate_Hz))
    finally:
        leg.close()
    return res, tel.as_log(), leg.truth_columns()


def _run(cfg: Config, hops: int, mode: str, success: Success, emulator) -> dict[str, Any]:
    from hil.evaluate import evaluate_run, torque_error
    from hil.run import fault_text
    from hil.telemetry import data_rows

    res, log, truth = simulate(cfg, hops, mode, emulator=emulator)
    if isinstance(res.error, KeyboardInterrupt):
        raise res.error
    s = res.summary
    row: dict[str, Any] = {"hops_completed": s["hops_completed"], "cycles": s["cycles"],
                           "torque_saturated_cycles": s["torque_saturated_cycles"]}
    reason = fault_text(res.error) if res.error is not None else ""
    names = cfg.joint_names
    if len(data_rows(log)) > 1 and len(truth["t_s"]) > 1:
        ev = evaluate_run(log, truth, names)
        row.update(figures(ev, torque_error(log, truth, names, offset_s=ev.clock_offset_s), names))
        released, held_reason = rig_release(truth, ev, cfg, emulator.table(cfg).rig_release_load_fraction)
        row["rig_release_s"] = released
        reason = reason or held_reason or success.judge(ev, cfg, hops)
    elif not reason:
        reason = "the run logged no cycles"
    row["ok"] = not reason
    row["reason"] = reason
    return row


def rig_release(truth: dict, ev, cfg: Config, frac: float) -> tuple[float, str]:
    """When the rig let go of the body (truth clock; NaN: never, or no rig), and why the run
    failed if it still held the body as the first descent began (``ev.bringup``'s end, from
    evaluate_run): the rig lets go once the leg carries ``frac``
    (``emulator.rig_release_load_fraction``) of the TRUE weight. The bring-up's lift
    (hil.sequence) starts no hop before the body has risen off the rig, so this is the truth's
    check of that: a hop begun from a body hung on the rig would be no hop."""
    if "held" not in truth:
        return math.nan, ""
    t, held = truth["t_s"], truth["held"]
    released = next((ti for ti, h in zip(t, held) if not h), math.nan)
    if ev.bringup is None or not held[0]:
        return released, ""
    t_d = ev.bringup.t1_s
    if math.isnan(released) or released > t_d:
        return released, (f"the rig still held the body when the first descent began (t = {t_d:.2f} s): "
                          f"the leg carried less than {frac:.0%} of the body's true weight")
    return released, ""


def figures(ev, tau_error: dict, names) -> dict[str, float]:
    """The run's figures, units in their names: over the hops the lowest lift-off speed and apex
    rise (the hop that worked least) and the highest landing peak force; the standing height
    after the last landing; the peak joint torques of the take-offs and of the hops (from the
    first descent to the lowering: the landings too, where the hip's is) and the peak speeds
    (whole run: the bring-up, the hops, the lowering); the tau_hat error (RMS over the run)."""
    nan = math.nan
    hops = ev.hops
    grf = [h.landing_peak_grf for h in hops if h.landing_peak_grf is not None]
    f: dict[str, float] = {
        "liftoff_speed_m_s": min((h.liftoff_speed for h in hops), default=nan),
        "apex_rise_m": min((h.apex_rise for h in hops), default=nan),
        "landing_peak_force_N": max(grf, default=nan),
        "bounces": float(sum(h.bounced for h in hops)),
        "stand_height_m": ev.stand_z_m,
        "rest_height_m": ev.rest_z_m,
    }
    stages = [s for s in (ev.bringup, ev.lowering) if s is not None]
    for j in names:
        s = j.split("_")[0]
        f[f"peak_tau_{s}_Nm"] = ev.peak_tau.get(s, nan)
        f[f"hops_peak_tau_{s}_Nm"] = ev.peak_tau_all.get(s, nan)
        speeds = [st.peak_qdot_rad_s.get(s, nan) for st in stages] + [ev.peak_qdot_all.get(s, nan)]
        f[f"peak_qdot_{s}_rad_s"] = max((v for v in speeds if not math.isnan(v)), default=nan)
        f[f"tau_hat_rms_{s}_Nm"] = tau_error[j]["all"]["rms_Nm"]
    return f
