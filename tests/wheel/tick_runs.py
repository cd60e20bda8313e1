"""Run by test_compiled_tick.py in a child process: the lockstep hop of two configs (the sweep's
single run: controller, codec and emulator in this process), which of the control tick's
modules are compiled, and which of their classes are extension types (the .pxd files'); pickled
to argv[1].

    python tick_runs.py OUT PREFIX MODULES

PREFIX: a directory holding an installed wheel (pip install --target), imported instead of the
editable install (on_wheel.use_wheel); "" for the editable install.
MODULES: the tick's modules (comma-separated), whose files are reported.
"""

from __future__ import annotations

import importlib
import pickle
import sys
from collections.abc import Mapping

HEAPTYPE = 1 << 9                  # Py_TPFLAGS_HEAPTYPE: a class statement's type, not an extension type's
TIMING = ("compute_us", "cycle_us", "bus_us", "cycle_lateness_us", "held_s")   # wall-clock columns


def _without_timing(d):
    if not isinstance(d, Mapping):     # the summary's dicts, the log's columns (RowColumns)
        return d
    return {k: _without_timing(v) for k, v in d.items() if k not in TIMING}


def main(out: str, prefix: str | None, modules: list[str]) -> None:
    if prefix:
        from on_wheel import use_wheel    # beside this script: its directory is on sys.path

        use_wheel(prefix)
    from hil.config import load_config
    from hil.sweep.run import run_config, simulate
    from sim_backend.inprocess import InProcess

    files = {m: importlib.import_module(m).__file__ for m in modules}
    extension_types = {f"{m}.{name}": not cls.__flags__ & HEAPTYPE
                       for m in modules for name, cls in vars(sys.modules[m]).items()
                       if isinstance(cls, type) and cls.__module__ == m}
    runs = []
    for values, seed, hops in (({}, 1, 1),
                               ({"emulator.plant.links.body.mass_scale": 1.1, "hop.v1_m_s": 1.9}, 3, 2)):
        cfg = run_config(load_config(), values, seed=seed, emulator=InProcess)
        res, log, truth = simulate(cfg, hops=hops, emulator=InProcess)
        runs.append((_without_timing(res.summary), _without_timing(log), _without_timing(truth)))   # dicts
    with open(out, "wb") as f:
        pickle.dump({"files": files, "extension_types": extension_types, "runs": runs}, f)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 and sys.argv[2] else None, sys.argv[3].split(","))
