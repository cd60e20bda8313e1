"""A test peer that answers like motor drivers, on a real python-can bus.

It uses the SAME codecs' server side (``mit.decode_command`` /
``mit.encode_reply``, ``odrive.decode_*`` / ``odrive.encode_*``) and records
every frame it receives, so tests can assert what the host put on the bus.
Knobs: silent motors, delayed replies, malformed replies, error frames, a number of
commands a MIT motor leaves unanswered (``MitMotor.unanswered``, ``unanswered_rest``).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import can

from drivers.protocols import mit, odrive


@dataclass
class Recorded:
    t_s: float
    arbitration_id: int
    data: bytes
    is_remote: bool


@dataclass
class MitMotor:
    motor_id: int
    ranges: mit.MitRanges
    master_id: int = 0
    dlc: int = 8
    layout: str = "ak"
    p_rad: float = 0.0
    v_rad_s: float = 0.0
    t_Nm: float = 0.0
    temperature_C: float = 30.0
    error: int = 0
    motor_mode: bool = False
    zero_delay_s: float = 0.0
    unanswered: int = 0     # the next commands in motor mode it obeys but does not answer
    unanswered_rest: int = 0   # ... and in rest mode (the queries before enable)
    last_command: mit.MitCommand | None = None
    commands_in_motor_mode: list = field(default_factory=list)


@dataclass
class ODriveAxis:
    node_id: int
    pos_rev: float = 0.0
    vel_rev_s: float = 0.0
    torque_Nm: float = 0.0
    iq_A: float = 0.0
    axis_error: int = 0
    axis_state: int = odrive.AxisState.IDLE
    control_mode: int | None = None
    inputs: list = field(default_factory=list)


class MotorPeer(threading.Thread):
    """Motor drivers on ``channel`` (interface ``virtual`` unless told)."""

    def __init__(self, channel: str, interface: str = "virtual", record_path=None,
                 **bus_kwargs) -> None:
        super().__init__(daemon=True, name=f"peer-{channel}")
        self.bus = can.Bus(interface=interface, channel=channel, **bus_kwargs)
        self.mit: dict[int, MitMotor] = {}
        self.odrive: dict[int, ODriveAxis] = {}
        self.received: list[Recorded] = []
        self.silent: set[int] = set()         # motor / node ids that never reply
        self.delay_s: dict[int, float] = {}   # per id reply delay
        self.malformed: set[int] = set()      # ids whose replies are cut to 3 bytes
        self._record = open(record_path, "a", buffering=1) if record_path else None
        self._halt = threading.Event()
        self._lock = threading.Lock()
        self.replies_sent = 0

    # -- setup ---------------------------------------------------------------
    def add_mit(self, motor_id: int, ranges: mit.MitRanges, **kw) -> MitMotor:
        m = self.mit[motor_id] = MitMotor(motor_id, ranges, **kw)
        return m

    def add_odrive(self, node_id: int, **kw) -> ODriveAxis:
        a = self.odrive[node_id] = ODriveAxis(node_id, **kw)
        return a

    def frames_to(self, arbitration_id: int) -> list[Recorded]:
        with self._lock:
            return [r for r in self.received if r.arbitration_id == arbitration_id]

    def send_error_frame(self, error_class: int = 0x040, data: bytes = bytes(8)) -> None:
        self.bus.send(can.Message(arbitration_id=error_class, is_error_frame=True,
                                  is_extended_id=False, data=data))

    def send_raw(self, arbitration_id: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=arbitration_id, data=data,
                                  is_extended_id=False))

    # -- thread ----------------------------------------------------------------
    def stop(self, timeout: float = 2.0) -> None:
        self._halt.set()
        if self.ident is not None:
            self.join(timeout)
        try:
            self.bus.shutdown()
        finally:
            if self._record:
                self._record.close()

    def run(self) -> None:
        while True:
            try:
                msg = self.bus.recv(0.005)
            except can.CanError:  # e.g. the link was taken down under us
                if self._halt.is_set():
                    return
                time.sleep(0.005)
                continue
            if msg is None:
                if self._halt.is_set():
                    return
                continue
            rec = Recorded(time.monotonic(), msg.arbitration_id, bytes(msg.data),
                           msg.is_remote_frame)
            with self._lock:
                self.received.append(rec)
            if self._record:
                self._record.write(f"{msg.arbitration_id:03X} {'R' if msg.is_remote_frame else 'D'}"
                                   f" {bytes(msg.data).hex()}\n")
            self.handle(msg)

    def _reply(self, key: int, aid: int, data: bytes) -> None:
        if key in self.silent:
            return
        if key in self.malformed:
            data = data[:3]
        d = self.delay_s.get(key, 0.0)
        if d:
            threading.Timer(d, self._send, (aid, data)).start()
        else:
            self._send(aid, data)

    def _send(self, aid: int, data: bytes) -> None:
        try:
            self.bus.send(can.Message(arbitration_id=aid, data=data, is_extended_id=False))
            self.replies_sent += 1
        except can.CanError:
            pass

    def handle(self, msg: can.Message) -> None:
        aid = msg.arbitration_id
        m = self.mit.get(aid)
        if m is not None and not msg.is_remote_frame:
            self._handle_mit(m, bytes(msg.data))
            return
        node, cmd = aid >> 5, aid & 0x1F
        a = self.odrive.get(node)
        if a is not None:
            self._handle_odrive(a, cmd, msg)

    def _mit_reply(self, m: MitMotor) -> None:
        r = mit.MitReply(m.motor_id, m.p_rad, m.v_rad_s, m.t_Nm, m.temperature_C, m.error,
                         m.temperature_C)
        self._reply(m.motor_id, m.master_id, mit.encode_reply(r, m.ranges, m.dlc, m.layout))

    def _handle_mit(self, m: MitMotor, data: bytes) -> None:
        try:
            c = mit.decode_command(data, m.ranges)
        except Exception:
            return
        if c is mit.Special.ENTER_MOTOR_MODE:
            m.motor_mode = True
        elif c is mit.Special.EXIT_MOTOR_MODE:
            m.motor_mode = False
        elif c is mit.Special.SET_ZERO:
            if m.zero_delay_s:
                time.sleep(m.zero_delay_s)  # busy driver: nothing answered meanwhile
            m.p_rad = 0.0
        else:
            m.last_command = c
            if m.motor_mode:
                m.commands_in_motor_mode.append(c)
                # a crude driver law with a stiff plant: torque only
                m.t_Nm = max(m.ranges.t_min_Nm, min(m.ranges.t_max_Nm,
                             c.kp * (c.p_des_rad - m.p_rad) + c.kd * (c.v_des_rad_s - m.v_rad_s)
                             + c.t_ff_Nm))
                if m.unanswered > 0:
                    m.unanswered -= 1
                    return
            elif m.unanswered_rest > 0:
                m.unanswered_rest -= 1
                return
        self._mit_reply(m)

    def _handle_odrive(self, a: ODriveAxis, cmd: int, msg: can.Message) -> None:
        n = a.node_id
        C = odrive.CmdId
        if msg.is_remote_frame:
            if cmd == C.GET_ENCODER_ESTIMATES:
                self._reply(n, odrive.arbitration_id(n, cmd),
                            odrive.encode_encoder_estimates(a.pos_rev, a.vel_rev_s))
            elif cmd == C.GET_TORQUES:
                self._reply(n, odrive.arbitration_id(n, cmd),
                            odrive.encode_torques(a.torque_Nm, a.torque_Nm))
            elif cmd == C.GET_IQ:
                self._reply(n, odrive.arbitration_id(n, cmd), odrive.encode_iq(a.iq_A, a.iq_A))
            return
        data = bytes(msg.data)
        if cmd == C.SET_AXIS_STATE:
            a.axis_state = odrive.decode_set_axis_state(data)
            self._send(odrive.arbitration_id(n, C.HEARTBEAT),
                       odrive.encode_heartbeat(a.axis_error, a.axis_state))
        elif cmd == C.SET_CONTROLLER_MODE:
            a.control_mode = odrive.decode_set_controller_mode(data).control_mode
        elif cmd == C.SET_INPUT_POS:
            a.inputs.append(("pos", odrive.decode_set_input_pos(data)))
        elif cmd == C.SET_INPUT_VEL:
            a.inputs.append(("vel", odrive.decode_set_input_vel(data)))
        elif cmd == C.SET_INPUT_TORQUE:
            t = odrive.decode_set_input_torque(data)
            a.inputs.append(("torque", t))
            a.torque_Nm = t
