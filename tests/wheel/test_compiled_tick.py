"""A wheel's compiled control tick (CMakeLists.txt, HIL_COMPILE_TICK): `pip wheel .` builds it,
every module on the list is an extension module there, and a lockstep hop (controller, codec,
emulator) run on it gives the editable install's results bit for bit (the modules are compiled
in Cython's pure-Python mode: every value stays a Python object, every operation the
interpreter's), and the classes a .pxd declares are extension types there (test_tick_pxd.py
checks the declarations against the .py); and on it the fault matrix (``hil faults --quick``)
detects every fault and stops the motors, and tests/drivers passes, as on the editable install.
It builds a whole wheel (the physics kernel too), once for the three tests: about 2 minutes, and
the matrix about 2 more.
"""

from __future__ import annotations

import importlib.machinery
import json
import math
import pickle
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
RUNS = Path(__file__).with_name("tick_runs.py")
ON_WHEEL = Path(__file__).with_name("on_wheel.py")


def tick_modules() -> list[str]:
    """HIL_TICK_MODULES of CMakeLists.txt, as module names."""
    m = re.search(r"set\(HIL_TICK_MODULES\s+([^)]*)\)", (ROOT / "CMakeLists.txt").read_text())
    assert m, "CMakeLists.txt: no set(HIL_TICK_MODULES ...)"
    return [p.removesuffix(".py").replace("/", ".") for p in m[1].split()]


def same(a, b) -> bool:
    """Equal, NaN equal to NaN, floats bit for bit (0.0 and -0.0 differ)."""
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or (a == b and math.copysign(1, a) == math.copysign(1, b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    return type(a) is type(b) and a == b


def run(tmp: Path, name: str, prefix: Path | None, modules: list[str]) -> dict:
    out = tmp / f"{name}.pkl"
    subprocess.run([sys.executable, str(RUNS), str(out), str(prefix or ""), ",".join(modules)],
                   check=True, timeout=600)
    return pickle.loads(out.read_bytes())


def on_wheel(site: Path, *args: str) -> subprocess.CompletedProcess:
    """``python -m ARGS`` on the wheel's modules (on_wheel.py: exit status 3 if a tick module is
    not the wheel's compiled one), from the repository's root."""
    return subprocess.run([sys.executable, str(ON_WHEEL), str(site), ",".join(tick_modules()), "-m", *args],
                          capture_output=True, text=True, timeout=900, stdin=subprocess.DEVNULL, cwd=ROOT)


@pytest.fixture(scope="module")
def wheel_site(tmp_path_factory) -> Path:
    """The wheel built and installed into a directory of its own, once for this file's tests."""
    modules = tick_modules()
    assert "hil.run" in modules and "sim_backend.server" in modules and "drivers.bus" in modules
    for m in modules:
        assert (ROOT / (m.replace(".", "/") + ".py")).is_file(), f"CMakeLists.txt HIL_TICK_MODULES: no {m}"
    tmp = tmp_path_factory.mktemp("wheel")
    wheels = tmp / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(wheels), str(ROOT)],
                   check=True, timeout=1200, stdin=subprocess.DEVNULL)
    (wheel,) = wheels.glob("hil-*.whl")
    site = tmp / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(site), str(wheel)],
                   check=True, timeout=300)
    return site


def test_the_wheels_compiled_tick_gives_the_same_hop(tmp_path, wheel_site):
    modules = tick_modules()
    pure = run(tmp_path, "pure", None, modules)
    compiled = run(tmp_path, "compiled", wheel_site, modules)
    ext = tuple(importlib.machinery.EXTENSION_SUFFIXES)
    for m in modules:
        assert pure["files"][m].endswith(".py"), f"the editable install runs {m} from {pure['files'][m]}"
        assert compiled["files"][m].endswith(ext), f"the wheel's {m} is not compiled: {compiled['files'][m]}"
        assert compiled["files"][m].startswith(str(wheel_site))
    from test_tick_pxd import declared, pxd_files       # the .pxd files' classes: extension types there only
    for pxd in pxd_files():
        mod = ".".join(pxd.relative_to(ROOT).with_suffix("").parts)
        for name in declared(pxd):
            assert compiled["extension_types"][f"{mod}.{name}"], f"the wheel's {mod}.{name} is not an extension type"
            assert not pure["extension_types"][f"{mod}.{name}"], f"the editable install's {mod}.{name} is one"
    for i, (p, c) in enumerate(zip(pure["runs"], compiled["runs"])):
        for part, a, b in zip(("summary", "telemetry", "truth"), p, c):
            assert same(a, b), f"run {i}: the compiled tick's {part} differs from the editable install's"
    assert pure["runs"][0][0]["hops_completed"] == 1 and pure["runs"][1][0]["hops_completed"] == 2


def test_the_wheels_compiled_tick_stops_the_motors_on_every_fault(wheel_site):
    """The fault matrix (hil faults --quick: every in-process case, detection and safe stop
    measured on the bus by a third node) on the wheel's compiled modules: the bit-for-bit hop
    above ends in the normal stop only, and MotorBus's stop is a cpdef there (drivers/bus.pxd)."""
    done = on_wheel(wheel_site, "hil.cli", "faults", "--quick", "--json")
    assert done.returncode != 3, done.stderr            # not the wheel's modules: nothing was tested
    rows = json.loads(done.stdout)
    assert len(rows) >= 10, rows
    bad = {r["key"]: r["problems"] for r in rows if not r["ok"]}
    assert not bad and done.returncode == 0, f"on the wheel: {bad or done.stderr[-2000:]}"
    assert {r["outcome"] for r in rows} == {"stopped", "rode through"}


def test_the_drivers_tests_pass_on_the_wheels_compiled_modules(wheel_site):
    """tests/drivers (the MotorBus cycle, its safe stop on every exit path, the codecs) run on
    the wheel's compiled modules, as on the editable install."""
    done = on_wheel(wheel_site, "pytest", "-q", "-p", "no:cacheprovider", "-m", "not vcan", "tests/drivers")
    assert done.returncode == 0, f"tests/drivers on the wheel:\n{done.stdout[-3000:]}{done.stderr[-2000:]}"
    assert re.search(r"\b\d{3} passed", done.stdout), done.stdout[-500:]


def test_a_run_on_the_wheel_leaves_no_reference_cycles(wheel_site):
    """tests/sweep's check that a run leaves nothing for the garbage collector, on the compiled
    modules: a compiled closure keeps its scope and function in a cycle where the interpreter's
    does not (hil.model.load_model's did, with a Pinocchio model in it)."""
    done = on_wheel(wheel_site, "pytest", "-q", "-p", "no:cacheprovider",
                    "tests/sweep/test_sweep.py::test_a_run_leaves_no_reference_cycles")
    assert done.returncode == 0, f"on the wheel:\n{done.stdout[-3000:]}{done.stderr[-2000:]}"
    assert re.search(r"\b1 passed", done.stdout), done.stdout[-500:]
