"""Minimum-jerk multi-segment polynomial planning (the paper's eq. 4) and the hop plan.

A trajectory of k segments, each a polynomial of order n in its local time tau in [0, T_i],
minimises the summed integral of squared jerk

    f(p) = sum_i  int_0^T_i  (d^3 z_i / dtau^3)^2  dtau                               (eq. 4)

subject to position / velocity / acceleration conditions at the knots (each may be free) and
continuity of position, velocity and acceleration at interior knots. It is an equality-
constrained QP, solved through its KKT system. Conditions given at an interior knot are imposed
on both adjacent segments AND continuity is imposed: the paper's formulation. Those rows are
linearly dependent (the KKT matrix is singular), so the constraint matrix is reduced to an
independent row set by a rank-revealing QR once per problem structure; the dropped rows are
checked after the solve (inconsistent conditions raise `PlanningError`).

Each segment is stored in normalised time s = tau / T (coefficients a_j of s^j): the KKT
system is then well conditioned for any n and durations from milliseconds to seconds.

Frame: z is the body height above the ground (world z up), m; t in s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from typing import Sequence

import numpy as np
import scipy.linalg as sla

G = 9.81


PEAK_TO_MEAN_SPEED = 15.0 / 8.0   # a rest-to-rest minimum-jerk segment's peak speed over its mean


def rest_to_rest_s(distance: float, v_max: float, min_s: float = 0.0) -> float:
    """The shortest rest-to-rest minimum-jerk duration over `distance` whose peak speed is v_max."""
    return max(min_s, PEAK_TO_MEAN_SPEED * abs(distance) / v_max)


class PlanningError(ValueError):
    """An infeasible or inconsistent planning problem (message says which knot/derivative)."""


@dataclass(frozen=True)
class Knot:
    """Conditions at a knot: position z (m), velocity v (m/s), acceleration a (m/s^2); None = free."""

    z: float | None = None
    v: float | None = None
    a: float | None = None

    def values(self) -> tuple[float | None, float | None, float | None]:
        return (self.z, self.v, self.a)

    @property
    def mask(self) -> tuple[bool, bool, bool]:
        return tuple(x is not None for x in self.values())  # type: ignore[return-value]


# --- polynomial building blocks in normalised time ---------------------------------------------

@lru_cache(maxsize=None)
def _deriv_row(n: int, r: int, s: float) -> np.ndarray:
    """d^r/ds^r of [1, s, ..., s^n] at s (s is 0.0 or 1.0 here)."""
    row = np.zeros(n + 1)
    for j in range(r, n + 1):
        row[j] = math.perm(j, r) * (s ** (j - r) if j > r else 1.0)
    return row


@lru_cache(maxsize=None)
def _jerk_gram(n: int) -> np.ndarray:
    """Q[j, k] = int_0^1 (d^3 s^j / ds^3)(d^3 s^k / ds^3) ds."""
    Q = np.zeros((n + 1, n + 1))
    for j in range(3, n + 1):
        for k in range(3, n + 1):
            Q[j, k] = math.perm(j, 3) * math.perm(k, 3) / (j + k - 5)
    return Q


@dataclass(frozen=True)
class _Structure:
    """Everything of a problem that does not depend on the condition values (cached)."""

    n: int
    durations: tuple[float, ...]
    masks: tuple[tuple[bool, bool, bool], ...]
    A: np.ndarray            # all constraint rows (with the redundant ones), equilibrated
    row_scale: np.ndarray    # the factor each row (and its right-hand side) was scaled by
    keep: np.ndarray         # indices of an independent subset of rows
    solution: np.ndarray     # (coefficients, rows of A): the coefficients are solution @ b (b scaled as A)


def _build_structure(n: int, durations: tuple[float, ...], masks: tuple) -> _Structure:
    k = len(durations)
    m = n + 1
    H = np.zeros((k * m, k * m))
    for i, T in enumerate(durations):
        H[i * m:(i + 1) * m, i * m:(i + 1) * m] = _jerk_gram(n) / T ** 5
    rows: list[np.ndarray] = []
    for knot, mask in enumerate(masks):
        for r in range(3):
            if not mask[r]:
                continue
            if knot > 0:  # end of the segment before the knot
                T = durations[knot - 1]
                row = np.zeros(k * m)
                row[(knot - 1) * m:knot * m] = _deriv_row(n, r, 1.0) / T ** r
                rows.append(row)
            if knot < k:  # start of the segment after it
                T = durations[knot]
                row = np.zeros(k * m)
                row[knot * m:(knot + 1) * m] = _deriv_row(n, r, 0.0) / T ** r
                rows.append(row)
    for knot in range(1, k):  # continuity of z, v, a at interior knots
        for r in range(3):
            row = np.zeros(k * m)
            row[(knot - 1) * m:knot * m] = _deriv_row(n, r, 1.0) / durations[knot - 1] ** r
            row[knot * m:(knot + 1) * m] = -_deriv_row(n, r, 0.0) / durations[knot] ** r
            rows.append(row)
    A = np.array(rows) if rows else np.zeros((0, k * m))
    # Equilibrate: unit-size constraint rows (b is scaled alike) and a unit-size cost, so the
    # conditioning check below means the same for millisecond and second durations.
    row_scale = 1.0 / np.max(np.abs(A), axis=1) if len(A) else np.zeros(0)
    A = A * row_scale[:, None]
    H = H / np.max(np.abs(H))
    # Rank-revealing QR of A^T picks an independent set of constraint rows.
    if len(A):
        _, R, piv = sla.qr(A.T, mode="economic", pivoting=True)
        d = np.abs(np.diag(R))
        rank = int(np.sum(d > d[0] * 1e-10)) if d.size else 0
        keep = np.sort(piv[:rank])
    else:
        keep = np.zeros(0, dtype=int)
    Ar = A[keep]
    nv, nc = k * m, len(keep)
    K = np.zeros((nv + nc, nv + nc))
    K[:nv, :nv] = 2.0 * H
    K[:nv, nv:] = Ar.T
    K[nv:, :nv] = Ar
    # Without enough conditions the polynomial's low-order terms are free (zero jerk cost):
    # the KKT matrix stays singular and the problem has no unique solution.
    if np.linalg.cond(K) > 1e13:
        raise PlanningError("under-constrained: the conditions do not fix a unique trajectory "
                            "(give at least position, velocity and acceleration at some knot "
                            "of every jerk-free direction)")
    # The right-hand side is (0, b_kept): the solution is linear in b, so the KKT system is solved
    # once here for each kept row (LU), and a plan is one product (no LU solve per plan).
    E = np.zeros((nv + nc, nc))
    E[nv:, :] = np.eye(nc)
    solution = np.zeros((nv, len(A)))
    solution[:, keep] = sla.lu_solve(sla.lu_factor(K), E)[:nv]
    return _Structure(n=n, durations=durations, masks=masks, A=A, row_scale=row_scale, keep=keep,
                      solution=solution)


@lru_cache(maxsize=256)
def _structure(n: int, durations: tuple[float, ...], masks: tuple) -> _Structure:
    return _build_structure(n, durations, masks)


def _rhs(st: _Structure, knots: Sequence[Knot]) -> np.ndarray:
    """The constraint rows' right-hand side, scaled as A's rows."""
    k = len(st.durations)
    b: list[float] = []
    for i, knot in enumerate(knots):
        for val in knot.values():
            if val is None:
                continue
            if i > 0:
                b.append(val)
            if i < k:
                b.append(val)
    b.extend([0.0] * (3 * (k - 1)))
    return np.array(b) * st.row_scale


# --- the trajectory ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Trajectory:
    """A piecewise polynomial z(t), t from t0; segment i has normalised coefficients coeffs[i]."""

    durations: tuple[float, ...]
    coeffs: np.ndarray            # (k, n+1), coefficients of s^j, s = tau / T_i
    t0: float = 0.0
    knots: tuple[Knot, ...] = field(default=())

    @property
    def order(self) -> int:
        return self.coeffs.shape[1] - 1

    @cached_property            # (read every tick; a frozen dataclass's own, computed once)
    def duration(self) -> float:
        return float(sum(self.durations))

    @cached_property
    def t_end(self) -> float:
        return self.t0 + self.duration

    def _locate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        edges = self.t0 + np.concatenate([[0.0], np.cumsum(self.durations)])
        seg = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, len(self.durations) - 1)
        T = np.asarray(self.durations)[seg]
        s = np.clip((t - edges[seg]) / T, 0.0, 1.0)
        return seg, s

    def evaluate(self, t: float | np.ndarray, r: int = 0) -> np.ndarray:
        """The r-th time derivative at t (clamped to the trajectory's span)."""
        t = np.asarray(t, dtype=float)
        seg, s = self._locate(np.atleast_1d(t))
        n = self.order
        out = np.zeros_like(s)
        for j in range(r, n + 1):
            out += self.coeffs[seg, j] * math.perm(j, r) * s ** (j - r)
        out /= np.asarray(self.durations)[seg] ** r
        return out.reshape(t.shape)

    def state(self, t: float) -> tuple[float, float, float, float]:
        """(z, zdot, zddot, zdddot) at one time t, plain floats (the control loop's call)."""
        for t_start, t_stop, T, polys, (T_sq, T_cube) in self._segments:
            if t < t_stop:
                s = (t - t_start) / T
                s = 0.0 if s < 0.0 else 1.0 if s > 1.0 else s   # before t0: held at the start
                break
        else:
            s = 1.0                        # from t_end on: the last segment's end (not 1 - 1 ulp)
        c0, c1, c2, c3 = polys              # Horner on each derivative's coefficients in s
        z = zdot = zddot = zdddot = 0.0
        for c in c0:
            z = z * s + c
        for c in c1:
            zdot = zdot * s + c
        for c in c2:
            zddot = zddot * s + c
        for c in c3:
            zdddot = zdddot * s + c
        return z, zdot / T, zddot / T_sq, zdddot / T_cube   # d^r/dt^r = d^r/ds^r / T^r

    @cached_property
    def _segments(self) -> tuple:
        """Per segment, for `state` (built once): its start and end time, its duration T, the
        coefficients in s of z and its first three derivatives (highest power first), T^2 and
        T^3."""
        n = self.order
        segments = []
        elapsed = 0.0        # the knots at t0 + the durations' running sum, as t_end and _locate
        for c, T in zip(self.coeffs.tolist(), self.durations):
            polys = []
            for r in range(4):
                d = [c[j] * math.perm(j, r) for j in range(r, n + 1)]
                polys.append(d[::-1] or [0.0])
            t_start = self.t0 + elapsed
            elapsed += T
            segments.append((t_start, self.t0 + elapsed, T, polys, (T ** 2, T ** 3)))
        return tuple(segments)

    def segment(self, i: int) -> "Trajectory":
        """Segment i alone (same coefficients), starting at its own start time."""
        t0 = self.t0 + sum(self.durations[:i])
        return Trajectory(durations=(self.durations[i],), coeffs=self.coeffs[i:i + 1], t0=t0,
                          knots=self.knots[i:i + 2])

    def jerk_cost(self) -> float:
        """f(p) of eq. 4: summed integral of squared jerk (m^2/s^5)."""
        Q = _jerk_gram(self.order)
        return float(sum(c @ Q @ c / T ** 5 for c, T in zip(self.coeffs, self.durations)))

    def peak_abs_acc(self) -> float:
        """max |zddot| over the trajectory, from the roots of the jerk in each segment."""
        n = self.order
        best = 0.0
        for c, T in zip(self.coeffs, self.durations):
            acc = np.array([c[j] * j * (j - 1) for j in range(2, n + 1)])  # in s, ascending
            cand = [0.0, 1.0]
            if n >= 3:
                jerk = np.array([acc[i] * i for i in range(1, len(acc))])
                if np.any(jerk):
                    roots = np.roots(jerk[::-1])
                    cand += [float(r.real) for r in roots if abs(r.imag) < 1e-9 and 0 < r.real < 1]
            vals = np.polyval(acc[::-1], np.array(cand)) / T ** 2
            best = max(best, float(np.max(np.abs(vals))))
        return best


def min_jerk(knots: Sequence[Knot], durations: Sequence[float], order: int = 5, t0: float = 0.0) -> Trajectory:
    """Solve eq. 4 for k = len(durations) segments through k + 1 knots (each a `Knot`)."""
    k = len(durations)
    if order < 5:
        raise PlanningError(f"order n = {order}: minimum jerk needs n >= 5")
    if len(knots) != k + 1:
        raise PlanningError(f"{k} segments need {k + 1} knots, got {len(knots)}")
    durations = tuple(float(T) for T in durations)
    for i, T in enumerate(durations):
        if not (T > 0 and math.isfinite(T)):
            raise PlanningError(f"segment {i}: duration must be positive and finite, got {T}")
    for i, kn in enumerate(knots):
        for name, val in zip("zva", kn.values()):
            if val is not None and not math.isfinite(val):
                raise PlanningError(f"knot {i}: {name} must be finite, got {val}")
    masks = tuple(kn.mask for kn in knots)
    st = _structure(order, durations, masks)
    b = _rhs(st, knots)
    x = st.solution @ b
    resid = st.A @ x - b
    if resid.size and np.abs(resid).max() > 1e-7 * max(1.0, np.abs(b).max()):
        bad = int(np.argmax(np.abs(resid)))
        raise PlanningError(f"inconsistent conditions: constraint row {bad} is violated by "
                            f"{resid[bad]:.3g} (a knot condition contradicts another)")
    return Trajectory(durations=durations, coeffs=x.reshape(k, order + 1), t0=t0, knots=tuple(knots))


def quintic(k0: Knot, k1: Knot, T: float) -> np.ndarray:
    """Closed-form quintic through fully specified end states, normalised coefficients."""
    z0, v0, a0 = k0.values()
    z1, v1, a1 = k1.values()
    v0, a0, v1, a1 = v0 * T, a0 * T * T, v1 * T, a1 * T * T  # to normalised time
    c0, c1, c2 = z0, v0, a0 / 2
    d = z1 - (c0 + c1 + c2)
    e = v1 - (c1 + 2 * c2)
    f = a1 - 2 * c2
    c3 = 10 * d - 4 * e + f / 2
    c4 = -15 * d + 7 * e - f
    c5 = 6 * d - 3 * e + f / 2
    return np.array([c0, c1, c2, c3, c4, c5])
