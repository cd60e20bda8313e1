"""The fuzz layer: bounded for CI (HIL_FUZZ_FRAMES frames per target, default 1e5, about 30 s in
all); longer with, e.g.::

    HIL_FUZZ_FRAMES=1000000 .venv/bin/python -m pytest tests/fuzz -q

At the end of the run it prints the frames tried per target and the crashes (failed fuzz tests).
"""

from __future__ import annotations

from pathlib import Path

import fuzz_frames

HERE = Path(__file__).resolve().parent


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:
    if not fuzz_frames.TRIED and not fuzz_frames.CONFIGS_TRIED:
        return
    failed = [r for r in terminalreporter.stats.get("failed", [])
              if HERE in Path(str(r.fspath)).resolve().parents or Path(str(r.fspath)).resolve().parent == HERE]
    total = sum(fuzz_frames.TRIED.values())
    parts = ", ".join(f"{k} {v}" for k, v in sorted(fuzz_frames.TRIED.items()))
    terminalreporter.write_sep("-", "fuzz")
    terminalreporter.write_line(f"fuzz: {total} frames tried ({parts}); "
                                f"{sum(fuzz_frames.CONFIGS_TRIED.values())} mutated config files; "
                                f"crashes: {len(failed)}")
