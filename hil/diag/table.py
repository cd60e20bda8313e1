"""Plain-text tables for the terminal (no dependencies): ``format_table(headers, rows)``.

Cells are strings already formatted by the caller (units go in the header: ``q [rad]``);
columns whose cells all look numeric are right-aligned.
"""

from __future__ import annotations

import math
import re
from typing import Iterable, Sequence

_NUMERIC = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?%?$|^-$|^nan$|^inf$")


def fmt(x, digits: int = 3, unit: str = "") -> str:
    """A number for a table cell: fixed digits, '-' for None / NaN."""
    if x is None:
        return "-"
    if isinstance(x, float) and not math.isfinite(x):
        return "-" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if isinstance(x, float):
        return f"{x:.{digits}f}{unit}"
    return f"{x}{unit}"


def format_table(headers: Sequence[str], rows: Iterable[Sequence[object]],
                 indent: str = "") -> str:
    rows = [[str(c) for c in r] for r in rows]
    n = len(headers)
    for r in rows:
        if len(r) != n:
            raise ValueError(f"row {r} has {len(r)} cells, expected {n}")
    widths = [max([len(h)] + [len(r[i]) for r in rows]) for i, h in enumerate(headers)]
    right = [bool(rows) and all(_NUMERIC.match(r[i]) for r in rows) for i in range(n)]

    def line(cells):
        out = [c.rjust(w) if ra else c.ljust(w) for c, w, ra in zip(cells, widths, right)]
        return (indent + "  ".join(out)).rstrip()

    sep = indent + "  ".join("-" * w for w in widths)
    return "\n".join([line(headers), sep] + [line(r) for r in rows])


def histogram(values: Sequence[float], bins: int = 12, width: int = 40, unit: str = "",
              scale: float = 1.0, lo: float | None = None, hi: float | None = None
              ) -> tuple[list[float], list[int], str]:
    """(edges, counts, text) of a text histogram; ``scale`` multiplies values for display."""
    import numpy as np

    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return [], [], "(no samples)"
    lo = float(np.min(v)) if lo is None else lo
    hi = float(np.max(v)) if hi is None else hi
    if hi <= lo:
        hi = lo + 1e-9
    counts, edges = np.histogram(np.clip(v, lo, hi), bins=bins, range=(lo, hi))
    peak = max(int(counts.max()), 1)
    lines = []
    for c, a, b in zip(counts, edges[:-1], edges[1:]):
        bar = "#" * int(round(width * c / peak))
        lines.append(f"  {a * scale:9.1f} - {b * scale:9.1f} {unit:<3} {int(c):7d} {bar}")
    return [float(e) for e in edges], [int(c) for c in counts], "\n".join(lines)
