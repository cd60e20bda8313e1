"""The protocol adapter interface: one motor's frames <-> motor-side values.

A codec module (``mit``, ``odrive``) holds pure pack/unpack functions for one
wire protocol and, at its end, one adapter class deriving from ``Protocol``.
The bus (``drivers.bus.MotorBus``) only ever talks to adapters; it never looks
inside a payload.  This module, like the codecs, imports nothing from ``can``
and does no I/O.  Everything here is MOTOR side (before the gearbox): the
joint<->motor conversion lives in ``drivers.motor`` and nowhere else.

Public API::

    Frame(arbitration_id, data=b"", is_remote=False, dlc=None, fd=False)   NamedTuple
        one CAN frame to send: an 11-bit (standard) id, or an extended 29-bit
        frame when the id is above 0x7FF (moteus); dlc only matters for remote
        frames (data empty); fd: a CAN-FD frame (bit-rate switch on), up to 64
        bytes.
    MotorReading(p_rad, v_rad_s, t_Nm, temperature_C=None, error=None,
                 fault=False)                                    NamedTuple
        one motor's state from its reply frame(s), motor side.  ``error`` is
        the raw error/status code, ``fault`` whether that code is a fault.
    NO_CLAMP = frozenset()                  what command_frames returns when
                                            nothing was clamped
    class Protocol(ABC)                     one instance per motor
        name: str                           registry name ("mit", "odrive")
        demux_mask: int | None              see "routing" below
        __init__(spec)                      spec: drivers.motor.MotorSpec
        reply_ids() -> tuple[int, ...]      arbitration ids it replies on
        demux_key() -> int | None           data[0] & demux_mask of its replies
        reply_filters() -> list[dict]       python-can filters, one per reply id
        command_frames(p_des_rad, v_des_rad_s, kp, kd, t_ff_Nm)
            -> (list[Frame], frozenset[str])   frames + names of clamped fields
        enable_frames() / disable_frames() / zero_frames() / query_frames()
        hold_frames(reading)                first command after enable: hold
                                            the measured position, zero gains
        damping_frames(kd)                  kp = 0, kd, t_ff = 0
        begin_exchange()                    called before frames go out; resets
                                            per-exchange reply bookkeeping
        parse(arbitration_id, data) -> MotorReading | None
            None: frame accepted but no complete reading yet (e.g. an ODrive
            heartbeat); raises drivers.errors.FrameError when malformed.
        error_name(code) -> str
        confirms(kind, arbitration_id, reading) -> bool
            the safe stop: does this frame from the motor, received after our
            "damping" / "disable" frames went out, confirm them?  reading is
            what parse returned for it (None: no complete reading)

The plug-in's class side (classmethods and class attributes: asked with no motor, by
config, diagnostics, the CLI; docs/design.md, "A protocol is a plug-in")::

        actuator_keys: {key: (type, default)}   the catalogue keys of this protocol beside
                                            hil.config.Actuator's common ones (REQUIRED: no
                                            default); validated strictly, errors name the key
        check_actuator(entry)               checks across keys; raise ValueError("key: why")
        spec_fields(entry) -> dict          the MotorSpec keywords an actuator gives
                                            (default: options = its own keys)
        command_torque_max_Nm(entry)        largest |t_ff| a command frame carries, motor
                                            side (None: no range on the wire)
        reply_data_length(spec) -> int      bytes of data in one reply frame of this motor
                                            (wire-time estimates; default 8; MIT: its
                                            reply_dlc option)
        scan_frames(motor_id)               frames that make a motor of this id answer
                                            without moving or enabling it ([]: listen only)
        scan_reply(arbitration_id, data, asked, specs, reply_ids) -> motor_id | None
                                            which motor a frame heard in a scan is from
        scan_decode(arbitration_id, data, spec, entry) -> dict
                                            what a scan shows of it (motor side): p_rad,
                                            v_rad_s, t_Nm, temperature_C, error, error_text,
                                            state, raw, notes (any subset)
        describe_frame(arbitration_id, data, is_remote, specs, forced, entry) -> dict | None
                                            a captured frame of this protocol, decoded: its
                                            direction, kind, motor_id, spec, values, motor
                                            (motor-side values by standard name), error;
                                            None: not one of this protocol's frames
        fd: bool                            its frames are CAN-FD (buses open with fd=True)
        per_frame_gains: bool               False: kp / kd only choose the drive's mode, its
                                            own gains apply (ODrive)
        mode_by_heartbeat: bool             the drive's mode comes in a cyclic message of its
                                            own, not in the replies (ODrive's heartbeat)
        command_ids(motor_id) -> frozenset  the ids a controller commands a motor on (a frame
                                            on one means someone drives it)
    and on the adapter: is_fault(code) -> bool, whether a reply's error code is a fault.

Routing: the bus maps a reply's arbitration id to the motor.  When several
motors reply on the same id (MIT: every motor answers to the master id and
puts its own id in data[0]), the adapter sets ``demux_mask`` and the bus
routes on ``(arbitration_id, data[0] & demux_mask)``.

Command values are floats, not a dataclass, because ``command_frames`` runs
once per motor per control tick; ``drivers.protocols.mit.MitCommand`` is the
plain-data form of the same five values.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar, Mapping, NamedTuple

NO_CLAMP: frozenset[str] = frozenset()
# A NamedTuple built from its full tuple of fields, without the Python frame of its generated
# __new__ (the same object, in half the time): the per-tick Frame, MotorReading, JointState and
# RawFrame (tests/drivers/test_tick_tuples.py checks each is whole).
tuple_new = tuple.__new__
REQUIRED: Any = ...          # an actuator key with no default (``actuator_keys``)


class Frame(NamedTuple):
    """One frame to send: a standard id, extended when above 0x7FF; CAN-FD when ``fd``."""

    arbitration_id: int
    data: bytes = b""
    is_remote: bool = False
    dlc: int | None = None
    fd: bool = False


class MotorReading(NamedTuple):
    """One motor's measured state, motor side, as decoded from its replies."""

    p_rad: float
    v_rad_s: float
    t_Nm: float
    temperature_C: float | None = None
    error: int | None = None
    fault: bool = False


class Protocol(ABC):
    """Adapter between one motor's wire protocol and motor-side values; its class side is the
    rest of the protocol's plug-in (see the module doc)."""

    name: ClassVar[str] = "?"
    demux_mask: ClassVar[int | None] = None

    # -- the plug-in's config side (hil.config asks; no motor needed) ---------------------------
    actuator_keys: ClassVar[Mapping[str, tuple[Any, Any]]] = {}

    @classmethod
    def check_actuator(cls, entry: Mapping[str, Any]) -> None:
        """Checks across a validated catalogue entry's keys; raise ValueError("key: why")."""

    @classmethod
    def spec_fields(cls, entry: Mapping[str, Any]) -> dict[str, Any]:
        """``drivers.motor.MotorSpec`` keywords of an actuator (its validated catalogue entry)."""
        return {"options": {k: entry[k] for k in cls.actuator_keys}}

    @classmethod
    def command_torque_max_Nm(cls, entry: Mapping[str, Any]) -> float | None:
        """The largest |t_ff| a command frame carries, motor side (None: no range on the wire,
        the actuator's peak torque is the limit)."""
        return None

    @classmethod
    def reply_data_length(cls, spec: Any) -> int:
        """Bytes of data in one reply frame of motor ``spec`` (its MotorSpec), for wire-time and
        bus-load estimates (``hil latency``, the closed-loop benchmark). Default: 8, a full
        classic CAN frame; a protocol whose replies are shorter or longer says so (MIT: 6 or
        8; moteus: its query's reply, a CAN FD length). The estimates take the frame's length
        from ``drivers.canbits`` (CAN FD when the protocol's ``fd``)."""
        return 8

    # -- the plug-in's diagnostics side (hil.diag asks) -------------------------------------------
    fd: ClassVar[bool] = False          # CAN-FD frames: MotorBus and hil scan open the bus with fd=True
    per_frame_gains: ClassVar[bool] = True
    mode_by_heartbeat: ClassVar[bool] = False

    @classmethod
    def scan_frames(cls, motor_id: int) -> list[Frame]:
        """Frames that make a motor of ``motor_id`` answer without moving or enabling it ([]: it
        announces itself, a scan listens)."""
        return []

    @classmethod
    def scan_reply(cls, arbitration_id: int, data: bytes, asked: int | None, specs: Any,
                   reply_ids: Any = None) -> int | None:
        """The motor id a frame heard during a scan comes from, or None when it is not a reply
        of this protocol. ``asked``: the id just probed (None while listening); ``specs``: the
        joint map's MotorSpecs of this protocol on the bus; ``reply_ids``: the ids replies come
        on when the user named them (``hil scan --master-id``), else None."""
        return None

    @classmethod
    def scan_decode(cls, arbitration_id: int, data: bytes, spec: Any, entry: Mapping[str, Any] | None
                    ) -> dict[str, Any]:
        """What a scan shows of one frame of motor ``spec`` (its MotorSpec, None when the joint
        map does not have it; ``entry``: the catalogue entry ``hil scan --actuator`` named, to
        decode such a motor): any of p_rad, v_rad_s, t_Nm (motor side), temperature_C, error,
        error_text, state, raw (True: values could not be decoded), notes (list of str)."""
        return {"raw": True}

    @classmethod
    def describe_frame(cls, arbitration_id: int, data: bytes, is_remote: bool, specs: Any,
                       forced: bool = False, entry: Mapping[str, Any] | None = None
                       ) -> dict[str, Any] | None:
        """A captured frame decoded (``hil decode``): {"direction": "to motor" / "from motor",
        "kind": "command" / "reply" / ..., "motor_id", "spec": the MotorSpec of ``specs`` (the
        joint map's of this protocol) it belongs to or None, "values": what it says, as the
        protocol names it, "motor": the motor-side values by these names, for the joint-side
        view: p_des_rad v_des_rad_s kp kd t_ff_Nm (commands), p_rad v_rad_s t_Nm (replies),
        "error": why it could not be decoded}. None: not one of this protocol's frames.
        ``forced``: every id speaks this protocol (``--protocol``), also those not in
        ``specs``; ``entry``: the ``--actuator`` catalogue entry for those."""
        return None

    def __init__(self, spec: Any) -> None:
        self.spec = spec

    # -- routing -------------------------------------------------------------
    @abstractmethod
    def reply_ids(self) -> tuple[int, ...]:
        """Arbitration ids this motor's replies arrive on."""

    def demux_key(self) -> int | None:
        """``data[0] & demux_mask`` of this motor's replies (None: not used)."""
        return None

    def reply_filters(self) -> list[dict[str, Any]]:
        """python-can receive filters, one exact-id filter per reply id."""
        return [{"can_id": i, "can_mask": 0x7FF, "extended": False}
                for i in self.reply_ids()]

    # -- frames to send ------------------------------------------------------
    @abstractmethod
    def command_frames(self, p_des_rad: float, v_des_rad_s: float, kp: float,
                       kd: float, t_ff_Nm: float
                       ) -> tuple[list[Frame], frozenset[str]]:
        """Frames for one motor-side command; raises EncodeError on NaN/inf."""

    @abstractmethod
    def enable_frames(self) -> list[Frame]:
        """Enter the closed-loop / motor mode."""

    @abstractmethod
    def disable_frames(self) -> list[Frame]:
        """Leave motor mode: the motor goes limp."""

    @abstractmethod
    def zero_frames(self) -> list[Frame]:
        """Set the current position as the motor's zero (may be unsupported)."""

    @abstractmethod
    def query_frames(self) -> list[Frame]:
        """Frames that make the motor reply without applying torque."""

    def hold_frames(self, reading: MotorReading | None) -> list[Frame]:
        """The first command after enable: measured position, zero gains."""
        p = reading.p_rad if reading is not None else 0.0
        return self.command_frames(p, 0.0, 0.0, 0.0, 0.0)[0]

    def damping_frames(self, kd: float) -> list[Frame]:
        """Damping mode: kp = 0, kd (motor side), t_ff = 0, v_des = 0."""
        return self.command_frames(0.0, 0.0, 0.0, kd, 0.0)[0]

    # -- replies -------------------------------------------------------------
    def begin_exchange(self) -> None:
        """Reset per-exchange reply bookkeeping (default: nothing to reset)."""

    @abstractmethod
    def parse(self, arbitration_id: int, data: bytes | bytearray
              ) -> MotorReading | None:
        """Decode one reply frame routed to this motor."""

    def error_name(self, code: int | None) -> str:
        return "none" if not code else f"error {code}"

    def is_fault(self, code: int | None) -> bool:
        """Whether a reply's error code is a fault (default: any non-zero code)."""
        return bool(code)

    @classmethod
    def command_ids(cls, motor_id: int) -> frozenset[int]:
        """The arbitration ids a controller commands motor ``motor_id`` on (a frame on one means
        someone drives it). Default: the motor's own id."""
        return frozenset((int(motor_id),))

    def confirms(self, kind: str, arbitration_id: int, reading: MotorReading | None) -> bool:
        """Whether this frame (received after our ``kind`` frames went out: "damping" or
        "disable") acknowledges them.  Default: any complete reading, for drivers that answer
        every frame they receive."""
        return reading is not None

    def driver_mode(self, reading: "MotorReading | None") -> str | None:
        """The driver's own mode as its replies tell it ("enabled", "idle", ...), or None
        when the protocol's replies do not say (an AK reply carries no mode)."""
        return None
