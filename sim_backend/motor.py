"""Emulated motor drivers: firmware behaviour and motor model, one object per joint.

Each device is what sits at one CAN id on the real bus: it decodes the frames addressed to it
with the drivers' own codec (``drivers.protocols.mit`` / ``.odrive``, server side), keeps the
firmware's state (motor mode, stored command, zero, errors, watchdog) and, at the physics rate,
turns the joint's true state into the torque it applies. Values inside a device are MOTOR side
(what the wire carries); the joint <-> motor conversion is ``drivers.motor.JointMap`` (read
once at construction: the gear ratio, direction and zero offset are defined there only).

Motor model, per physics step (motor side unless noted; run by ``kernel.cpp`` on the motor
table, one row per device: the firmware here writes the command and mode into its row on every
frame and tick, the kernel writes back the torque and current state)::

    p_enc  = quantise(p - p_zero)                  rotor encoder, 2 pi / (2**encoder_bits N_int)
    t_req  = kp (p_des - p_enc) + kd (v_des - v) + t_ff          MIT driver law (ODrive: its
                                                                 cascaded pos/vel loop)
    t_sat  = clip(t_req, -peak_torque_Nm, +peak_torque_Nm)       torque (current) limit
    t_em  <- t_em + (1 - exp(-dt / current_lag_s)) (t_sat - t_em)   first-order current loop
    tau    = (joint side) d N t_em - F_c clip(qdot / v_eps, -1, 1) - b qdot   gearbox friction
    I      = t_em / (K_t N_int)   ;  dT/dt = (T_amb + R_th R I^2 - T) / tau_th   thermal model

``tau`` is the true output torque on the joint (the truth log's); the driver measures torque
from current, so its reading is ``t_em`` plus noise (std ``torque_noise_Nm``, joint side,
Gaussian, numpy's generator seeded by ``emulator.seed`` and the device index) and bias
(``torque_bias_Nm``, joint side): the gearbox friction is NOT in the reading, as on a
real actuator. The thermal model and the error checks run once per control period (``tick``),
on the period's mean I^2 and peak |t_em| that the kernel accumulates. A disabled or faulted driver applies no torque (t_em = 0 at once).

Errors latch and switch the torque off: over-temperature (T > ``max_temperature_C``),
over-current (|I| > ``max_current_A``), or injected (``faults``). MIT: entering motor mode
again (Damiao: the clear-error frame) clears a latched error whose cause is gone. ODrive:
Clear_Errors.
"""

from __future__ import annotations

import math
from math import floor   # not math.x(): compiled, a module's attribute is a lookup a call
from typing import TYPE_CHECKING

import numpy as np

from drivers.errors import FrameError
from drivers.motor import JointMap, MotorSpec
from drivers.protocols import mit, odrive
from drivers.protocols.mit import ReplyLayout, Special, pack_reply, unpack_command
from drivers.protocols.odrive import AxisState, CmdId, ControlMode

if TYPE_CHECKING:
    from hil.config import Actuator
    from sim_backend.config import Emulator
    from sim_backend.plant_model import Drive

TWO_PI = 2.0 * math.pi
Reply = tuple[int, bytes]   # (arbitration_id, data)

# generic fault names (``--fault error=NAME@T``) -> per-protocol codes
MIT_CODES = {"overtemp": 1, "overcurrent": 2}
DAMIAO_CODES = {"overtemp": 0xB, "overcurrent": 0xA}
# ODrive 0.5.x axis errors
ODRIVE_ERRORS = {"invalid_state": 0x1, "motor_failed": 0x40, "watchdog": 0x800,
                 "estop": 0x4000, "overtemp": 0x40000}
ODRIVE_CODES = {"overtemp": ODRIVE_ERRORS["overtemp"], "overcurrent": ODRIVE_ERRORS["motor_failed"]}


class Slot:
    """An attribute stored in the device's motor-table row (shared with the kernel)."""

    def __init__(self, field: str) -> None:
        self.field = field

    def __set_name__(self, owner, name: str) -> None:
        self.name = name

    def __get__(self, obj, cls=None):
        if obj is None:
            return self
        return obj._r[obj._f[self.field]]

    def __set__(self, obj, value: float) -> None:
        obj._r[obj._f[self.field]] = value


class Device:
    """What the motor models share: the joint map, the electrical, gear and thermal model.

    ``row``: this device's row of the plant's motor table (``Plant.motor_table[index]``) and
    ``fields`` its column names (``kernel.motor_fields()``); standalone when omitted.
    """

    protocol = "?"
    MODE_OFF, MODE_MIT, MODE_TORQUE, MODE_POS, MODE_VEL = 0.0, 1.0, 2.0, 3.0, 4.0

    p_zero_rad = Slot("p_zero")            # set-zero offset (firmware, not persistent)
    t_em_Nm = Slot("t_em")                 # electromagnetic torque (motor side)
    t_req_Nm = Slot("t_req")               # saturated request (motor side)
    tau_Nm = Slot("tau")                   # output torque on the joint (joint side), last step
    tau_em_joint_Nm = Slot("tau_em_joint")  # t_em at the joint
    tau_peak_Nm = Slot("tau_peak")         # tau of the largest |tau| in the last period's steps
    _i2_sum = Slot("i2_sum")               # sum of t_em^2 over the period's steps (thermal)
    _t_abs_max = Slot("t_abs_max")         # max |t_em| over the period (over-current)
    _steps = Slot("steps")
    _q = Slot("q")                         # last true joint state the motor saw
    _qdot = Slot("qdot")
    _mode = Slot("mode")

    def __init__(self, spec: MotorSpec, actuator: "Actuator", em: "Emulator", index: int,
                 physics_dt_s: float, row: np.ndarray | None = None,
                 fields: dict[str, int] | None = None, drive: "Drive | None" = None) -> None:
        if drive is None:   # the mirror's drive: [emulator]'s values, no voltage limit
            from sim_backend.plant_model import Drive
            drive = Drive(1.0, em.current_lag_s, 0.0, em.gear_friction_Nm, em.gear_viscous_Nm_s_per_rad,
                          None, actuator.phase_resistance_ohm or em.winding_resistance_ohm,
                          actuator.trip_current_A or em.max_current_A)
        self.drive = drive
        if row is None:
            from sim_backend.kernel import motor_fields
            fields = motor_fields()
            row = np.zeros(len(fields))
        self._f = fields
        self._r = memoryview(row)          # item access returns floats, no numpy scalars
        self._row = row
        # the per-frame / per-period paths index the row directly (a Slot costs a call)
        (self._i_q, self._i_qdot, self._i_t_em, self._i_i2, self._i_tmax, self._i_steps,
         self._i_stuck, self._i_v_est, self._i_p_zero, self._i_mode) = (
            fields[n] for n in ("q", "qdot", "t_em", "i2_sum", "t_abs_max", "steps", "stuck",
                                "v_est", "p_zero", "mode"))
        self.spec = spec
        self.joint = spec.joint
        self.channel = spec.channel
        self.index = index
        jm = JointMap(spec)  # the ONE joint <-> motor definition; read its affine maps once
        b = jm.q_to_motor(0.0)
        self._p_per_q = jm.q_to_motor(1.0) - b
        self._p_at_q0 = b
        self._v_per_qdot = jm.to_motor(0.0, 1.0, 0.0, 0.0, 0.0)[1]
        self._tau_per_t = jm.to_joint(0.0, 0.0, 1.0)[2]
        self.kt_out_Nm_per_A = float(actuator.torque_constant_Nm_per_A * actuator.internal_gear_ratio)
        self._kt2 = self.kt_out_Nm_per_A ** 2     # I^2 = t_em^2 / kt^2 (tick's thermal model)
        self.p_step_rad = TWO_PI / (2 ** em.encoder_bits * actuator.internal_gear_ratio)
        self._inv_step = 1.0 / self.p_step_rad
        lag, vf = float(drive.current_lag_s), float(drive.velocity_filter_s)
        # the kernel's constants; the torque limit, lag, friction and electrics live only in the row
        for name, value in (("p_per_q", self._p_per_q), ("p_at_q0", self._p_at_q0),
                            ("v_per_qdot", self._v_per_qdot), ("tau_per_t", self._tau_per_t),
                            ("inv_step", self._inv_step), ("p_step", self.p_step_rad),
                            ("t_peak", float(actuator.peak_torque_Nm)),
                            ("alpha", 1.0 if lag <= 0.0 else 1.0 - math.exp(-physics_dt_s / lag)),
                            ("fc", float(drive.friction_Nm)), ("b", float(drive.viscous_Nm_s_per_rad)),
                            ("inv_veps", 1.0 / float(em.friction_v_eps_rad_s)),
                            ("kt_scale", float(drive.kt_scale)), ("inv_kt", 1.0 / self.kt_out_Nm_per_A),
                            # back-EMF constant = the true torque constant (SI), at the output shaft
                            ("ke", self.kt_out_Nm_per_A * float(drive.kt_scale)),
                            ("r_ohm", float(drive.resistance_ohm)),
                            ("v_supply", float(drive.supply_voltage_V or 0.0)),
                            ("vf_beta", 0.0 if vf <= 0.0 else 1.0 - math.exp(-physics_dt_s / vf))):
            row[fields[name]] = value
        self._t_oc = float(drive.trip_current_A) * self.kt_out_Nm_per_A   # over-current torque
        self._ambient_C = float(em.ambient_C)
        self._r_th, self._tau_th = float(em.thermal_resistance_C_per_W), float(em.thermal_time_constant_s)
        self._r_w = float(drive.resistance_ohm)
        self._t_max_C = float(em.max_temperature_C)
        self._noise_m = float(em.torque_noise_Nm) / abs(self._tau_per_t)   # motor side std
        self._bias_m = float(em.torque_bias_Nm) / self._tau_per_t          # motor side
        # measurement noise drawn in blocks (one numpy call per block, seeded per device)
        self._rng = np.random.default_rng([int(em.seed), 1009, index])
        self._noise: list[float] = []
        self.timeout_s = float(em.command_timeout_s)

        self.temperature_C = self._ambient_C
        self.forced_error: int | None = None            # injected error code
        self.last_frame_t_s = 0.0
        self.frames = 0
        self.malformed = 0

    # --- conversions and readings ------------------------------------------------------------

    def encoder(self) -> tuple[float, float]:
        """What the driver's encoder says now: (p, v), motor side, after set-zero."""
        r = self._r
        if r[self._i_stuck]:
            return self.stuck
        # the joint map's p of the true q, less the set-zero offset, to the encoder's step (kernel.cpp's)
        p = floor((r[self._i_q] * self._p_per_q + self._p_at_q0 - r[self._i_p_zero]) * self._inv_step
                  + 0.5) * self.p_step_rad
        return p, r[self._i_v_est]   # the drive's own velocity estimate (kernel.cpp)

    def measured_torque(self) -> float:
        """Torque from current, motor side: t_em + noise + bias."""
        noise = self._noise
        if not noise:
            noise.extend((self._rng.standard_normal(4096) * self._noise_m + self._bias_m).tolist())
        return self._r[self._i_t_em] + noise.pop()

    @property
    def stuck(self) -> tuple[float, float] | None:
        """The frozen (p, v) of a stuck encoder, or None."""
        r, f = self._r, self._f
        return (r[f["stuck_p"]], r[f["stuck_v"]]) if r[f["stuck"]] else None

    @stuck.setter
    def stuck(self, pv: tuple[float, float] | None) -> None:
        r, f = self._r, self._f
        r[f["stuck"]] = 0.0 if pv is None else 1.0
        if pv is not None:
            r[f["stuck_p"]], r[f["stuck_v"]] = float(pv[0]), float(pv[1])

    def freeze_encoder(self) -> None:
        if self.stuck is None:
            self.stuck = (self.encoder()[0], 0.0)

    def sense(self, q: float, qdot: float) -> None:
        """Give the device the joint's true state (before the first step)."""
        r, f = self._r, self._f
        self._q, self._qdot = q, qdot
        r[self._i_v_est] = qdot * self._v_per_qdot
        r[f["p_raw_prev"]] = math.floor((q * self._p_per_q + self._p_at_q0) * self._inv_step + 0.5) * self.p_step_rad

    # --- physics rate: kernel.cpp, on this device's row ------------------------------------

    def sync_mode(self) -> None:
        """Write the firmware's state as the row's torque mode (after every state change)."""
        raise NotImplementedError

    # --- control-period rate ------------------------------------------------------------------

    def tick(self, t_s: float, dt_s: float) -> list[Reply]:
        """Once per control period: thermal model, error checks, watchdog; cyclic frames."""
        r = self._r
        steps = r[self._i_steps]
        if steps:
            i2 = r[self._i_i2] / steps / self._kt2
            power_W = self._r_w * i2
            self.temperature_C += dt_s * (self._ambient_C + self._r_th * power_W
                                          - self.temperature_C) / self._tau_th
        over_current = r[self._i_tmax] > self._t_oc
        r[self._i_i2] = r[self._i_tmax] = r[self._i_steps] = 0.0
        if self.forced_error is not None:
            self.set_error(self.forced_error)
        elif self.temperature_C > self._t_max_C:
            self.set_error(self.code("overtemp"))
        elif over_current:
            self.set_error(self.code("overcurrent"))
        return []

    def code(self, name: str) -> int:
        raise NotImplementedError

    def set_error(self, code: int) -> None:
        raise NotImplementedError

    @property
    def enabled(self) -> bool:
        raise NotImplementedError

    def owns(self, arbitration_id: int) -> bool:
        raise NotImplementedError

    def receive(self, arbitration_id: int, data: bytes, is_remote: bool, t_s: float) -> list[Reply]:
        """One frame addressed to this device; the frames it answers with (now)."""
        raise NotImplementedError


class MitDevice(Device):
    """An MIT Mini Cheetah protocol driver (bgkatz, T-Motor / CubeMars AK, Damiao).

    Starts in rest mode (disabled). Replies to every well-formed frame (8 bytes) at its id,
    special frames included, with its state at that instant, to the master id. Commands are
    stored in any mode and applied in motor mode only. ``command_timeout_s`` > 0: no frame for
    that long zeroes kp, kd and t_ff (the motor goes limp, it does not brake).
    """

    protocol = "mit"

    @staticmethod
    def arbitration_ids(spec: MotorSpec) -> tuple[int, ...]:
        """The ids it receives: commands and special frames on the motor's own id."""
        return (int(spec.motor_id),)
    kp, kd, p_des, v_des, t_ff = Slot("kp"), Slot("kd"), Slot("p_des"), Slot("v_des"), Slot("t_ff")

    def __init__(self, spec: MotorSpec, actuator: "Actuator", em: "Emulator", index: int,
                 physics_dt_s: float, row: np.ndarray | None = None,
                 fields: dict[str, int] | None = None, drive: "Drive | None" = None) -> None:
        super().__init__(spec, actuator, em, index, physics_dt_s, row, fields, drive)
        self.ranges, self.dlc, self.layout = mit.spec_options(spec)   # ValueError naming the key
        self._damiao = self.layout is ReplyLayout.DAMIAO   # its clear-error frame, its reply
        self.motor_id = int(spec.motor_id)
        self.master_id = int(spec.master_id)
        self.motor_mode = False
        self.error = 0
        self.timed_out = False
        self._i_cmd = tuple(self._f[n] for n in ("p_des", "v_des", "kp", "kd", "t_ff"))

    def owns(self, arbitration_id: int) -> bool:
        return arbitration_id == self.motor_id

    @property
    def enabled(self) -> bool:
        return self.motor_mode

    def code(self, name: str) -> int:
        return (DAMIAO_CODES if self._damiao else MIT_CODES)[name]

    def set_error(self, code: int) -> None:
        self.error = int(code)
        self.sync_mode()

    def sync_mode(self) -> None:
        # t = kp (p_des - p) + kd (v_des - v) + t_ff in motor mode without error, else none
        self._r[self._i_mode] = self.MODE_MIT if self.motor_mode and not self.error else self.MODE_OFF

    def tick(self, t_s: float, dt_s: float) -> list[Reply]:
        out = Device.tick(self, t_s, dt_s)   # not super(): a cpdef (motor.pxd) has no __class__ cell
        if (self.timeout_s > 0.0 and not self.timed_out
                and t_s - self.last_frame_t_s > self.timeout_s):
            self.kp = self.kd = self.t_ff = 0.0
            self.timed_out = True
        return out

    def receive(self, arbitration_id: int, data: bytes, is_remote: bool, t_s: float) -> list[Reply]:
        if is_remote:
            return []
        try:
            cmd = unpack_command(data, self.ranges, arbitration_id, clear_error=self._damiao)
        except FrameError:
            self.malformed += 1
            return []
        self._heard(t_s)
        if cmd.__class__ is tuple:          # a command (the per-tick frame): kept, see store()
            self.store(*cmd)
        elif cmd is Special.ENTER_MOTOR_MODE:
            if self.error and self.forced_error is None and self.temperature_C <= self._t_max_C:
                self.error = 0
            self.motor_mode = True
        elif cmd is Special.EXIT_MOTOR_MODE:
            self.motor_mode = False
            self.t_em_Nm = 0.0
        elif cmd is Special.SET_ZERO:
            self.p_zero_rad += self.encoder()[0] if self.stuck is None else 0.0
        elif cmd is Special.CLEAR_ERROR:     # Damiao only (see unpack_command)
            if self.forced_error is None:
                self.error = 0
        if not self.motor_mode or self.error:
            self._r[self._i_t_em] = 0.0
        self.sync_mode()
        return [self.reply()]

    def _heard(self, t_s: float) -> None:
        """A well-formed frame arrived at ``t_s``: counted, and it feeds the timeout."""
        self.frames += 1
        self.last_frame_t_s = t_s
        self.timed_out = False

    def command_in(self, t_s: float, p_des: float, v_des: float, kp: float, kd: float,
                   t_ff: float) -> None:
        """A command frame's decoded values arrived at ``t_s`` (``receive`` without the bytes)."""
        self._heard(t_s)
        self.store(p_des, v_des, kp, kd, t_ff)

    def store(self, p_des: float, v_des: float, kp: float, kd: float, t_ff: float) -> None:
        """A decoded command (motor side, as the frame carried it): kept in any mode, applied
        in motor mode only. The caller has counted the frame."""
        r, (i_p, i_v, i_kp, i_kd, i_t) = self._r, self._i_cmd
        r[i_p], r[i_v], r[i_kp], r[i_kd], r[i_t] = p_des, v_des, kp, kd, t_ff
        if not self.motor_mode or self.error:
            r[self._i_t_em] = 0.0

    def reading(self) -> tuple[float, float, float]:
        """What the driver reports now, before the wire's quantisation: (p, v, t), motor side."""
        p, v = self.encoder()
        return p, v, self.measured_torque()

    def reply(self) -> Reply:
        p, v, t = self.reading()
        temp = self.temperature_C
        if self._damiao:
            status = self.error if self.error else (1 if self.motor_mode else 0)
            return self.master_id, pack_reply(self.motor_id, p, v, t, temp, status, self.ranges,
                                              self.dlc, self.layout, temp)
        return self.master_id, pack_reply(self.motor_id, p, v, t, temp, self.error, self.ranges,
                                          self.dlc, self.layout)


class ODriveDevice(Device):
    """One ODrive axis speaking CANSimple (firmware 0.5.x behaviour), the messages of its
    firmware version (``spec.options["firmware"]``: ``drivers.protocols.odrive.FIRMWARE``) only.
    Like the firmware it reads the bytes a message needs and checks no DLC (a frame too short
    for them counts as malformed: the firmware would read stale bytes).

    Starts IDLE. Answers RTR requests (Get_Encoder_Estimates, Get_Iq, Get_Torques, Heartbeat)
    and sends the heartbeat and the encoder estimates cyclically; other frames get no reply, as
    on the real firmware. In CLOSED_LOOP_CONTROL it runs its cascaded loops on the input
    setpoints (gains ``odrive_*`` in [emulator], rev units as in the ODrive's own config).
    Estop: axis error ESTOP_REQUESTED, IDLE. Watchdog (``command_timeout_s`` > 0): no frame for
    that long in closed loop: WATCHDOG_TIMER_EXPIRED, IDLE.
    """

    protocol = "odrive"

    @staticmethod
    def arbitration_ids(spec: MotorSpec) -> tuple[int, ...]:
        """The ids it receives: every CANSimple message of its node (node_id << 5 | cmd_id)."""
        return tuple(odrive.arbitration_id(int(spec.motor_id), c) for c in range(32))
    input_pos_rev, vel_ff_rev_s = Slot("input_pos_rev"), Slot("vel_ff_rev_s")
    input_vel_rev_s, torque_ff_Nm = Slot("input_vel_rev_s"), Slot("torque_ff_Nm")
    input_torque_Nm = Slot("t_ff")          # TORQUE_CONTROL's input
    vel_integrator_Nm = Slot("vel_integrator")

    def __init__(self, spec: MotorSpec, actuator: "Actuator", em: "Emulator", index: int,
                 physics_dt_s: float, row: np.ndarray | None = None,
                 fields: dict[str, int] | None = None, drive: "Drive | None" = None) -> None:
        super().__init__(spec, actuator, em, index, physics_dt_s, row, fields, drive)
        self.node_id = int(spec.motor_id)
        # the firmware's messages: it answers and obeys those only (another id is not its)
        self.firmware = str((spec.options or {}).get("firmware", odrive.DEFAULT_FIRMWARE))
        self.messages = odrive.firmware_messages(self.firmware)
        self.axis_state = AxisState.IDLE
        self.axis_error = 0
        self.control_mode = ControlMode.POSITION_CONTROL
        self.input_mode = odrive.InputMode.PASSTHROUGH
        self._row[self._f["pos_gain"]] = float(em.odrive_pos_gain_rev_s_per_rev)
        self._row[self._f["vel_gain"]] = float(em.odrive_vel_gain_Nm_s_per_rev)
        self._row[self._f["vel_int_gain"]] = float(em.odrive_vel_integrator_gain_Nm_per_rev)
        self._hb_period = float(em.odrive_heartbeat_period_s)
        self._enc_period = float(em.odrive_encoder_period_s)
        self._next_hb = 0.0
        self._next_enc = 0.0

    def _id(self, cmd: int) -> int:
        return odrive.arbitration_id(self.node_id, cmd)

    def owns(self, arbitration_id: int) -> bool:
        return arbitration_id >> 5 == self.node_id

    @property
    def enabled(self) -> bool:
        return self.axis_state == AxisState.CLOSED_LOOP_CONTROL

    def code(self, name: str) -> int:
        return ODRIVE_CODES[name]

    def set_error(self, code: int) -> None:
        self.axis_error |= int(code)
        self.axis_state = AxisState.IDLE
        self.sync_mode()

    @property
    def error(self) -> int:
        return self.axis_error

    def sync_mode(self) -> None:
        # closed loop without error: torque input, or the cascaded (position ->) velocity loop
        # (vel_sp = pos_gain (input_pos - p) + vel_ff; t = vel_gain err + integrator + torque_ff)
        if self.axis_state != AxisState.CLOSED_LOOP_CONTROL or self.axis_error:
            self._mode = self.MODE_OFF
        elif self.control_mode == ControlMode.TORQUE_CONTROL:
            self._mode = self.MODE_TORQUE
        elif self.control_mode == ControlMode.POSITION_CONTROL:
            self._mode = self.MODE_POS
        else:
            self._mode = self.MODE_VEL

    def tick(self, t_s: float, dt_s: float) -> list[Reply]:
        out = super().tick(t_s, dt_s)
        if (self.timeout_s > 0.0 and self.axis_state == AxisState.CLOSED_LOOP_CONTROL
                and t_s - self.last_frame_t_s > self.timeout_s):
            self.set_error(ODRIVE_ERRORS["watchdog"])
        if self.axis_state != AxisState.CLOSED_LOOP_CONTROL:
            self.t_em_Nm = 0.0
        self.sync_mode()
        if self._hb_period > 0.0 and t_s >= self._next_hb - 1e-9:
            self._next_hb = t_s + self._hb_period
            out.append(self._heartbeat())
        if self._enc_period > 0.0 and t_s >= self._next_enc - 1e-9:
            self._next_enc = t_s + self._enc_period
            out.append(self._encoder_estimates())
        return out

    def _heartbeat(self) -> Reply:
        return self._id(CmdId.HEARTBEAT), odrive.encode_heartbeat(self.axis_error, self.axis_state)

    def _encoder_estimates(self) -> Reply:
        p, v = self.encoder()
        return self._id(CmdId.GET_ENCODER_ESTIMATES), odrive.encode_encoder_estimates(p / TWO_PI, v / TWO_PI)

    def receive(self, arbitration_id: int, data: bytes, is_remote: bool, t_s: float) -> list[Reply]:
        cmd = arbitration_id & 0x1F
        self.frames += 1
        self.last_frame_t_s = t_s   # the watchdog is fed by any frame to this node
        if cmd not in self.messages:  # not a message of this firmware (0x1C on 0.5.x: not emulated)
            return []
        try:
            if is_remote:
                if cmd == CmdId.GET_ENCODER_ESTIMATES:
                    return [self._encoder_estimates()]
                if cmd == CmdId.GET_TORQUES:
                    return [(arbitration_id, odrive.encode_torques(self.t_req_Nm, self.measured_torque()))]
                if cmd == CmdId.GET_IQ:
                    kt = self.kt_out_Nm_per_A
                    return [(arbitration_id, odrive.encode_iq(self.t_req_Nm / kt, self.measured_torque() / kt))]
                if cmd == CmdId.HEARTBEAT:
                    return [self._heartbeat()]
                return []
            if cmd == CmdId.SET_AXIS_STATE:
                state = odrive.decode_set_axis_state(data)
                if state == AxisState.CLOSED_LOOP_CONTROL:
                    if self.axis_error:
                        self.axis_error |= ODRIVE_ERRORS["invalid_state"]
                    else:
                        self.axis_state = AxisState.CLOSED_LOOP_CONTROL
                        self.input_pos_rev = self.encoder()[0] / TWO_PI
                        self.vel_integrator_Nm = 0.0
                elif state == AxisState.IDLE:
                    self.axis_state = AxisState.IDLE
                    self.t_em_Nm = 0.0
            elif cmd == CmdId.ESTOP:
                odrive.decode_estop(data)
                self.set_error(ODRIVE_ERRORS["estop"])
                self.t_em_Nm = 0.0
            elif cmd == CmdId.SET_CONTROLLER_MODE:
                m = odrive.decode_set_controller_mode(data)
                self.control_mode = ControlMode(m.control_mode)
                self.input_mode = m.input_mode
            elif cmd == CmdId.SET_INPUT_POS:
                ip = odrive.decode_set_input_pos(data)
                self.input_pos_rev, self.vel_ff_rev_s, self.torque_ff_Nm = ip
            elif cmd == CmdId.SET_INPUT_VEL:
                iv = odrive.decode_set_input_vel(data)
                self.input_vel_rev_s, self.torque_ff_Nm = iv
            elif cmd == CmdId.SET_INPUT_TORQUE:
                self.input_torque_Nm = odrive.decode_set_input_torque(data)
            elif cmd == CmdId.CLEAR_ERRORS:
                odrive.decode_clear_errors(data)
                if self.forced_error is None:
                    self.axis_error = 0
        except (FrameError, ValueError):
            self.malformed += 1
        self.sync_mode()
        return []


def make_device(spec: MotorSpec, actuator: "Actuator", em: "Emulator", index: int,
                physics_dt_s: float, row: np.ndarray | None = None,
                fields: dict[str, int] | None = None, drive: "Drive | None" = None) -> Device:
    """The device model for a joint's protocol, on its row of the motor table (``drive``: the
    motor as built, ``plant_model.drive``; None: the mirror's)."""
    from drivers.errors import ProtocolNotFound
    from sim_backend.devices import get_device

    try:
        cls = get_device(spec.protocol)
    except ProtocolNotFound as e:
        raise ValueError(f"joint {spec.joint!r}: the emulator has no model of protocol {spec.protocol!r} ({e})") from None
    return cls(spec, actuator, em, index, physics_dt_s, row, fields, drive)
