"""A log file written by a background thread, so a control loop never waits on the disk.

Under heavy disk writeback a plain ``write()`` blocks in the kernel: measured here, a 1 kHz hop
loop that flushed its telemetry every 20 rows stalled for 5-9 ms at a time (324 gaps of more
than 3 ms between its commands in one run) while another process wrote 4 GB. ``LogFile`` keeps
the caller's side to appending strings: ``flush()`` hands what is buffered to the writer thread,
which writes and flushes it (the write releases the GIL); ``close()`` writes the rest and joins.
A write that fails is kept and raised by ``close()``: a log that could not be written is not
silently short. Used by the hop's telemetry and the emulator's truth log (text), and under
the MCAP writer (``binary=True``: each write is handed over as it comes, the writer's chunks
being large already). ``RowColumns``: rows kept in memory read as a log's columns.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Mapping
from pathlib import Path
from typing import Iterator, Sequence


class LogFile:
    """A text file: ``write(s)`` buffers, ``flush()`` hands over, ``close()`` finishes. Binary:
    ``write(b)`` hands over at once."""

    def __init__(self, path: str | Path, binary: bool = False) -> None:
        self.path = Path(path)
        self.binary = binary
        self._f = open(self.path, "wb") if binary else open(self.path, "w", newline="", encoding="utf-8")
        self._buf: list[str] = []
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self.error: OSError | None = None
        self._thread = threading.Thread(target=self._run, daemon=True, name=f"log-{self.path.name}")
        self._thread.start()

    def write(self, s) -> int:
        if self.binary:
            b = bytes(s)
            self._q.put(b)
            return len(b)
        self._buf.append(s)
        return len(s)

    def flush(self) -> None:
        if self._buf:
            self._q.put("".join(self._buf))
            self._buf = []

    def _run(self) -> None:
        while (chunk := self._q.get()) is not None:
            if self.error is not None:
                continue
            try:
                self._f.write(chunk)
                self._f.flush()
            except OSError as e:   # e.g. the disk is full: close() says so
                self.error = e

    def close(self) -> None:
        if self._f.closed:
            return
        self.flush()
        self._q.put(None)
        self._thread.join()
        try:
            self._f.close()
        except OSError as e:
            self.error = self.error or e
        if self.error is not None:
            raise OSError(f"{self.path}: the log could not be written: {self.error}") from self.error


class RowColumns(Mapping):
    """Rows kept in memory (a sweep's telemetry, its truth), read as columns: ``{name: list}``,
    what ``read_log`` of the file would give. A column is built when it is first read, then
    kept: a run's evaluation reads a few of the telemetry's forty, and a transposition of every
    row into every column cost a sweep's run 20-50 ms (as_log and the truth's, timed after a run)."""

    def __init__(self, names: Sequence[str], rows: Sequence[Sequence]) -> None:
        self._index = {n: i for i, n in enumerate(names)}
        self._rows = list(rows)          # the rows so far: later ones are not this log's
        self._built: dict[str, list] = {}

    def __getitem__(self, name: str) -> list:
        col = self._built.get(name)
        if col is None:
            i = self._index[name]        # KeyError: no such column
            col = self._built[name] = [r[i] for r in self._rows]
        return col

    def __contains__(self, name) -> bool:
        return name in self._index       # without building it

    def __iter__(self) -> Iterator[str]:
        return iter(self._index)

    def __len__(self) -> int:
        return len(self._index)

    def __repr__(self) -> str:
        return f"RowColumns({len(self._index)} columns, {len(self._rows)} rows)"
