"""The physics kernel as the package builds it (CMakeLists.txt, sim_backend._kernel): installed
with the package, nothing compiled at run time, and the two messages that say what to do."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sim_backend import kernel

ROOT = Path(__file__).resolve().parents[2]


def test_the_kernel_is_the_installed_extension_module_and_checks_itself():
    path = Path(kernel.library_path())
    assert path.name.startswith("_kernel.") and path.suffix in (".so", ".pyd")
    r = subprocess.run([sys.executable, "-m", "sim_backend.kernel"], capture_output=True, text=True,
                       env={**os.environ, "CXX": "/nonexistent"}, timeout=120)   # no compiler used
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"{path}: ok (aba as pinocchio {kernel.pin.__version__}'s)"


def test_a_missing_module_says_in_one_line_what_to_do(monkeypatch):
    kernel.library.cache_clear()
    monkeypatch.setitem(sys.modules, kernel.MODULE, None)        # as if it was never built
    try:
        with pytest.raises(kernel.KernelBuildError) as e:
            kernel.library()
    finally:
        kernel.library.cache_clear()
    msg = str(e.value)
    assert "\n" not in msg
    assert "sim_backend._kernel is not built" in msg and "pip install -e ." in msg and "wheel" in msg


def test_bound_buffers_are_checked_not_copied():
    """The kernel writes q, v, the motor table and out in place: a buffer it would have to
    convert (a copy it then writes) or of the wrong size is refused."""
    import pinocchio as pin

    m = pin.Model()
    m.addJoint(0, pin.JointModelRY(), pin.SE3.Identity(), "j1")
    m.appendBodyToJoint(1, pin.Inertia.FromSphere(1.0, 0.1), pin.SE3.Identity())
    nf = len(kernel.motor_fields())
    q, v, out = np.zeros(1), np.zeros(1), np.zeros(4)
    k = kernel.Kernel(m, None, q, v, np.zeros((0, nf)), out)
    with pytest.raises(ValueError, match="float64"):
        k.bind(q.astype(np.float32), v, np.zeros((0, nf)), out)
    with pytest.raises(ValueError, match="expected 1"):
        k.bind(np.zeros(2), v, np.zeros((0, nf)), out)
    with pytest.raises(ValueError, match="columns"):
        k.bind(q, v, np.zeros((1, nf - 1)), out)
    k.step_torque(np.array([1.0]), 0.01)
    assert v[0] > 0.0 and q[0] > 0.0                 # the caller's arrays, written in place


@pytest.mark.skipif(shutil.which("cmake") is None, reason="no cmake on PATH (pip fetches one to build)")
def test_a_build_without_a_compiler_says_in_one_line_what_to_install(tmp_path):
    r = subprocess.run(["cmake", "-S", str(ROOT), "-B", str(tmp_path / "build")], capture_output=True,
                       text=True, env={**os.environ, "CXX": "/nonexistent"}, timeout=120)
    assert r.returncode != 0
    lines = [ln.strip() for ln in r.stderr.splitlines() if "hil:" in ln]
    assert lines == ["hil: building the emulator's physics kernel needs a C++17 compiler: "
                     "apt install g++ (or set CXX), or install a prebuilt wheel"]
