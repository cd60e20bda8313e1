"""Kalman estimate tau_hat of the actual joint torque (robot side, joint side units).

The drivers report a torque computed from motor current: noisy, biased, quantised. The motion
model: each driver applies its MIT law on the command in force,

    tau_model = kp (p_des - q_a) + kd (v_des - qdot_a) + t_ff           (from the reply's q, qdot)

through its current loop, a first-order lag with time constant T_lag:

    tau[k+1] = a tau[k] + (1 - a) tau_model[k],   a = exp(-dt / T_lag)

and the measurement is z = tau_meas. State x = tau per joint. Process noise covers what the
model does not know (saturation, friction, the driver's 40 kHz loop between our samples);
measurement noise is the reading's scatter. A cycle without a reply from a joint skips that
joint's update (prediction only).

Two implementations of the same filter:
  "filterpy"  filterpy.kalman.KalmanFilter over all joints (dim_x = dim_z = dim_u = n)
  "scalar"    the same equations per joint in plain floats: F, B, H, Q, R are diagonal, so the
              joint filters are independent and the matrix filter reduces to them exactly
              (tests check both agree to 1e-9); about 10x cheaper per cycle, the default.
"""

from __future__ import annotations

import math

import numpy as np


class TorqueKalman:
    def __init__(self, n_joints: int, dt_s: float, lag_s: float, process_noise_Nm: float,
                 measurement_noise_Nm: float, implementation: str = "scalar"):
        if implementation not in ("scalar", "filterpy"):
            raise ValueError(f"Kalman implementation must be 'scalar' or 'filterpy', got {implementation!r}")
        self.n = n_joints
        self.implementation = implementation
        self.a = math.exp(-dt_s / lag_s) if lag_s > 0 else 0.0
        self.q = process_noise_Nm ** 2
        self.r = measurement_noise_Nm ** 2
        self.x = [0.0] * n_joints
        self.P = [1e4] * n_joints
        self._kf = None
        if implementation == "filterpy":
            from filterpy.kalman import KalmanFilter

            kf = KalmanFilter(dim_x=n_joints, dim_z=n_joints, dim_u=n_joints)
            kf.F = np.eye(n_joints) * self.a
            kf.B = np.eye(n_joints) * (1.0 - self.a)
            kf.H = np.eye(n_joints)
            kf.Q = np.eye(n_joints) * self.q
            kf.R = np.eye(n_joints) * self.r
            kf.P = np.eye(n_joints) * 1e4
            self._kf = kf

    def reset(self, tau0) -> None:
        self.x = [float(v) for v in tau0]
        self.P = [self.r] * self.n
        if self._kf is not None:
            self._kf.x = np.asarray(tau0, dtype=float).reshape(self.n, 1).copy()
            self._kf.P = np.eye(self.n) * self.r

    @property
    def tau_hat(self) -> tuple[float, ...]:
        if self._kf is not None:
            return tuple(self._kf.x.ravel().tolist())
        return tuple(self.x)

    def step(self, tau_model, tau_meas, fresh) -> tuple[float, ...]:
        """Predict with the driver law's torque, update with the readings that arrived;
        tau_hat, one float per joint."""
        if self._kf is not None:
            return self._step_filterpy(tau_model, tau_meas, fresh)
        a, b, q, r = self.a, 1.0 - self.a, self.q, self.r
        x, P = self.x, self.P
        for i in range(self.n):
            xi = a * x[i] + b * tau_model[i]          # predict
            Pi = a * a * P[i] + q
            if fresh[i]:                              # update
                k = Pi / (Pi + r)
                xi += k * (tau_meas[i] - xi)
                # Joseph form, as filterpy: (1 - k)^2 P + k^2 R
                Pi = (1.0 - k) * (1.0 - k) * Pi + k * k * r
            x[i] = xi
            P[i] = Pi
        return tuple(x)

    def _step_filterpy(self, tau_model, tau_meas, fresh) -> tuple[float, ...]:
        kf = self._kf
        kf.predict(u=np.asarray(tau_model, dtype=float).reshape(self.n, 1))
        fresh = np.asarray(fresh, dtype=bool)
        if np.all(fresh):
            kf.update(np.asarray(tau_meas, dtype=float).reshape(self.n, 1))
        elif np.any(fresh):
            # A missing reading: a huge variance on that joint turns its update off.
            R = kf.R.copy()
            for i, ok in enumerate(fresh):
                if not ok:
                    R[i, i] = 1e12
            z = np.where(fresh, tau_meas, kf.x.ravel()).reshape(self.n, 1)
            kf.update(z, R=R)
        return tuple(kf.x.ravel().tolist())


def measured(states, n: int) -> tuple[tuple, tuple, tuple, list]:
    """q_a, qdot_a, tau_meas (tuples of floats) and fresh (a list of bools) of one cycle's
    ``JointState``s (n joints): the controller's per-tick data is plain floats (numpy costs
    more than the arithmetic on a leg's few joints)."""
    q, qdot, tau, fresh = [], [], [], []
    for s in states:
        q.append(s.q_rad)
        qdot.append(s.qdot_rad_s)
        tau.append(s.tau_Nm)
        fresh.append(s.fresh)
    return tuple(q), tuple(qdot), tuple(tau), fresh


def driver_law(q_d: float, qdot_d: float, tau_ff: float, kp: float, kd: float,
               q_a: float, qdot_a: float) -> float:
    """The MIT driver law of one joint on its last command, at the measured state."""
    return kp * (q_d - q_a) + kd * (qdot_d - qdot_a) + tau_ff


def driver_law_torque(q_d, qdot_d, tau_ff, kp, kd, q_a, qdot_a) -> tuple[float, ...]:
    """driver_law for every joint (sequences, one value per joint)."""
    return tuple(map(driver_law, q_d, qdot_d, tau_ff, kp, kd, q_a, qdot_a))


def kalman_from_config(cfg, dt_s: float) -> TorqueKalman:
    k = cfg.kalman
    return TorqueKalman(len(cfg.joints), dt_s, k.driver_lag_s, k.tau_process_noise_Nm,
                        k.tau_measurement_noise_Nm, k.implementation)
