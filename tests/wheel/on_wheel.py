"""Run a module as ``python -m`` would, from an installed wheel instead of the editable install:
test_compiled_tick.py runs ``hil faults`` and tests/drivers so, to see the compiled tick stop the
motors on every fault path. ``use_wheel`` is the import switch (tick_runs.py's too).

    python on_wheel.py PREFIX MODULES -m MODULE [ARGS...]

PREFIX: a directory holding the installed wheel (pip install --target); the editable install's
import hook is taken off sys.meta_path. MODULES: the tick's modules (comma-separated); each must
import from PREFIX as an extension module, else the run stops with exit status 3 before MODULE
starts (a run on the pure Python would pass for the wheel's).
"""

from __future__ import annotations

import importlib
import importlib.machinery
import runpy
import sys


def use_wheel(prefix: str) -> None:
    """Imports from the wheel installed in ``prefix``, not from the editable install (its import
    hook taken off sys.meta_path)."""
    sys.meta_path[:] = [f for f in sys.meta_path if "_editable" not in type(f).__module__]
    sys.path.insert(0, prefix)


def main(argv: list[str]) -> None:
    prefix, modules, dash_m, module, *args = argv
    if dash_m != "-m":
        raise SystemExit(f"usage: on_wheel.py PREFIX MODULES -m MODULE [ARGS...], not {dash_m!r}")
    use_wheel(prefix)
    ext = tuple(importlib.machinery.EXTENSION_SUFFIXES)
    for m in modules.split(","):
        f = importlib.import_module(m).__file__ or ""
        if not (f.startswith(prefix) and f.endswith(ext)):
            print(f"on_wheel.py: {m} is not the wheel's compiled module: {f}", file=sys.stderr)
            raise SystemExit(3)
    sys.argv = [module, *args]
    runpy.run_module(module, run_name="__main__", alter_sys=True)


if __name__ == "__main__":
    main(sys.argv[1:])
