"""Importing hil makes one BLAS thread the default (hil/__init__.py; docs/design.md, "Speed"):
a process that imports it before numpy starts no BLAS pool, and a choice already made stands."""

import os
import subprocess
import sys

# a product big enough for OpenBLAS to split across its pool, then the process's threads
PROGRAM = """
import os
import hil
import numpy as np
import scipy.linalg
a = np.ones((400, 400))
a @ a
scipy.linalg.solve(a + 400.0 * np.eye(400), np.ones(400))
print(len(os.listdir("/proc/self/task")), os.environ["OPENBLAS_NUM_THREADS"])
"""


def _threads(env: dict) -> tuple[int, str]:
    base = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    out = subprocess.run([sys.executable, "-c", PROGRAM], env={**base, **env}, capture_output=True,
                         text=True, check=True, timeout=120).stdout.split()
    return int(out[0]), out[1]


def test_importing_hil_first_leaves_one_thread():
    assert _threads({}) == (1, "1")
    if (os.cpu_count() or 1) >= 2:    # the count sees a pool where there is one: the user's own choice
        n, value = _threads({"OPENBLAS_NUM_THREADS": "2"})
        assert value == "2" and n >= 2
