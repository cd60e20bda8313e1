"""The motor bus: many motors on one or several python-can buses.

Host side.  Joint-side values in (``JointCommand``), joint-side values out
(``JointState``); the conversion happens in ``drivers.motor.JointMap``, the
wire format in the protocol adapters (``drivers.protocols``).  Not
thread-safe: one thread owns a MotorBus.

Usage::

    from drivers.bus import MotorBus
    with MotorBus(specs, interface="socketcan") as bus:   # one bus per channel
        bus.enable()                       # no initial kick
        while running:
            states = bus.cycle(commands)   # send all, collect until deadline
    # leaving the block, however it happens: damping, then disable, every motor

Public API::

    class MotorBus(specs, interface="socketcan", *, bitrate=None,
                   receive_own_messages=False, safety=SafetyConfig(),
                   reply_timeout_s=0.005, kernel_filters="auto",
                   bus_factory=can.Bus, handle_signals=True, **bus_kwargs)
        specs                    Sequence[MotorSpec]; states/commands follow
                                 this order
        joints -> tuple[str, ...]
        cycle(commands, timeout_s=None) -> list[JointState]
            commands: one JointCommand per motor (None allowed for a joint
            that is not enabled).  Limits are checked for every command first
            (EncodeError on NaN/inf: nothing is sent); then every motor's
            frames go out, bus by bus; then replies are collected until each
            motor replied or ``timeout_s`` (default reply_timeout_s) passed.
            Enabled joints get their command, damped joints damping, disabled
            joints a query (a reply without torque).  Faults are raised after
            the states are stored in ``last_states``.
        send(commands, timeout_s=None); collect() -> list[JointState]
            cycle() in two halves, for a loop that sends its command as soon
            as it has computed it and reads the replies at its next tick (they
            arrive while it sleeps): what send() sent, collect() gathers,
            waiting at most until ``timeout_s`` after the send; replies that
            came before are read at once.  cycle() is send() then collect().
        enable(joints=None) -> list[JointState]
                                 query (zero gains: clears the firmware's
                                 stored command), refuse if outside the soft
                                 limits (SoftLimitFault) or silent
                                 (WatchdogFault), enter motor mode, then hold
                                 the measured position with zero gains (the
                                 query and the hold: up to
                                 safety.enable_retries tries each while a
                                 reply is missing, every try to every motor).
        disable(joints=None), damp(joints=None) -> list[JointState]
        set_zero(joint) -> JointState   joint must not be enabled; sends the
                                 zero frame, waits safety.zero_settle_s,
                                 re-reads and checks the motor reads ~0
        query() -> list[JointState]     one exchange without new commands
        modes -> dict[str, str]  "disabled" | "enabled" | "damping"
        stats -> dict[str, MotorStats]  live counters per joint (plain ints)
        bus_stats -> dict[str, BusStats] live counters per channel
        last_states -> list[JointState]
        faults -> list[SafetyFault]     every fault raised so far
        close()                  the safe stop, then shut the buses (below).
                                 Never raises; safe to call twice.  Errors
                                 seen while stopping: ``close_errors``.
        stop_report -> StopReport | None   what the safe stop reached (None
                                 before close)
        __enter__/__exit__       context manager; with handle_signals (main
                                 thread only) SIGTERM raises Terminated and
                                 SIGINT KeyboardInterrupt inside the block.
    @dataclass StopReport: sent (False: this bus never enabled or damped a
        motor, so it sent nothing), hold_s, held_s, cut_short_by (the signal
        that ended the hold early, or None), joints: dict[str, JointStop];
        not_acknowledged -> list[str], ok -> bool, message() -> str | None,
        as_dict() -> dict (JSON)
    @dataclass JointStop: joint, channel, motor_id, damped_ack, disabled_ack,
        damping_sent, disable_sent, send_errors
    @dataclass MotorStats: replies, missing, consecutive_missing, late,
        malformed, clamped: dict[field, count], last_frame_error
        (clamped fields: joint limits "q_d", "qdot_d", "kp", "kd", "tau_ff";
        wire ranges "wire.<field>", e.g. "wire.t_ff")
    @dataclass BusStats: channel, unknown_id, error_frames, send_errors,
        recv_errors, unrouted_malformed, passive_states, last_error
        (passive_states: error frames saying error-passive, and cycles in which
        the interface reports BusState.PASSIVE where python-can gives one)
    describe_error_frame(msg) -> str
    add_bus_arguments(parser, default_interface="socketcan")
        -i/--interface, -c/--channel [NAME=]CHANNEL (repeatable), -b/--bitrate
    channel_map(values, config_channels) -> dict[str, str]

Receive filters: ``kernel_filters="auto"`` installs one exact filter per reply
id with ``bus.set_filters`` on socketcan, where the kernel applies them (error
frames still pass: socketcan delivers them through its separate error mask,
which we verify is enabled).  Other interfaces apply python-can filters in
Python, which costs as much as our own routing dict, so "auto" leaves them
unfiltered and our routing counts the strangers (``BusStats.unknown_id``).
``True`` / ``False`` force filters on / off.

Timing semantics: a reply that arrives before the collection of its own
cycle ends is fresh; one found when the next cycle starts (drained before
sending) is counted ``late`` and still updates the state (not fresh).  A
motor without a reply in a cycle counts ``missing``; ``watchdog_cycles``
consecutive misses raise WatchdogFault once.

Error frames: bus-off (class CAN_ERR_BUSOFF) is always a BusFault naming the
channel; with ``safety.error_frames_fatal`` (the default) any error frame is.
SocketCAN reports the controller's state only this way (python-can's
``bus.state`` is not implemented there).

The safe stop (``close()``, every way out of the ``with`` block), once this
bus has enabled or damped any motor (a bus that only read sends nothing):

1. damping (kp = 0, kd = damping_kd, t_ff = 0) to every motor at once, re-sent
   every ``safety.damp_resend_s`` for ``safety.damp_hold_s`` while the replies
   are collected; a send that fails is counted for that motor and retried
   (the other motors keep getting theirs);
2. disable to every motor, re-sent (up to ``safety.stop_attempts`` times) to a
   motor that has not confirmed it, for at most ``safety.stop_ack_timeout_s``.

A motor has acknowledged damping / disable when a frame from it received
after ours says so (``Protocol.confirms``: MIT drivers answer every frame;
ODrive's heartbeat tells its axis state).  A further SIGINT / SIGTERM during
the hold ends it early and goes straight to the disable; the signal is
delivered again once the stop is done.
"""

from __future__ import annotations

import atexit
import logging
import math
import signal
import time
import weakref
from dataclasses import asdict, dataclass, field
from enum import Enum
from typing import Any, Callable, Iterable, Sequence

import can

from drivers.errors import (BusFault, DriverError, MotorErrorFault, OverspeedFault, SafetyFault,
                            SoftLimitFault, WatchdogFault)
from drivers.motor import JointCommand, JointMap, JointState, MotorSpec
from drivers.protocols import get_protocol
from drivers.protocols.base import Frame, MotorReading, tuple_new
from drivers.rawio import FrameIO, frame_io, to_message
from drivers.safety import SafetyConfig, clamp_command, shutdown_signals, signals_deferred

log = logging.getLogger(__name__)
_monotonic = time.monotonic
EXTENDED_KEY = 1 << 31   # routes: an extended reply id is keyed as id | EXTENDED_KEY (11-bit ids as they are)
_NAN = math.nan
_STOP_RETRY_S = 0.001   # the safe stop: a failed send is tried again this soon
_STOP_WAIT_S = 0.005    # ... and checks for a further signal at least this often


class Mode(str, Enum):
    DISABLED = "disabled"
    ENABLED = "enabled"
    DAMPING = "damping"


# The per-tick path's modes and bus states: an Enum member read off its class costs about 70 ns.
_ENABLED, _DAMPING = Mode.ENABLED, Mode.DAMPING
_BUS_ERROR, _BUS_PASSIVE = can.BusState.ERROR, can.BusState.PASSIVE


@dataclass(slots=True)
class MotorStats:
    replies: int = 0
    missing: int = 0
    consecutive_missing: int = 0
    late: int = 0
    malformed: int = 0
    clamped: dict[str, int] = field(default_factory=dict)
    last_frame_error: str | None = None


@dataclass(slots=True)
class BusStats:
    channel: str
    unknown_id: int = 0
    error_frames: int = 0
    send_errors: int = 0
    recv_errors: int = 0
    unrouted_malformed: int = 0
    passive_states: int = 0
    last_error: str | None = None


@dataclass(slots=True)
class JointStop:
    """One motor's safe stop: what was sent, what its replies confirmed."""

    joint: str
    channel: str
    motor_id: int
    damped_ack: bool = False
    disabled_ack: bool = False
    damping_sent: int = 0      # times its damping frames went out
    disable_sent: int = 0
    send_errors: int = 0

    @property
    def acknowledged(self) -> bool:
        return self.damped_ack and self.disabled_ack

    def describe(self) -> str:
        missing = [k for k, ok in (("damping", self.damped_ack), ("disable", self.disabled_ack))
                   if not ok]
        errors = f", {self.send_errors} sends failed" if self.send_errors else ""
        return (f"{self.joint} (ID {self.motor_id} on {self.channel}): no "
                f"{' or '.join(missing)} acknowledged{errors}")


@dataclass
class StopReport:
    """What ``MotorBus.close`` reached.  ``held_s``: from the first damping frame to the first
    disable frame."""

    sent: bool
    hold_s: float
    joints: dict[str, JointStop]
    held_s: float = 0.0
    cut_short_by: str | None = None

    @property
    def not_acknowledged(self) -> list[str]:
        if not self.sent:
            return []
        return [j for j, s in self.joints.items() if not s.acknowledged]

    @property
    def ok(self) -> bool:
        return not self.not_acknowledged

    def message(self) -> str | None:
        """One line naming every motor that did not acknowledge (None: all did)."""
        bad = [self.joints[j].describe() for j in self.not_acknowledged]
        return "; ".join(bad) if bad else None

    def as_dict(self) -> dict:
        return {"sent": self.sent, "hold_s": self.hold_s, "held_s": self.held_s,
                "cut_short_by": self.cut_short_by,
                "joints": {j: asdict(s) for j, s in self.joints.items()},
                "not_acknowledged": self.not_acknowledged, "message": self.message()}


class _Motor:
    __slots__ = ("index", "spec", "joint", "adapter", "jmap", "limits", "stats", "mode",
                 "reading", "t_reply", "awaiting", "fresh", "grace", "out", "last_frames",
                 "kd_damp", "bus", "ack", "stop", "next_send", "sends_left")

    def __init__(self, index: int, spec: MotorSpec) -> None:
        self.index = index
        self.spec = spec
        self.joint = spec.joint
        self.adapter = get_protocol(spec.protocol)(spec)
        self.jmap = JointMap(spec)
        self.limits = spec.limits
        self.stats = MotorStats()
        self.mode = Mode.DISABLED
        self.reading: MotorReading | None = None
        self.t_reply = -math.inf
        self.awaiting = False
        self.fresh = False
        self.grace = 0          # replies expected outside an exchange
        self.out: list[Frame] = []
        self.last_frames: list[Frame] | None = None
        kd = min(spec.damping_kd_Nm_s_per_rad, spec.limits.kd_max_Nm_s_per_rad)
        self.kd_damp = self.jmap.kd_to_motor(kd)
        self.bus: _Bus | None = None
        # the safe stop: the kind of frame awaiting its confirmation, the motor's report, when
        # its frames go out next and how many disable sends it has left
        self.ack: str | None = None
        self.stop = JointStop(spec.joint, spec.channel, int(spec.motor_id))
        self.next_send = 0.0
        self.sends_left = 0

    def mode_frames(self) -> list[Frame]:
        if self.mode is Mode.DAMPING:
            return self.adapter.damping_frames(self.kd_damp)
        if self.mode is Mode.ENABLED and self.last_frames is not None:
            return self.last_frames
        return self.adapter.query_frames()


class _Bus:
    __slots__ = ("channel", "bus", "io", "motors", "routes", "stats", "error", "bus_off", "rx_dead")

    def __init__(self, channel: str) -> None:
        self.channel = channel
        self.bus: can.BusABC | None = None
        self.io: FrameIO | None = None     # the control cycle's send / recv (drivers.rawio)
        self.motors: list[_Motor] = []
        self.routes: dict[int, Any] = {}
        self.stats = BusStats(channel)
        self.error: str | None = None      # the last error frame since the last cycle
        self.bus_off: str | None = None    # ... if one of them said bus-off
        self.rx_dead = False               # the safe stop: its receive failed, stop waiting on it


CAN_ERR_CRTL, CAN_ERR_BUSOFF = 0x004, 0x040           # linux/can/error.h: class bits
CAN_ERR_CRTL_PASSIVE = 0x10 | 0x20                     # data[1]: RX / TX error-passive
_ERR_CLASSES = (
    (0x001, "TX timeout"), (0x002, "lost arbitration"), (0x004, "controller problem"),
    (0x008, "protocol violation"), (0x010, "transceiver status"), (0x020, "no ACK"),
    (0x040, "bus-off"), (0x080, "bus error"), (0x100, "controller restarted"),
)
_ERR_CTRL = ((0x01, "RX overflow"), (0x02, "TX overflow"), (0x04, "RX warning"),
             (0x08, "TX warning"), (0x10, "RX error-passive"), (0x20, "TX error-passive"),
             (0x40, "back to error-active"))


def describe_error_frame(msg: can.Message) -> str:
    """Linux SocketCAN error frame classes (linux/can/error.h) as text."""
    cls = msg.arbitration_id
    parts = [name for bit, name in _ERR_CLASSES if cls & bit]
    if cls & 0x004 and len(msg.data) > 1:
        parts += [name for bit, name in _ERR_CTRL if msg.data[1] & bit]
    return "error frame: " + (", ".join(parts) if parts else f"class 0x{cls:X}")


class _Budget:
    """How long the safe stop waits for replies: in wall time and in wait slices, so a process
    descheduled past the deadline (a loaded host) still gives the drivers time to answer."""

    __slots__ = ("t_end", "slices")

    def __init__(self, t0: float, seconds: float) -> None:
        self.t_end = t0 + seconds
        self.slices = math.ceil(seconds / _STOP_WAIT_S)

    def over(self, now: float) -> bool:
        return now >= self.t_end and self.slices <= 0

    def until(self, now: float) -> float:
        """When to stop the next wait: the deadline, or past it one slice."""
        return max(self.t_end, now + _STOP_WAIT_S)

    def waited(self) -> None:
        self.slices -= 1


_open_buses: "weakref.WeakSet[MotorBus]" = weakref.WeakSet()


@atexit.register
def _close_all_at_exit() -> None:
    for mb in list(_open_buses):
        mb.close()


class MotorBus:
    """Every motor of a robot, on one python-can bus per distinct channel."""

    def __init__(self, specs: Sequence[MotorSpec], interface: str = "socketcan", *,
                 bitrate: int | None = None, receive_own_messages: bool = False,
                 safety: SafetyConfig | None = None, reply_timeout_s: float = 0.005,
                 kernel_filters: bool | str = "auto",
                 bus_factory: Callable[..., can.BusABC] | None = None,
                 handle_signals: bool = True, **bus_kwargs: Any) -> None:
        self._closed = True  # until the buses are open
        specs = list(specs)
        if not specs:
            raise ValueError("MotorBus needs at least one MotorSpec")
        joints = [s.joint for s in specs]
        dup = {j for j in joints if joints.count(j) > 1}
        if dup:
            raise ValueError(f"joint names must be unique, repeated: {sorted(dup)}")
        if not (isinstance(reply_timeout_s, (int, float)) and reply_timeout_s >= 0):
            raise ValueError("reply_timeout_s must be >= 0")
        self.safety = safety if safety is not None else SafetyConfig()
        self.reply_timeout_s = float(reply_timeout_s)
        self.interface = interface
        self.handle_signals = handle_signals
        self._signals_cm = None
        self._motors = [_Motor(i, s) for i, s in enumerate(specs)]
        self._by_joint = {m.joint: m for m in self._motors}
        self._buses: list[_Bus] = []
        by_channel: dict[str, _Bus] = {}
        for m in self._motors:
            b = by_channel.get(m.spec.channel)
            if b is None:
                b = by_channel[m.spec.channel] = _Bus(m.spec.channel)
                self._buses.append(b)
            b.motors.append(m)
            m.bus = b
        for b in self._buses:
            self._build_routes(b)
        self.faults: list[SafetyFault] = []
        self.close_errors: list[str] = []
        self._engaged = False   # set once this bus sends motor-mode or damping frames
        self._stopping = False  # inside the safe stop: replies are acknowledgements, not late
        self._stop_report: StopReport | None = None
        self.last_states: list[JointState] = []
        self._deadline: float | None = None   # an exchange sent, not collected: until when
        self._rounds_out = 0    # exchanges whose first frame went out ...
        self._rounds_in = 0     # ... and those collected since
        factory = bus_factory if bus_factory is not None else can.Bus
        use_filters = (interface == "socketcan") if kernel_filters == "auto" \
            else bool(kernel_filters)
        try:
            for b in self._buses:
                kwargs = dict(bus_kwargs)
                kwargs.update(interface=interface, channel=b.channel,
                              receive_own_messages=receive_own_messages)
                if bitrate is not None:
                    kwargs["bitrate"] = bitrate
                if any(getattr(m.adapter, "fd", False) for m in b.motors):
                    kwargs.setdefault("fd", True)   # a CAN-FD protocol on this channel (moteus)
                try:
                    b.bus = factory(**kwargs)
                except (can.CanError, OSError, ValueError, ImportError) as e:
                    raise BusFault(f"cannot open {interface} bus: {e}", b.channel) from e
                if use_filters:
                    b.bus.set_filters(self._filters(b))
                b.io = frame_io(b.bus)
                if interface == "socketcan" and not bus_kwargs.get("ignore_rx_error_frames"):
                    self._check_error_frames_enabled(b)
        except BaseException:
            for b in self._buses:
                if b.bus is not None:
                    try:
                        b.bus.shutdown()
                    except Exception:
                        pass
            raise
        self._closed = False
        _open_buses.add(self)

    # -- construction helpers -------------------------------------------------
    def _build_routes(self, b: _Bus) -> None:
        routes = b.routes
        for m in b.motors:
            a = m.adapter
            for aid in a.reply_ids():
                if aid > 0x7FF:          # an extended frame: keyed apart from the 11-bit ids
                    aid |= EXTENDED_KEY
                mask = a.demux_mask
                entry = routes.get(aid)
                if mask is None:
                    if entry is not None:
                        raise ValueError(f"channel {b.channel!r}: reply id 0x{aid:03X} of "
                                         f"{m.joint!r} is already used")
                    routes[aid] = m
                    continue
                if entry is None:
                    entry = routes[aid] = (mask, {})
                if not isinstance(entry, tuple) or entry[0] != mask:
                    raise ValueError(f"channel {b.channel!r}: reply id 0x{aid:03X} of "
                                     f"{m.joint!r} is shared by incompatible protocols")
                key = a.demux_key()
                if key in entry[1]:
                    raise ValueError(f"channel {b.channel!r}: {m.joint!r} and "
                                     f"{entry[1][key].joint!r} reply on 0x{aid:03X} with the "
                                     f"same id byte {key:#x}")
                entry[1][key] = m

    @staticmethod
    def _filters(b: _Bus) -> list[dict[str, Any]]:
        seen: dict[tuple, dict] = {}
        for m in b.motors:
            for f in m.adapter.reply_filters():
                seen.setdefault((f["can_id"], f["can_mask"], f.get("extended")), f)
        return list(seen.values())

    @staticmethod
    def _check_error_frames_enabled(b: _Bus) -> None:
        sock = getattr(b.bus, "socket", None)
        if sock is None:
            return
        from can.interfaces.socketcan import constants as k
        try:
            mask = sock.getsockopt(k.SOL_CAN_RAW, k.CAN_RAW_ERR_FILTER)
        except OSError as e:
            raise BusFault(f"cannot read the CAN error-frame mask: {e}", b.channel) from e
        if mask & 0x1FF != 0x1FF:
            raise BusFault(f"CAN error frames are not enabled (mask 0x{mask:X}); a bus "
                           "that cannot report its errors is unsafe", b.channel)

    # -- properties -------------------------------------------------------------
    @property
    def joints(self) -> tuple[str, ...]:
        return tuple(m.joint for m in self._motors)

    @property
    def modes(self) -> dict[str, str]:
        return {m.joint: m.mode.value for m in self._motors}

    @property
    def stats(self) -> dict[str, MotorStats]:
        return {m.joint: m.stats for m in self._motors}

    @property
    def driver_modes(self) -> dict[str, str | None]:
        """Per joint, the driver's own mode as its replies last told it (None: not said)."""
        return {m.joint: m.adapter.driver_mode(m.reading) for m in self._motors}

    @property
    def bus_stats(self) -> dict[str, BusStats]:
        return {b.channel: b.stats for b in self._buses}

    @property
    def in_flight(self) -> bool:
        """Frames of a send() are (or may be) on the bus and not collected yet."""
        return self._rounds_out > self._rounds_in

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def stop_report(self) -> StopReport | None:
        return self._stop_report

    def _check_open(self) -> None:
        if self._closed:
            raise DriverError("MotorBus is closed")

    def _select(self, joints: Iterable[str] | None) -> list[_Motor]:
        if joints is None:
            return list(self._motors)
        if isinstance(joints, str):
            joints = [joints]
        out = []
        for j in joints:
            m = self._by_joint.get(j)
            if m is None:
                raise KeyError(f"unknown joint {j!r}; known: {', '.join(self.joints)}")
            out.append(m)
        return out

    # -- the control cycle --------------------------------------------------------
    def cycle(self, commands: Sequence[JointCommand | None],
              timeout_s: float | None = None) -> list[JointState]:
        self.send(commands, timeout_s)
        return self.collect()

    def collect(self) -> list[JointState]:
        """The replies to what send() sent (see the module doc)."""
        self._check_open()
        if self._deadline is None:
            raise RuntimeError("collect() without a send() before it")
        return self._collect_phase(True, True)

    def send(self, commands: Sequence[JointCommand | None],
             timeout_s: float | None = None) -> None:
        """Every motor's frame for ``commands``, limits checked first; collect() reads the
        replies (see the module doc)."""
        self._check_open()
        if self._deadline is not None:    # an exchange still open: its replies come first
            self._collect_phase(True, True)
        motors = self._motors
        if len(commands) != len(motors):
            raise ValueError(f"cycle needs {len(motors)} commands, got {len(commands)}")
        strict = self.safety.strict_limits
        limited = []
        # 1. every limit and finiteness check before any frame goes out
        for m, c in zip(motors, commands):
            if c is None:
                if m.mode is _ENABLED:
                    raise ValueError(f"joint {m.joint!r} is enabled and needs a command")
                limited.append(None)
                continue
            limited.append(clamp_command(m.limits, c.q_d_rad, c.qdot_d_rad_s, c.kp_Nm_per_rad,
                                         c.kd_Nm_s_per_rad, c.tau_ff_Nm, strict, m.joint))
        # 2. frames
        for m, r in zip(motors, limited):
            mode = m.mode
            if mode is _ENABLED:
                q_d, qdot_d, kp, kd, tau_ff, limit_clamped = r
                if limit_clamped:
                    clamped = m.stats.clamped
                    for name in limit_clamped:
                        clamped[name] = clamped.get(name, 0) + 1
                p, v, kp, kd, t = m.jmap.to_motor(q_d, qdot_d, kp, kd, tau_ff)
                frames, wire = m.adapter.command_frames(p, v, kp, kd, t)
                if wire:
                    clamped = m.stats.clamped
                    for name in wire:
                        key = "wire." + name
                        clamped[key] = clamped.get(key, 0) + 1
                m.last_frames = m.out = frames
            elif mode is _DAMPING:
                m.out = m.adapter.damping_frames(m.kd_damp)
            else:
                m.out = m.adapter.query_frames()
        self._send_phase(self.reply_timeout_s if timeout_s is None else timeout_s)

    def _exchange(self, timeout_s: float, required: bool = True,
                  check: bool = True) -> list[JointState]:
        if self._deadline is not None:    # a send() not collected yet: collect it first
            self._collect_phase(True, True)
        self._send_phase(timeout_s)
        return self._collect_phase(required, check)

    def _send_phase(self, timeout_s: float) -> None:
        buses = self._buses
        for b in buses:
            self._drain(b)
        for m in self._motors:
            m.fresh = False
            m.grace = 0
            if m.out:
                m.adapter.begin_exchange()
                m.awaiting = True
        send_timeout = self.safety.send_timeout_s
        self._rounds_out += 1                 # from here frames may be on the bus
        for b in buses:
            send = b.io.send
            try:
                for m in b.motors:
                    for f in m.out:
                        send(f, send_timeout)
            except (can.CanError, OSError) as e:
                b.stats.send_errors += 1
                b.stats.last_error = f"send failed: {e}"
                fault = BusFault(f"send failed: {e}", b.channel)
                self._on_bus_fault(b, fault, send=False)
                for m in self._motors:
                    m.awaiting = False
                raise fault from e
        self._deadline = _monotonic() + timeout_s

    def _collect_phase(self, required: bool, check: bool) -> list[JointState]:
        deadline, self._deadline = self._deadline, None
        self._rounds_in = self._rounds_out
        for b in self._buses:
            waiting = 0
            for m in b.motors:
                if m.awaiting:
                    waiting += 1
            recv = b.io.recv
            while waiting > 0:
                remaining = deadline - _monotonic()
                try:
                    msg = recv(remaining if remaining > 0.0 else 0.0)
                except (can.CanError, OSError) as e:
                    b.stats.recv_errors += 1
                    fault = BusFault(f"receive failed: {e}", b.channel)
                    self._on_bus_fault(b, fault, send=False)
                    for m in self._motors:
                        m.awaiting = False
                    raise fault from e
                if msg is None:
                    break
                waiting -= self._dispatch(b, msg)
        return self._finish(required, check)

    def _drain(self, b: _Bus) -> None:
        recv = b.io.recv
        while True:
            try:
                msg = recv(0.0)
            except (can.CanError, OSError) as e:
                b.stats.recv_errors += 1
                fault = BusFault(f"receive failed: {e}", b.channel)
                self._on_bus_fault(b, fault, send=False)
                raise fault from e
            if msg is None:
                return
            self._dispatch(b, msg)

    def _dispatch(self, b: _Bus, msg: can.Message) -> int:
        """Route one received frame; 1 if it completed an awaited reading."""
        if msg.is_error_frame:
            self._error_frame(b, msg)
            return 0
        aid = msg.arbitration_id
        route = b.routes.get(aid | EXTENDED_KEY if msg.is_extended_id else aid)
        if route is None or msg.is_remote_frame:
            b.stats.unknown_id += 1
            return 0
        data = msg.data
        if route.__class__ is tuple:
            if not data:
                b.stats.unrouted_malformed += 1
                return 0
            route = route[1].get(data[0] & route[0])
            if route is None:
                b.stats.unknown_id += 1
                return 0
        m: _Motor = route
        try:
            reading = m.adapter.parse(aid, data)
        except DriverError as e:  # FrameError
            m.stats.malformed += 1
            m.stats.last_frame_error = str(e)
            return 0
        ack = m.ack
        if ack is not None and m.adapter.confirms(ack, aid, reading):
            m.ack = None
            if ack == "damping":
                m.stop.damped_ack = True
            else:
                m.stop.disabled_ack = True
        if reading is None:
            return 0
        m.reading = reading
        m.t_reply = _monotonic()
        st = m.stats
        st.replies += 1
        if m.awaiting:
            m.awaiting = False
            m.fresh = True
            return 1
        if m.grace > 0:
            m.grace -= 1
        elif not self._stopping:
            st.late += 1
            st.consecutive_missing = 0
        return 0

    @staticmethod
    def _error_frame(b: _Bus, msg: can.Message) -> None:
        st = b.stats
        st.error_frames += 1
        b.error = st.last_error = describe_error_frame(msg)
        cls, data = msg.arbitration_id, msg.data
        if cls & CAN_ERR_BUSOFF:
            b.bus_off = b.error
        elif cls & CAN_ERR_CRTL and len(data) > 1 and data[1] & CAN_ERR_CRTL_PASSIVE:
            st.passive_states += 1

    def _finish(self, required: bool, check: bool) -> list[JointState]:
        now = _monotonic()
        faults: list[SafetyFault] = []
        damp: list[_Motor] = []
        wd = self.safety.watchdog_cycles
        soft = self.safety.soft_limits and check
        over = self.safety.overspeed_tolerance if check else 0.0
        states = []
        for m in self._motors:
            st = m.stats
            if m.awaiting:
                m.awaiting = False
                if required:
                    st.missing += 1
                    st.consecutive_missing += 1
                    if st.consecutive_missing == wd:
                        faults.append(WatchdogFault(f"no reply for {wd} cycles", m.joint))
                        if m.mode is Mode.ENABLED:
                            damp.append(m)
            elif m.fresh:
                st.consecutive_missing = 0
            m.out = []
            r = m.reading
            if r is None:
                states.append(JointState(_NAN, _NAN, _NAN, None, None, math.inf, False))
                continue
            q, qdot, tau = m.jmap.to_joint(r.p_rad, r.v_rad_s, r.t_Nm)
            states.append(tuple_new(JointState, (q, qdot, tau, r.temperature_C, r.error,
                                                  now - m.t_reply, m.fresh)))
            if check and m.fresh and m.mode is _ENABLED:
                lim = m.limits
                if soft and not lim.q_min_rad <= q <= lim.q_max_rad:
                    faults.append(SoftLimitFault(
                        f"q = {q:.4f} rad outside [{lim.q_min_rad}, {lim.q_max_rad}]", m.joint))
                    damp.append(m)
                elif over and not -(trip := over * lim.qdot_max_rad_s) <= qdot <= trip:
                    faults.append(OverspeedFault(
                        f"qdot = {qdot:.3f} rad/s beyond +-{trip:.3f} "
                        f"({over:g} x qdot_max_rad_s {lim.qdot_max_rad_s})", m.joint))
                    damp.append(m)
                elif r.fault:
                    faults.append(MotorErrorFault(
                        f"motor reports {m.adapter.error_name(r.error)} (code {r.error})",
                        m.joint, r.error))
                    damp.append(m)
        self.last_states = states
        for b in self._buses:
            if b.error is not None:
                text, off = b.error, b.bus_off
                b.error = b.bus_off = None
                if off is not None or self.safety.error_frames_fatal:
                    faults.append(BusFault(f"bus-off ({off})" if off is not None else text,
                                           b.channel))
                    # a list, not a generator: a cpdef (bus.pxd) holds no closure
                    damp.extend([m for m in b.motors if m.mode is _ENABLED])
            try:
                state = b.bus.state
            except NotImplementedError:
                continue
            if state is _BUS_ERROR:
                faults.append(BusFault("controller in error state (bus-off)", b.channel))
                damp.extend([m for m in b.motors if m.mode is _ENABLED])
            elif state is _BUS_PASSIVE:
                b.stats.passive_states += 1
        if faults:
            self._damp_now(damp)
            self.faults.extend(faults)
            first = faults[0]
            first.also = faults[1:]
            raise first
        return states

    def _on_bus_fault(self, b: _Bus, fault: BusFault, send: bool = True) -> None:
        self.faults.append(fault)
        for m in b.motors:
            if m.mode is Mode.ENABLED:
                m.mode = Mode.DAMPING
        if send:
            self._damp_now(b.motors)

    def _damp_now(self, motors: Iterable[_Motor]) -> None:
        """Switch to damping and send it at once (best effort, no waiting)."""
        for m in motors:
            m.mode = Mode.DAMPING
            b = m.bus
            try:
                for f in m.adapter.damping_frames(m.kd_damp):
                    b.bus.send(to_message(f), self.safety.send_timeout_s)
                m.grace += 1  # its reply comes between exchanges: not late
            except (can.CanError, OSError) as e:
                b.stats.send_errors += 1
                b.stats.last_error = f"send failed: {e}"

    # -- lifecycle --------------------------------------------------------------
    def _run(self, motors: list[_Motor], frames_of: Callable[[_Motor], list[Frame]],
             timeout_s: float | None = None, required: bool = True, check: bool = False
             ) -> list[JointState]:
        selected = set(id(m) for m in motors)
        for m in self._motors:
            m.out = frames_of(m) if id(m) in selected else []
        return self._exchange(self.reply_timeout_s if timeout_s is None else timeout_s,
                              required, check)

    def _until_answered(self, targets: list[_Motor], frames_of: Callable[[_Motor], list[Frame]],
                        timeout_s: float) -> list[_Motor]:
        """Exchanges of ``frames_of`` until each target has answered one (at most
        safety.enable_retries); the targets that never did. Each try goes to every target, not
        only the silent ones: every exchange is one round, a frame per motor, as a control cycle
        is (a lockstep emulator counts its periods by them, a bus trace its cycles)."""
        answered: set[int] = set()
        for _ in range(self.safety.enable_retries):
            self._run(targets, frames_of, timeout_s, required=False)
            answered.update(id(m) for m in targets if m.fresh)
            if len(answered) == len(targets):
                break
        return [m for m in targets if id(m) not in answered]

    def enable(self, joints: Iterable[str] | None = None,
               timeout_s: float | None = None) -> list[JointState]:
        """Enter motor mode without the initial kick (see module docstring)."""
        self._check_open()
        targets = [m for m in self._select(joints) if m.mode is not Mode.ENABLED]
        if not targets:
            return self.last_states
        timeout = max(self.reply_timeout_s, 0.002) if timeout_s is None else timeout_s
        # 1. zero-gain query (damping for a damped joint) until every target has answered
        todo = self._until_answered(targets, _Motor.mode_frames, timeout)
        if todo:
            raise WatchdogFault("no reply to the query before enable", todo[0].joint)
        # 2. soft limits: never enable a joint that is already outside them
        if self.safety.soft_limits:
            for m in targets:
                q = m.jmap.to_joint(m.reading.p_rad, 0.0, 0.0)[0]
                if not m.limits.q_min_rad <= q <= m.limits.q_max_rad:
                    raise SoftLimitFault(f"q = {q:.4f} rad outside [{m.limits.q_min_rad}, "
                                         f"{m.limits.q_max_rad}]: not enabling", m.joint)
        # 3. motor mode; replies (if the protocol sends any) refresh the position
        self._engaged = True
        self._run(targets, lambda m: m.adapter.enable_frames(), timeout, required=False)
        # 4. first command: hold the measured position with zero gains, again while a reply
        #    missed its window (a loaded host or drive): a zero-gain hold is harmless twice
        silent = self._until_answered(targets, lambda m: m.adapter.hold_frames(m.reading), timeout)
        for m in targets:
            m.last_frames = None
            m.stats.consecutive_missing = 0
            if m not in silent:
                m.mode = Mode.ENABLED
                m.last_frames = m.adapter.hold_frames(m.reading)
        if silent:
            self._run(silent, lambda m: m.adapter.disable_frames(), timeout, required=False)
            raise WatchdogFault(f"no reply to the first command after enable "
                                f"({self.safety.enable_retries} tries)", silent[0].joint)
        return self.last_states

    def disable(self, joints: Iterable[str] | None = None) -> list[JointState]:
        self._check_open()
        motors = self._select(joints)
        for m in motors:
            m.mode = Mode.DISABLED
            m.last_frames = None
        return self._run(motors, lambda m: m.adapter.disable_frames(), required=False)

    def damp(self, joints: Iterable[str] | None = None) -> list[JointState]:
        self._check_open()
        self._engaged = True
        motors = self._select(joints)
        for m in motors:
            m.mode = Mode.DAMPING
        return self._run(motors, lambda m: m.adapter.damping_frames(m.kd_damp), required=False)

    def query(self, timeout_s: float | None = None) -> list[JointState]:
        self._check_open()
        return self._run(self._motors, _Motor.mode_frames, timeout_s, required=True,
                         check=True)

    def set_zero(self, joint: str, settle_s: float | None = None) -> JointState:
        """Make the motor's current position its zero; wait for it and re-read."""
        self._check_open()
        (m,) = self._select([joint])
        if m.mode is Mode.ENABLED:
            raise DriverError(f"joint {joint!r} is enabled: damp() or disable() it first")
        frames = m.adapter.zero_frames()  # raises for protocols without set-zero
        self._run([m], lambda _: frames, required=False)
        settle = self.safety.zero_settle_s if settle_s is None else settle_s
        t_end = _monotonic() + settle
        while True:  # the driver needs time; meanwhile, keep its replies out of the counts
            left = t_end - _monotonic()
            if left <= 0:
                break
            time.sleep(min(left, 0.01))
            m.grace += 1
            self._drain(m.bus)
        m.grace = 0
        tol = self.safety.zero_tolerance_rad
        for _ in range(self.safety.enable_retries):
            self._run([m], _Motor.mode_frames, max(self.reply_timeout_s, 0.002),
                      required=False)
            if m.fresh:
                if abs(m.reading.p_rad) <= tol:
                    return self.last_states[m.index]
                raise DriverError(f"joint {joint!r}: set zero not confirmed, motor reads "
                                  f"{m.reading.p_rad:.4f} rad (tolerance {tol})")
        raise WatchdogFault("no reply after set zero", joint)

    # -- the safe stop ------------------------------------------------------------
    def close(self) -> None:
        """The safe stop (see the module doc), then shut the buses.  Never raises."""
        if self._closed:
            return
        # Defer the signals first: a signal before this line leaves the bus open (closed
        # later: atexit, __del__, the caller); after it, it can only shorten the hold.
        with signals_deferred() as pending:
            if self._closed:
                return
            self._closed = True
            _open_buses.discard(self)
            self._deadline = None    # a send() not collected: the stop's frames come first
            for m in self._motors:
                m.awaiting = False
            self._safe_stop(pending)
            for b in self._buses:
                try:
                    b.bus.shutdown()
                except Exception as e:  # keep closing the others
                    self.close_errors.append(f"{b.channel}: shutdown failed: {e}")
            # A bus and its motors refer to each other: without this, a closed MotorBus (and the
            # transport it holds: a sweep's in-process emulator, its logs) is freed only by a full
            # garbage collection, which a sweep's worker seldom runs (hil.loop.gc_paused).
            for m in self._motors:
                m.bus = None
        for text in self.close_errors:
            log.error("MotorBus.close: %s", text)

    def _safe_stop(self, pending: list[int]) -> None:
        sf = self.safety
        report = self._stop_report = StopReport(self._engaged, sf.damp_hold_s,
                                                {m.joint: m.stop for m in self._motors})
        if not self._engaged:
            # Nothing of ours ever moved: a reader (status, monitor, scan) leaves the motors as
            # it found them, so it cannot cut the power of a leg another process is driving.
            return
        self._stopping = True
        t0 = _monotonic()
        try:
            self._stop_drain()      # what is queued answers earlier frames, not ours
            for m in self._motors:
                m.mode, m.ack, m.next_send = Mode.DAMPING, "damping", t0
            damping = lambda m: m.adapter.damping_frames(m.kd_damp)  # noqa: E731
            t_hold, acks = t0 + sf.damp_hold_s, _Budget(t0, sf.stop_ack_timeout_s)
            while True:
                now = self._stop_send(self._motors, damping, "damping", sf.damp_resend_s)
                if pending:
                    report.cut_short_by = signal.Signals(pending[0]).name
                    break
                self._stop_drain()         # the acks already in (an in-process bus answers at
                                           # once): judged now, not after a wait on the clock
                acked = all(m.stop.damped_ack for m in self._motors)
                if now >= t_hold and (acked or acks.over(now)):
                    break  # a short hold still waits (bounded) for the damping's replies
                self._stop_wait(min(t_hold if now < t_hold else acks.until(now),
                                    min(m.next_send for m in self._motors)))
                acks.waited()
        except Exception as e:  # a bug must not skip the disable
            self.close_errors.append(f"damping: {type(e).__name__}: {e}")
        t1 = _monotonic()
        report.held_s = t1 - t0
        try:
            self._stop_drain()      # replies already here answer the damping, not the disable
            for m in self._motors:
                m.ack, m.next_send, m.sends_left = "disable", t1, sf.stop_attempts
            interval = sf.stop_ack_timeout_s / sf.stop_attempts
            acks = _Budget(t1, sf.stop_ack_timeout_s)
            disable = lambda m: m.adapter.disable_frames()  # noqa: E731
            while True:
                todo = [m for m in self._motors if not m.stop.disabled_ack and m.sends_left > 0]
                now = self._stop_send(todo, disable, "disable", interval)
                self._stop_drain()         # as above
                waiting = [m for m in self._motors if not m.stop.disabled_ack]
                if not waiting or acks.over(now):
                    break
                due = [m.next_send for m in waiting if m.sends_left > 0]
                self._stop_wait(min([acks.until(now)] + due))
                acks.waited()
        except Exception as e:
            self.close_errors.append(f"disable: {type(e).__name__}: {e}")
        for m in self._motors:
            m.mode, m.ack = Mode.DISABLED, None
        self._stopping = False

    def _stop_send(self, motors: list[_Motor], frames_of: Callable[[_Motor], list[Frame]],
                   what: str, interval_s: float) -> float:
        """Send `what` to each motor whose time has come; a failed send is counted for that
        motor and retried soon, the others go on.  Returns the time after sending."""
        now = _monotonic()
        timeout = self.safety.send_timeout_s
        for m in motors:
            if now < m.next_send:
                continue
            b, st = m.bus, m.stop
            try:
                m.adapter.begin_exchange()
                for f in frames_of(m):
                    b.bus.send(to_message(f), timeout)
            except Exception as e:  # CanError, OSError (ENOBUFS, a full queue), a closed bus
                b.stats.send_errors += 1
                st.send_errors += 1
                text = f"{b.channel}: {m.joint} (ID {st.motor_id}): {what} failed: {e}"
                if text not in self.close_errors:
                    self.close_errors.append(text)
                m.next_send = now + min(interval_s, _STOP_RETRY_S)
                continue
            if what == "damping":
                st.damping_sent += 1
            else:
                st.disable_sent += 1
                m.sends_left -= 1
            m.next_send = now + interval_s
        return _monotonic()

    def _stop_drain(self) -> None:
        """Collect what every bus has received already (a bus whose receive failed: not)."""
        for b in self._buses:
            self._stop_collect(b)

    def _stop_wait(self, until: float) -> None:
        """Wait for replies until `until`, at most _STOP_WAIT_S (a signal is seen between waits);
        the caller has drained the buses."""
        live = [b for b in self._buses if not b.rx_dead]
        left = min(until - _monotonic(), _STOP_WAIT_S)
        if left <= 0:
            return
        if not live:
            time.sleep(left)
            return
        self._stop_collect(live[0], left)

    def _stop_collect(self, b: _Bus, wait_s: float = 0.0) -> None:
        """Drain one bus (waiting up to wait_s for the first frame); a bus whose receive fails
        is left alone for the rest of the stop."""
        if b.rx_dead:
            return
        try:
            msg = b.bus.recv(wait_s)
            while msg is not None:
                self._dispatch(b, msg)
                msg = b.bus.recv(0.0)
        except Exception as e:  # CanError, OSError, a closed bus
            b.rx_dead = True
            b.stats.recv_errors += 1
            self.close_errors.append(f"{b.channel}: receive failed: {e}")

    def __enter__(self) -> "MotorBus":
        if self.handle_signals:
            self._signals_cm = shutdown_signals()
            self._signals_cm.__enter__()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            self.close()
        finally:
            cm, self._signals_cm = self._signals_cm, None
            if cm is not None:
                cm.__exit__(None, None, None)

    def __del__(self) -> None:
        try:
            if not self._closed:
                log.warning("MotorBus was never closed: safe-stopping it now")
                self.close()
        except Exception:
            pass


# -- command line ---------------------------------------------------------------

def add_bus_arguments(parser, default_interface: str = "socketcan") -> None:
    """The python-can style bus options: -i/--interface, -c/--channel, -b/--bitrate."""
    g = parser.add_argument_group("CAN bus")
    default = (f"default {default_interface}" if default_interface is not None
               else "default: the config's [bus] interface")
    g.add_argument("-i", "--interface", default=default_interface, metavar="NAME",
                   help=f"python-can interface: socketcan, virtual, pcan, slcan, gs_usb, ... "
                        f"({default})")
    g.add_argument("-c", "--channel", action="append", default=None, metavar="[NAME=]CHANNEL",
                   help="bus channel, e.g. can0 or vcan0; NAME=CHANNEL renames one bus of the "
                        "joint map (repeat for several buses)")
    g.add_argument("-b", "--bitrate", type=int, default=None, metavar="BIT/S",
                   help="bitrate in bit/s, e.g. 1000000 (default: leave the interface as is)")


def channel_map(values: Sequence[str] | None, config_channels: Sequence[str]
                ) -> dict[str, str]:
    """Turn ``-c`` values into {config channel: real channel}.

    A bare CHANNEL is only allowed when the joint map has exactly one bus.
    """
    out: dict[str, str] = {}
    for v in values or ():
        name, sep, real = v.partition("=")
        if sep:
            if name not in config_channels:
                raise ValueError(f"-c {v}: no bus {name!r} in the joint map "
                                 f"(buses: {', '.join(config_channels)})")
            out[name] = real
        else:
            if len(config_channels) != 1:
                raise ValueError(f"-c {v}: the joint map has {len(config_channels)} buses "
                                 f"({', '.join(config_channels)}); use NAME=CHANNEL")
            out[config_channels[0]] = v
    return out
