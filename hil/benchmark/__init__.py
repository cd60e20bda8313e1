"""Benchmarks of the stack (hil bench): components, the closed loop against the emulator."""

from __future__ import annotations

import importlib.machinery
import sys

_OURS = ("hil", "drivers", "sim_backend")


def tick_build() -> str:
    """Which build of the control tick this process runs: the imported modules of ours that are
    extension modules (a wheel's, CMakeLists.txt HIL_COMPILE_TICK), the physics kernel aside.
    Figures of the offline loop depend on it (about 1.5x): a benchmark prints it beside them."""
    ext = tuple(importlib.machinery.EXTENSION_SUFFIXES)
    compiled = sorted(name for name, m in list(sys.modules.items())
                      if name.split(".")[0] in _OURS and name != "sim_backend._kernel"
                      and (getattr(m, "__file__", None) or "").endswith(ext))
    if not compiled:
        return "pure Python (an editable install)"
    return f"compiled tick ({len(compiled)} modules, a wheel's)"
