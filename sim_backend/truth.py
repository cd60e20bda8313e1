"""The truth log: the emulator's own record of what really happened, one CSV row per control
period. For evaluation only (plots, tests, the Kalman filter's error); it never reaches the
controller, which knows the leg only through reply frames.

Columns (a leg)::

    t_s, z_m, zdot_m_s, q_<j>_rad..., qdot_<j>_rad_s..., tau_<j>_Nm..., grf_z_N, grf_x_N,
    contact, held, tau_em_<j>_Nm..., tau_peak_<j>_Nm..., grf_z_peak_N

The row is the state at the period's end; the ``_peak`` columns are the largest |value| over
the period's physics substeps (signed), so a peak between two rows is not lost.

with <j> the joint's short name (``hip_pitch`` -> ``hip``, ``knee`` -> ``knee``). ``tau`` is the
true actuator output torque on the joint (after gearbox friction); ``tau_em`` the torque the
driver's current makes at the joint (what its torque reading measures before noise and bias).
``held``: 1 while the rig holds the body. A test stand (no body, no foot) logs
``t_s, q_<j>_rad, qdot_<j>_rad_s, tau_<j>_Nm, tau_em_<j>_Nm, tau_peak_<j>_Nm``.

The emulator writes CSV itself; MCAP (one /truth channel, the same columns as its fields) is
hil.streams': the command modules pass the emulator that writer (``begin``, ``write``, ``close``)
for a name ending in ``.mcap`` (hil.commands.emulate.truth_writer), since sim_backend imports
nothing of hil but the robot description.
"""

from __future__ import annotations

from pathlib import Path
from typing import IO, Sequence

from drivers.logfile import LogFile, RowColumns


def short_names(joints: Sequence[str]) -> list[str]:
    """``hip_pitch`` -> ``hip``; the full names when the short ones would collide."""
    short = [j.split("_")[0] for j in joints]
    return short if len(set(short)) == len(short) else list(joints)


def columns(joints: Sequence[str], has_body: bool, has_foot: bool) -> list[str]:
    s = short_names(joints)
    cols = ["t_s"]
    if has_body:
        cols += ["z_m", "zdot_m_s"]
    cols += [f"q_{j}_rad" for j in s] + [f"qdot_{j}_rad_s" for j in s] + [f"tau_{j}_Nm" for j in s]
    if has_foot:
        cols += ["grf_z_N", "grf_x_N", "contact"]
    if has_body:
        cols += ["held"]
    cols += [f"tau_em_{j}_Nm" for j in s]
    cols += [f"tau_peak_{j}_Nm" for j in s]
    if has_foot:
        cols += ["grf_z_peak_N"]
    return cols


class TruthRecord:
    """The truth in memory (a sweep's run: no file, no text): ``Emulator(truth_log=TruthRecord())``
    fills it; ``as_columns()`` is what ``read_log`` of the CSV would give, at full precision, each column
    built when it is read (drivers.logfile.RowColumns)."""

    def __init__(self) -> None:
        self.columns: list[str] = []
        self.rows: list[list] = []

    def begin(self, cols: Sequence[str]) -> "TruthRecord":
        self.columns = list(cols)
        return self

    def write(self, row: Sequence[float]) -> None:
        self.rows.append(row)

    def close(self) -> None:
        pass

    def as_columns(self) -> RowColumns:
        return RowColumns(self.columns, self.rows)


def open_truth_log(path, cols: Sequence[str]):
    """The CSV truth log at ``path`` (a name ending in ``.mcap`` is refused: that writer is hil's,
    hil.commands.emulate.truth_writer, passed to the emulator as its ``truth_log``)."""
    if not hasattr(path, "write") and str(path).lower().endswith(".mcap"):
        raise ValueError(f"truth log {path}: MCAP is written by hil.streams; pass the emulator "
                         f"hil.commands.emulate.truth_writer({str(path)!r}) instead of the path")
    return TruthLog(path, cols)


class TruthLog:
    """CSV with a header; flushed every ``flush_rows`` rows and on close."""

    def __init__(self, path: str | Path | IO[str], cols: Sequence[str], flush_rows: int = 100) -> None:
        if hasattr(path, "write"):
            self._f, self._own = path, False
            self.path = None
        else:
            self.path = Path(path)   # written by a background thread: the physics never waits on the disk
            self._f, self._own = LogFile(self.path), True
        self.columns = list(cols)
        self._flush_rows = flush_rows
        self._pending = 0
        self.rows = 0
        self._f.write(",".join(self.columns) + "\n")
        self._f.flush()

    def write(self, row: Sequence[float]) -> None:
        self._f.write(",".join(f"{x:.9g}" if isinstance(x, float) else str(x) for x in row) + "\n")
        self.rows += 1
        self._pending += 1
        if self._pending >= self._flush_rows:
            self._f.flush()
            self._pending = 0

    def close(self) -> None:
        if self._f is None:
            return
        self._f.flush()
        if self._own:
            self._f.close()
        self._f = None
