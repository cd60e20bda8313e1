"""Kalman estimate tau_hat of the actual joint torque (robot side, joint side units).

The drivers report a torque computed from motor current: noisy, biased, quantised. The motion
model: each driver applies its MIT law on the command it last received,

    tau_model = kp (p_des - q_a) + kd (v_des - qdot_a) + t_ff           (from the reply's q, qdot)

through its current loop, a first-order lag with time constant T_lag:

    tau[k+1] = a tau[k] + (1 - a) tau_model[k],   a = exp(-dt / T_lag)

and the measurement is z = tau_meas. State x = tau per joint (filterpy KalmanFilter, all joints
in one filter). Process noise covers what the model does not know (saturation, friction,
the driver's 40 kHz loop between our samples); measurement noise is the reading's scatter.
A cycle without a reply from a joint skips that joint's update (prediction only).
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import KalmanFilter


class TorqueKalman:
    def __init__(self, n_joints: int, dt_s: float, lag_s: float, process_noise_Nm: float,
                 measurement_noise_Nm: float):
        self.n = n_joints
        a = math.exp(-dt_s / lag_s) if lag_s > 0 else 0.0
        kf = KalmanFilter(dim_x=n_joints, dim_z=n_joints, dim_u=n_joints)
        kf.F = np.eye(n_joints) * a
        kf.B = np.eye(n_joints) * (1.0 - a)
        kf.H = np.eye(n_joints)
        kf.Q = np.eye(n_joints) * process_noise_Nm ** 2
        kf.R = np.eye(n_joints) * measurement_noise_Nm ** 2
        kf.P = np.eye(n_joints) * 1e4
        self.kf = kf
        self._R = kf.R.copy()

    def reset(self, tau0: np.ndarray) -> None:
        self.kf.x = np.asarray(tau0, dtype=float).reshape(self.n, 1).copy()
        self.kf.P = np.eye(self.n) * self._R[0, 0]

    @property
    def tau_hat(self) -> np.ndarray:
        return self.kf.x.ravel()

    def step(self, tau_model: np.ndarray, tau_meas: np.ndarray, fresh: np.ndarray) -> np.ndarray:
        """Predict with the driver law's torque, update with the readings that arrived."""
        self.kf.predict(u=np.asarray(tau_model, dtype=float).reshape(self.n, 1))
        if np.all(fresh):
            self.kf.update(np.asarray(tau_meas, dtype=float).reshape(self.n, 1))
        elif np.any(fresh):
            # A missing reading: infinite noise on that joint turns its update off.
            R = self._R.copy()
            for i, ok in enumerate(fresh):
                if not ok:
                    R[i, i] = 1e12
            z = np.where(fresh, tau_meas, self.tau_hat).reshape(self.n, 1)
            self.kf.update(z, R=R)
        return self.tau_hat


def driver_law_torque(q_d, qdot_d, tau_ff, kp, kd, q_a, qdot_a) -> np.ndarray:
    """The MIT driver law on the last command, evaluated at the measured state."""
    return kp * (q_d - q_a) + kd * (qdot_d - qdot_a) + tau_ff
