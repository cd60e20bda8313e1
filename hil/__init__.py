"""hil: the hopping leg's controller, its planner and its programs (the ``hil`` command).

Importing it makes one BLAS thread the process's default (OPENBLAS_NUM_THREADS, OMP_NUM_THREADS,
unless already set): every matrix here is at most a few rows (a leg's Jacobian, the Kalman
filter's, the planner's QP), which one thread does at once, while a pool's idle threads spin on
the CPUs the control loop and the emulator share (docs/design.md, "Speed"). Too late if numpy
was imported first: set them yourself then.
"""

import os as _os

ONE_BLAS_THREAD = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}   # also a Ray task's runtime_env
for _name, _value in ONE_BLAS_THREAD.items():
    _os.environ.setdefault(_name, _value)
