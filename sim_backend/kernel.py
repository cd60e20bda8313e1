"""Load and bind the physics-rate kernel (``kernel.cpp``: motors, stops, ground, aba).

The kernel is the extension module ``sim_backend._kernel`` (nanobind), compiled when the package
is installed (``pip install -e .`` from this tree, or a wheel; CMakeLists.txt) against the
headers of the Pinocchio wheels, header-only; nothing is compiled at run time. Its model is
checked against ``pinocchio.aba`` each time one is built. A compiler is needed only to install
from source (a prebuilt wheel needs none), and only the emulator loads the kernel, never a
driven leg.

    python -m sim_backend.kernel            check it loads (one aba against Pinocchio), print where
"""

from __future__ import annotations

import importlib
import sys
from functools import lru_cache

import numpy as np
import pinocchio as pin

# Pinocchio joint short names -> kernel.cpp's type codes (and its joint collection)
JOINT_CODES = {"JointModelRX": 1, "JointModelRY": 2, "JointModelRZ": 3, "JointModelPX": 4,
               "JointModelPY": 5, "JointModelPZ": 6, "JointModelRevoluteUnaligned": 7,
               "JointModelPrismaticUnaligned": 8}
MODULE = "sim_backend._kernel"


class KernelBuildError(RuntimeError):
    """The kernel is not built or cannot load, or a model it cannot take (the message says
    what to do)."""


class PlantDiverged(RuntimeError):
    """The emulated state stopped being finite (the message names the coordinate)."""


@lru_cache(maxsize=1)
def library():
    """The compiled kernel module."""
    try:
        return importlib.import_module(MODULE)
    except ImportError as e:
        missing = isinstance(e, ModuleNotFoundError) and e.name == MODULE
        why = "is not built" if missing else f"does not load ({e})"
        raise KernelBuildError(
            f"the emulator's physics kernel {MODULE} {why}: install the package, "
            f"pip install -e . in the source tree (needs g++) or pip install a hil wheel") from None


def library_path() -> str:
    """Where the loaded kernel module is."""
    return library().__file__


@lru_cache(maxsize=1)
def motor_fields() -> dict[str, int]:
    """Motor table column -> index, as kernel.cpp defines them."""
    names = library().motor_fields().strip(",").split(",")
    return {n: i for i, n in enumerate(names)}


def _error(e: RuntimeError) -> RuntimeError:
    msg = str(e)
    return (PlantDiverged if "not finite" in msg else RuntimeError)(f"physics kernel: {msg}")


class Kernel:
    """One Pinocchio model inside the kernel (the plant keeps one per rig state).

    ``q``, ``v`` (the model's state), ``motors`` (the motor table) and ``out`` (grf_x, grf_z,
    contact, the run's peak grf_z) are numpy arrays the kernel reads and writes in place.
    """

    def __init__(self, model: pin.Model, foot_frame_id: int | None, q: np.ndarray, v: np.ndarray,
                 motors: np.ndarray, out: np.ndarray) -> None:
        lib = library()
        nj = model.njoints - 1
        types, parents = np.zeros(nj, np.intc), np.zeros(nj, np.intc)
        places, axes = np.zeros((nj, 12)), np.zeros((nj, 3))
        inert = np.zeros((nj, 10))
        for j in range(1, model.njoints):
            jm = model.joints[j]
            code = JOINT_CODES.get(jm.shortname())
            if code is None or jm.nq != 1:
                raise KernelBuildError(f"joint {model.names[j]!r}: the kernel has no {jm.shortname()} "
                                       f"(it knows: {', '.join(JOINT_CODES)})")
            if jm.idx_q != j - 1 or jm.idx_v != j - 1:
                raise KernelBuildError(f"joint {model.names[j]!r}: expected q index {j - 1}")
            types[j - 1], parents[j - 1] = code, model.parents[j]
            M = model.jointPlacements[j]
            places[j - 1] = np.concatenate([M.rotation.reshape(-1), M.translation])
            if code in (7, 8):
                axes[j - 1] = jm.extract().axis     # the generic JointModel has no axis
            I = model.inertias[j]
            S = I.inertia
            inert[j - 1] = [I.mass, *I.lever, S[0, 0], S[0, 1], S[1, 1], S[0, 2], S[1, 2], S[2, 2]]
        g = np.array(model.gravity.linear, float)
        arm = np.array(model.armature, float)
        foot_parent, foot_place = -1, np.zeros(12)
        if foot_frame_id is not None:
            f = model.frames[foot_frame_id]
            foot_parent = int(f.parentJoint)
            # the frame's placement in its parent joint (frames on frames are flattened here)
            foot_place = np.concatenate([f.placement.rotation.reshape(-1), f.placement.translation])
        try:
            self._k = lib.Model(nj, types, parents, places, axes, inert, arm, g, foot_parent,
                                foot_place)
        except RuntimeError as e:
            raise KernelBuildError(f"kernel model: {e}") from None
        self.model = model
        self.nv = model.nv
        self._check_against_pinocchio(model)
        self.bind(q, v, motors, out)

    def _check_against_pinocchio(self, model: pin.Model) -> None:
        """The rebuilt model must be Pinocchio's: one aba evaluation, compared."""
        rng = np.random.default_rng(0)
        q = rng.uniform(-1.0, 1.0, model.nq)
        v = rng.uniform(-1.0, 1.0, model.nv)
        tau = rng.uniform(-1.0, 1.0, model.nv)
        a = np.zeros(model.nv)
        try:
            self._k.aba(q, v, tau, a)
        except RuntimeError as e:
            raise _error(e) from None
        ref = pin.aba(model, model.createData(), q, v, tau)
        if not np.allclose(a, ref, rtol=1e-9, atol=1e-9):
            raise KernelBuildError(f"kernel model differs from Pinocchio's: aba {a} vs {ref}")

    def set_contact(self, k: float, c: float, mu: float, b: float, vector_space: bool,
                    hunt_crossley: bool = False, exponent: float = 1.0, alpha: float = 0.0) -> None:
        self._k.set_contact(k, c, mu, b, bool(vector_space), bool(hunt_crossley), exponent, alpha)

    def set_stops(self, rows) -> None:
        a = np.ascontiguousarray(np.array(rows, float).reshape(-1, 5))
        self._k.set_stops(a)

    def bind(self, q: np.ndarray, v: np.ndarray, motors: np.ndarray, out: np.ndarray) -> None:
        for name, a in (("q", q), ("v", v), ("motors", motors), ("out", out)):
            if a.dtype != np.float64 or not a.flags.c_contiguous:
                raise ValueError(f"kernel buffer {name}: needs float64, C-contiguous")
        self._bufs = (q, v, motors, out)      # keep them alive while bound (the module does too)
        self._k.bind(q, v, motors, out)
        self._run = self._k.run

    def run(self, n: int, dt: float) -> None:
        """n substeps, motors driving."""
        try:
            self._run(n, dt)
        except RuntimeError as e:
            raise _error(e) from None

    def step_torque(self, tau: np.ndarray, dt: float) -> None:
        """One substep with generalized torques ``tau`` (length nv), no motors."""
        try:
            self._k.step_torque(np.ascontiguousarray(tau, float), dt)
        except RuntimeError as e:
            raise _error(e) from None


def self_check() -> str:
    """One model through the kernel: a 3-joint chain of the kinds the emulated leg has, its aba
    compared with Pinocchio's (Kernel does it), one torque step; the module's path."""
    m = pin.Model()
    parent = 0
    for j, joint in enumerate((pin.JointModelPZ(), pin.JointModelRY(),
                               pin.JointModelRevoluteUnaligned(0.0, 0.6, 0.8))):
        parent = m.addJoint(parent, joint, pin.SE3(np.eye(3), np.array([0.0, 0.05 * j, -0.3 * j])),
                            f"j{j + 1}")
        m.appendBodyToJoint(parent, pin.Inertia(1.0 + j, np.array([0.01, 0.0, -0.1]),
                                                np.diag([0.02, 0.03, 0.01 + 0.01 * j])), pin.SE3.Identity())
    m.armature = np.full(m.nv, 1e-3)
    q, v = np.zeros(m.nq), np.zeros(m.nv)
    k = Kernel(m, None, q, v, np.zeros((0, len(motor_fields()))), np.zeros(4))
    k.step_torque(np.ones(m.nv), 1e-4)
    if not np.all(np.isfinite(q)) or not np.any(v != 0.0):
        raise KernelBuildError(f"kernel step did not move the chain: q {q}, v {v}")
    return library_path()


def main() -> int:
    try:
        path = self_check()
    except KernelBuildError as e:
        print(f"hil: {e}", file=sys.stderr)
        return 1
    print(f"{path}: ok (aba as pinocchio {pin.__version__}'s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
