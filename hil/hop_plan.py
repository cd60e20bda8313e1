"""The hop plan (paper section 2): take-off P1 -> P2 -> P3, flight, landing P4 -> P5.

Body height z (world z up, m). Take-off is one two-segment minimum-jerk problem (eq. 1-4);
flight is ballistic with the leg held at the take-off length (apex v1^2 / (2 g) above take-off:
eq. 5 corrected, docs/design.md); landing is a one-segment minimum-jerk problem from P4 (eq. 6:
z = h2, v = -v1, a = landing_a0) to P5 (eq. 7 corrected: z = h0, v = a = 0), re-planned online
from the measured touchdown state by `plan_landing`.

Duration rule for "auto" (stated in config/leg.toml): the push-off P2 -> P3 and the landing
P4 -> P5 take the duration that minimises their peak |acceleration| among monotone segments
(z moves one way only: a longer push-off would first sink below P2); the descent P1 -> P2 takes
the shortest duration whose peak |acceleration| does not exceed the push-off's, so the take-off's
peak acceleration is the lowest the push-off allows. For the default leg: about 0.44 s, 0.52 s.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from hil.planning import G, Knot, PlanningError, Trajectory, min_jerk

PHASES = ("stand", "descent", "push", "flight", "landing")


@dataclass(frozen=True)
class HopParams:
    h0: float
    h1: float
    h2: float
    v1: float
    landing_a0: float = G
    order: int = 5
    descent_s: float | str = "auto"
    push_s: float | str = "auto"
    landing_s: float | str = "auto"
    stand_s: float = 0.5

    @classmethod
    def from_config(cls, hop) -> "HopParams":
        return cls(h0=hop.h0_m, h1=hop.h1_m, h2=hop.h2_m, v1=hop.v1_m_s,
                   landing_a0=hop.landing_a0_m_s2, order=hop.order, descent_s=hop.descent_s,
                   push_s=hop.push_s, landing_s=hop.landing_s, stand_s=hop.stand_s)

    @property
    def P1(self) -> Knot:
        return Knot(self.h0, 0.0, 0.0)                    # eq. 1 (standing start)

    @property
    def P2(self) -> Knot:
        return Knot(self.h1, 0.0, 0.0)                    # eq. 2

    @property
    def P3(self) -> Knot:
        return Knot(self.h2, self.v1, 0.0)                # eq. 3

    @property
    def P4(self) -> Knot:
        return Knot(self.h2, -self.v1, self.landing_a0)   # eq. 6

    @property
    def P5(self) -> Knot:
        return Knot(self.h0, 0.0, 0.0)                    # eq. 7 (corrected: back to h0)

    @property
    def apex_rise(self) -> float:
        return self.v1 ** 2 / (2 * G)                     # eq. 5, corrected

    @property
    def flight_s(self) -> float:
        return 2 * self.v1 / G


def _peak(k0: Knot, k1: Knot, T: float, order: int) -> float:
    return min_jerk([k0, k1], [T], order).peak_abs_acc()


def _monotone_margin(k0: Knot, k1: Knot, T: float, order: int) -> float:
    """min over the segment of v * sign(z1 - z0): >= 0 when z moves one way only."""
    tr = min_jerk([k0, k1], [T], order)
    v = tr.evaluate(np.linspace(0.0, T, 201), 1)
    return float(np.min(v * np.sign(k1.z - k0.z)))


def _longest_monotone(k0: Knot, k1: Knot, order: int, bounds: tuple[float, float]) -> float:
    """The longest duration (within bounds) for which the segment is still monotone."""
    lo, hi = bounds
    grid = np.linspace(lo, hi, 121)
    ok = [_monotone_margin(k0, k1, T, order) >= -1e-9 for T in grid]
    if not ok[0]:
        raise PlanningError(f"no monotone segment from z = {k0.z} to z = {k1.z} of at least {lo} s")
    last = max(i for i, good in enumerate(ok) if good and all(ok[:i + 1]))
    if last == len(grid) - 1:
        return hi
    f = lambda T: _monotone_margin(k0, k1, T, order) + 1e-9  # noqa: E731
    return float(brentq(f, grid[last], grid[last + 1], xtol=1e-7))


def duration_min_peak(k0: Knot, k1: Knot, order: int = 5, bounds=(0.05, 3.0)) -> float:
    """The shortest duration of a monotone segment (z moves one way, no overshoot) with the
    lowest peak |acceleration| between two knots."""
    hi = _longest_monotone(k0, k1, order, bounds)
    res = minimize_scalar(lambda T: _peak(k0, k1, T, order), bounds=(bounds[0], hi),
                          method="bounded", options={"xatol": 1e-7})
    T, a_min = float(res.x), float(res.fun)
    # A plateau (peak held by a fixed boundary acceleration): take its shortest end.
    return duration_for_peak(k0, k1, a_min * (1 + 1e-7), order, bounds=(bounds[0], T))


def duration_for_peak(k0: Knot, k1: Knot, a_max: float, order: int = 5, bounds=(0.02, 5.0)) -> float:
    """The shortest duration whose peak |acceleration| is at most a_max."""
    f = lambda T: _peak(k0, k1, T, order) - a_max  # noqa: E731
    lo, hi = bounds
    if f(hi) > 0:
        raise PlanningError(f"no duration up to {hi} s keeps peak |acc| below {a_max:.3g} m/s^2")
    if f(lo) <= 0:
        return lo
    return float(brentq(f, lo, hi, xtol=1e-9))


@dataclass(frozen=True)
class Durations:
    descent: float
    push: float
    landing: float


@functools.lru_cache(maxsize=64)   # a pure function of frozen params (about 0.1 s of QP solves):
def choose_durations(p: HopParams) -> Durations:   # a sweep's runs of one hop plan share it
    push = p.push_s if p.push_s != "auto" else duration_min_peak(p.P2, p.P3, p.order)
    a_push = _peak(p.P2, p.P3, push, p.order)
    descent = p.descent_s if p.descent_s != "auto" else duration_for_peak(p.P1, p.P2, a_push, p.order)
    landing = p.landing_s if p.landing_s != "auto" else duration_min_peak(p.P4, p.P5, p.order)
    return Durations(float(descent), float(push), float(landing))


@dataclass(frozen=True)
class HopPlan:
    """One hop: stand, take-off (2 segments), flight, landing, stand. Times from t0 = 0."""

    params: HopParams
    durations: Durations
    takeoff: Trajectory     # P1 -> P2 -> P3, starts at t = stand_s
    landing: Trajectory     # P4 -> P5, starts at touchdown

    @property
    def t_takeoff_start(self) -> float:
        return self.params.stand_s

    @property
    def t_liftoff(self) -> float:
        return self.takeoff.t_end

    @property
    def t_touchdown(self) -> float:
        return self.t_liftoff + self.params.flight_s

    @property
    def t_end(self) -> float:
        return self.landing.t_end + self.params.stand_s

    def phase_spans(self) -> list[tuple[str, float, float]]:
        d = self.durations
        t1 = self.t_takeoff_start
        return [("stand", 0.0, t1), ("descent", t1, t1 + d.descent),
                ("push", t1 + d.descent, self.t_liftoff), ("flight", self.t_liftoff, self.t_touchdown),
                ("landing", self.t_touchdown, self.landing.t_end), ("stand", self.landing.t_end, self.t_end)]

    def sample(self, t: np.ndarray) -> dict[str, np.ndarray]:
        """z and its derivatives, and the phase name, on a time grid."""
        t = np.asarray(t, dtype=float)
        p = self.params
        out = {k: np.zeros_like(t) for k in ("z", "zdot", "zddot", "zdddot")}
        phase = np.empty(t.shape, dtype=object)
        for name, a, b in self.phase_spans():
            sel = (t >= a) & (t < b) if b < self.t_end else (t >= a) & (t <= b)
            if not np.any(sel):
                continue
            phase[sel] = name
            ts = t[sel]
            if name == "stand":
                out["z"][sel] = p.h0
            elif name in ("descent", "push"):
                for r, k in enumerate(("z", "zdot", "zddot", "zdddot")):
                    out[k][sel] = self.takeoff.evaluate(ts, r)
            elif name == "flight":
                tau = ts - self.t_liftoff
                out["z"][sel] = p.h2 + p.v1 * tau - 0.5 * G * tau ** 2
                out["zdot"][sel] = p.v1 - G * tau
                out["zddot"][sel] = -G
            else:
                for r, k in enumerate(("z", "zdot", "zddot", "zdddot")):
                    out[k][sel] = self.landing.evaluate(ts, r)
        out["phase"] = phase
        return out


def plan_takeoff(p: HopParams, d: Durations, t0: float = 0.0, start: Knot | None = None) -> Trajectory:
    """P1 -> P2 -> P3 as one two-segment minimum-jerk QP (P2 fully fixed)."""
    return min_jerk([start or p.P1, p.P2, p.P3], [d.descent, d.push], p.order, t0=t0)


def plan_landing(p: HopParams, d: Durations, t0: float = 0.0, start: Knot | None = None) -> Trajectory:
    """P4 -> P5; `start` is the measured touchdown state when re-planning online."""
    return min_jerk([start or p.P4, p.P5], [d.landing], p.order, t0=t0)


def plan_hop(p: HopParams, d: Durations | None = None) -> HopPlan:
    d = d or choose_durations(p)
    takeoff = plan_takeoff(p, d, t0=p.stand_s)
    landing = plan_landing(p, d, t0=takeoff.t_end + p.flight_s)
    return HopPlan(params=p, durations=d, takeoff=takeoff, landing=landing)
