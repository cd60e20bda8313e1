"""Per-cycle telemetry as CSV with a header (robot side).

One row per control cycle, or every `decimate` cycles (the paper logs every 5 ms). Rows are
handed to a writer thread (drivers.logfile.LogFile: the loop never waits on the disk) every
`flush_rows` rows and on every event, so a crash loses at most that many rows; a fault is
written as a row of its own with `event` set, handed over before the safe stop starts, so the
log says what happened and why. `read_log` parses a log back (tests, plots).

A file name ending in ``.mcap`` is an MCAP log instead (hil.streams: one channel per stream,
the same values); ``open_writer`` chooses, and ``read_log`` reads either.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Iterable, Sequence

from drivers.logfile import LogFile, RowColumns


def columns(joints: Sequence[str]) -> list[str]:
    cols = ["t_s", "cycle", "phase", "contact"]
    for j in joints:
        cols += [f"q_d_{j}", f"q_a_{j}", f"qdot_d_{j}", f"qdot_a_{j}", f"tau_d_{j}", f"tau_hat_{j}",
                 f"tau_meas_{j}", f"tau_cmd_{j}", f"kp_{j}", f"kd_{j}"]
    cols += ["P_d_x", "P_d_z", "P_a_x", "P_a_z", "F_x", "F_z", "F_hat_z", "z_d", "zdot_d", "zddot_d",
             "z_hat", "zdot_hat", "missing", "late", "cycle_us", "compute_us", "overruns", "event"]
    return cols


def is_mcap(path) -> bool:
    return path is not None and str(path).lower().endswith(".mcap")


def open_writer(path: str | Path | None, joints: Sequence[str], decimate: int = 1, live=None,
                rate_Hz: float | None = None, links: tuple[float, float] | None = None):
    """The run's telemetry writer: CSV, or MCAP for a ``.mcap`` path; with ``live`` (a
    hil.live.LiveServer) the same messages also go to its viewers. None: no path, no live.
    rate_Hz: the control rate (the streams advertise theirs: rate_Hz / decimate). links: the
    leg's (l1, l2), for the streams' 3-D scene (hil.streams)."""
    if path is None and live is None:
        return None
    if path is not None and not is_mcap(path) and live is None:
        return TelemetryWriter(path, joints, decimate=decimate)
    from hil.streams import Streams, TelemetryStreams

    targets = [live.streams] if live is not None else []
    if is_mcap(path):
        s = Streams()
        s.open_mcap(path)
        targets.append(s)
    tel = TelemetryStreams(targets, joints, decimate=decimate, rate_Hz=rate_Hz, links=links)
    if path is not None and not is_mcap(path):
        return Tee(TelemetryWriter(path, joints, decimate=decimate), tel)
    return tel


class Tee:
    """The CSV writer and the live view's streams: every call to both (rows: the first's)."""

    def __init__(self, first, second) -> None:
        self.first, self.second = first, second

    @property
    def rows(self) -> int:
        return self.first.rows

    @property
    def closed(self) -> bool:
        return self.first.closed

    def row(self, cycle: int, values: Sequence) -> None:
        self.first.row(cycle, values)
        self.second.row(cycle, values)

    def event(self, t_s: float, cycle: int, phase: str, text: str) -> None:
        self.first.event(t_s, cycle, phase, text)
        self.second.event(t_s, cycle, phase, text)

    def flush(self) -> None:
        self.first.flush()
        self.second.flush()

    def close(self) -> None:
        try:
            self.first.close()
        finally:
            self.second.close()


class TelemetryWriter:
    def __init__(self, path: str | Path, joints: Sequence[str], decimate: int = 1, flush_rows: int = 20):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.cols = columns(joints)
        self.decimate = max(1, int(decimate))
        self.flush_rows = max(1, int(flush_rows))
        self._f = LogFile(self.path)     # written by a background thread: the loop never waits on the disk
        self._w = csv.writer(self._f)
        self._w.writerow(self.cols)
        self._f.flush()
        self._pending = 0
        self.rows = 0
        self.closed = False

    def row(self, cycle: int, values: Sequence) -> None:
        """Values in column order (without `event`). Decimated by cycle number."""
        if cycle % self.decimate:
            return
        self._w.writerow([_fmt(v) for v in values] + [""])
        self.rows += 1
        self._pending += 1
        if self._pending >= self.flush_rows:
            self.flush()

    def event(self, t_s: float, cycle: int, phase: str, text: str) -> None:
        """A row that records an event (fault, phase change), flushed at once."""
        self._w.writerow(event_row(len(self.cols), _fmt(t_s), cycle, phase, text))
        self.rows += 1
        self.flush()

    def flush(self) -> None:
        """Hand the buffered rows to the writer thread (it writes them at once, without the loop)."""
        if self.closed:
            return
        self._f.flush()
        self._pending = 0

    def close(self) -> None:
        """Write everything; OSError if the log could not be written."""
        if not self.closed:
            self.closed = True
            self._f.close()

    def __enter__(self) -> "TelemetryWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class TelemetryRecord:
    """The telemetry in memory (a sweep's run: no file, no text), with TelemetryWriter's calls;
    ``as_log()`` is what ``read_log`` of the CSV would give (numbers unrounded), each column
    built when it is read (drivers.logfile.RowColumns)."""

    def __init__(self, joints: Sequence[str]):
        self.cols = columns(joints)
        self._rows: list[list] = []
        self.closed = False

    @property
    def rows(self) -> int:
        return len(self._rows)

    def row(self, cycle: int, values: Sequence) -> None:
        self._rows.append([*values, ""])

    def event(self, t_s: float, cycle: int, phase: str, text: str) -> None:
        self._rows.append(event_row(len(self.cols), t_s, cycle, phase, text))

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self.closed = True

    def as_log(self) -> RowColumns:
        return RowColumns(self.cols, self._rows)


def event_row(n: int, t_s, cycle: int, phase: str, text: str) -> list:
    """An event's row of ``n`` columns: time, cycle, phase, the text in the last; empty cells."""
    values: list = [""] * n
    values[0], values[1], values[2] = t_s, cycle, phase
    values[-1] = text.replace("\n", " ")
    return values


def _fmt(v) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.6g}"
    return str(v)


def read_log(path: str | Path) -> dict[str, list]:
    """Columns of a telemetry (or truth) CSV or MCAP; numbers as floats, other cells as strings."""
    if is_mcap(path):
        from hil.streams import read_mcap
        return read_mcap(path)
    with open(path, newline="") as f:
        r = csv.reader(f)
        header = next(r)
        cols: dict[str, list] = {h: [] for h in header}
        for row in r:
            if len(row) != len(header):
                raise ValueError(f"{path}: row {sum(map(len, cols.values())) // len(header) + 2} has "
                                 f"{len(row)} cells, header has {len(header)}")
            for h, cell in zip(header, row):
                cols[h].append(_parse(cell))
    return cols


def _parse(cell: str):
    try:
        return float(cell)
    except ValueError:
        return cell


def data_rows(log: dict[str, list]) -> Iterable[int]:
    """Indices of the rows that are cycles (not events)."""
    return [i for i, e in enumerate(log["event"]) if e == ""]
