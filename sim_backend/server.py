"""The emulated leg on the bus: frames in, reply frames out; physics in control periods.

``Emulator`` is the responder: the plant (``plant.Plant``), one device per joint
(``motor.MitDevice`` / ``motor.ODriveDevice``), the faults and the truth log. It knows frames
(arbitration id + bytes), not transports: ``handle(arbitration_id, data)`` returns the frames
to send now, and ``advance()`` runs one control period of physics (``1 / control.rate_Hz``, in
``ceil(period / physics_dt_s)`` equal substeps) and returns the frames that fall due in it
(cyclic ODrive frames, delayed replies).

Time: emulated, never the wall clock. Two ways to advance it:

* lockstep (``lockstep=True``): every frame is answered at once with the current state; one
  period is simulated when every motor has received at least one frame since the last advance
  and another frame arrives on an arbitration id already seen in this cycle (that frame opens
  the next cycle; the physics runs just before it is handled). This keeps multi-frame exchanges
  (an ODrive command and its two RTR requests) inside one cycle, and is deterministic however
  loaded the machine is. ``Offline.cycle`` advances explicitly instead.
* real time (``BusServer`` with ``realtime=True``): the server's clock calls ``advance()`` at
  the wall-clock period (catching up, counting overruns); a reply leaves when a real bus would
  deliver it (``sim_backend.wire``): the drive's ``[emulator] reply_delay_s`` after its command
  arrived, once the wire is free and it wins arbitration against the channel's other drives,
  at the end of its wire time (``bus_timing = false``: at once).

Either way every frame heard and sent is counted on its channel's wire, so the bus load is
measured (``EmulatorStats.bus_load``); in lockstep the replies still come at once.

Transports: ``BusServer`` (python-can buses, any interface; in real time one thread waiting on
every bus's socket and the clock at once, else one receive thread per channel),
``EmulatorThread`` (a BusServer in a background thread, for tests of the controller on a
``virtual`` bus), ``SimBus`` (a python-can ``BusABC`` that calls ``handle`` synchronously: the
drivers' ``MotorBus(bus_factory=...)`` runs on it with no thread and no wall clock), and
``Offline`` (no bus at all: frames of one cycle in, replies out, one period simulated).

The rule of HIL: the controller side gets nothing but frames. ``Emulator`` attributes (plant,
devices) are for the emulator's own tests and the truth log, never for a controller.
"""

from __future__ import annotations

import collections
import ctypes
import gc
import heapq
import math
import operator
import selectors
import statistics
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, NamedTuple, Sequence

import can

from drivers.canbits import arbitration_key, bit_times, frame_bits
from drivers.motor import JointCommand, JointMap, JointState
from drivers.protocols import mit
from drivers.protocols.base import Frame
from drivers.rawio import FrameIO, frame_io
from hil.config import Config
from sim_backend.config import emulator_config
from sim_backend.faults import Fault, Faults
from sim_backend.motor import Device, make_device
from sim_backend.plant import Plant
from sim_backend.plant_model import drive
from sim_backend.truth import TruthLog, TruthRecord, columns, open_truth_log
from sim_backend.wire import Wire

TIMING_SAMPLES = 100_000   # reply latencies kept for the p50: the last 50 s of a 2-motor leg at 1 kHz


class Out(NamedTuple):
    """One frame the emulator sends: on which channel, which id, which bytes. It reads as a
    received frame too (``drivers.rawio.FrameIO.recv``'s fields: ``SimIO`` hands it over)."""

    channel: str
    arbitration_id: int
    data: bytes

    is_error_frame = False
    is_remote_frame = False

    @property
    def is_extended_id(self) -> bool:
        return self.arbitration_id > 0x7FF


@dataclass
class EmulatorStats:
    frames_in: int = 0
    replies_out: int = 0
    cyclic_out: int = 0
    dropped: int = 0
    delayed: int = 0
    unknown_id: int = 0
    malformed: int = 0
    periods: int = 0
    released_at_s: float | None = None   # when the rig let go of the body
    # the bus (Emulator.bus_stats): per channel the share of the time its wire was busy with the
    # frames heard and sent; real time with bus_timing: command arrival -> reply sent, and how
    # late the server sent frames after their departure time on the wire (p50 / max, s)
    bus_load: dict = field(default_factory=dict)
    reply_latency_p50_s: float | None = None
    reply_latency_max_s: float | None = None
    send_late_p50_s: float | None = None
    send_late_max_s: float | None = None


class Emulator:
    """Plant + devices + faults + truth log, answering frames (see the module doc).

    ``specs`` overrides ``cfg.motor_specs(channel_map)`` (same joints, same order), e.g. for a
    reply layout the config does not carry.
    """

    def __init__(self, cfg: Config, *, channel_map: dict[str, str] | None = None,
                 lockstep: bool = True, faults: Iterable[Fault | str] = (),
                 truth_log: str | Path | Any | None = None, plant: Plant | None = None,
                 specs: Sequence[Any] | None = None) -> None:
        self.cfg = cfg
        em = self.em = emulator_config(cfg)   # [emulator], validated (sim_backend.config)
        self.lockstep = lockstep
        self.plant = plant if plant is not None else Plant(cfg, hold=em.rig_hold)
        self.period_s = 1.0 / cfg.control.rate_Hz
        self.substeps = max(1, math.ceil(self.period_s / em.physics_dt_s - 1e-9))
        self.dt_s = self.period_s / self.substeps      # <= physics_dt_s
        self.specs = list(specs) if specs is not None else cfg.motor_specs(channel_map)
        if [s.joint for s in self.specs] != list(cfg.joint_names):
            raise ValueError(f"specs must be the joint map's joints in order {list(cfg.joint_names)}, "
                             f"got {[s.joint for s in self.specs]}")
        table, fields = self.plant.motor_table, self.plant.fields
        self.devices: list[Device] = [
            make_device(s, cfg.actuator(j), em, i, self.dt_s, table[i], fields, drive(cfg, i))
            for i, (s, j) in enumerate(zip(self.specs, cfg.joints))]
        self.channels = tuple(dict.fromkeys(s.channel for s in self.specs))
        self._route: dict[tuple[str, int], Device] = {}    # (channel, arbitration id) -> device
        for d in self.devices:
            for aid in d.arbitration_ids(d.spec):             # the device's protocol says which
                other = self._route.setdefault((d.channel, aid), d)
                if other is not d:
                    raise ValueError(f"joint {d.joint!r}: id {d.spec.motor_id} on {d.channel} is used twice "
                                     f"(arbitration id 0x{aid:03X} is joint {other.joint!r}'s too)")
        # channels with a CAN-FD device: their buses open for FD, and FD / extended frames on them
        # are for the devices (elsewhere they are ignored, as a classical-CAN drive hears nothing)
        self.fd_channels = frozenset(d.channel for d in self.devices if getattr(d, "fd", False))
        joints = [d.joint for d in self.devices]
        self.faults = faults if isinstance(faults, Faults) else Faults(faults, joints, em.seed)
        self._faulty = bool(self.faults)    # any fault at all (fixed for the run)
        self.truth: TruthLog | TruthRecord | None = None
        if truth_log is not None:
            cols = columns(joints, self.plant.has_body, self.plant.has_foot)
            # a writer of its own (TruthRecord, hil.streams.TruthStreams: begin), or a file: CSV or .mcap
            self.truth = truth_log.begin(cols) if hasattr(truth_log, "begin") else open_truth_log(truth_log, cols)
        # the rig (a crane) lets go once the leg carries this much of the whole weight
        self._release_N = em.rig_release_load_fraction * self.plant.weight_N
        # the truth row's motor columns in one read of the motor table (device i is its row i):
        # every device's tau, then tau_em, then tau_peak
        f, n = self.plant.fields, len(self.devices)
        self._table = memoryview(self.plant.motor_table)
        self._truth_motors = operator.itemgetter(*[(i, f[c]) for c in ("tau", "tau_em_joint", "tau_peak")
                                                   for i in range(n)])
        self.t_s = 0.0
        self.stats = EmulatorStats()
        self.finished = False          # an exit fault has fired
        self._queue: list[tuple[float, int, Out]] = []   # delayed frames (release t, seq, frame)
        self._seq = 0
        self.use_bus()
        self._latency: collections.deque[float] = collections.deque(maxlen=TIMING_SAMPLES)
        self._late: collections.deque[float] = collections.deque(maxlen=TIMING_SAMPLES)
        self._heard: set[int] = set()   # devices heard this cycle (lockstep)
        self._seen_ids: set[tuple[str, int]] = set()
        self._sense()
        self.faults.apply(self.devices, 0.0)

    # --- frames ---------------------------------------------------------------------------

    def use_bus(self, bitrate: int | None = None, timed: bool = False, wires: bool = True) -> None:
        """Before serving: the wires' bitrate (default ``[bus] bitrate``), and whether frames
        wait for the wire (``timed``: a real-time server, if ``[emulator] bus_timing``).
        Untimed (lockstep, ``Offline``, ``SimBus``) they go at once and the wire counts bits;
        ``wires=False``: no wire at all (a sweep's runs: no bus, so no bus load to count)."""
        rate = bitrate if bitrate is not None else self.cfg.bus.bitrate
        self.wires = {ch: Wire(rate) for ch in self.channels} if wires or timed else {}
        self._data_bitrate = self.cfg.bus.data_bitrate
        self.timed = timed and self.em.bus_timing

    def hears(self, msg: can.Message, channel: str) -> bool:
        """Whether a received frame is one its drives would take: no error frame, and CAN FD or
        extended ids only on a bus with an FD device (a classical drive ignores them)."""
        return not msg.is_error_frame and (
            channel in self.fd_channels or not (msg.is_extended_id or getattr(msg, "is_fd", False)))

    def sends_fd(self, frame: Out) -> bool:
        """Whether a frame it sends goes out as CAN FD: every frame on a bus with an FD device
        (as the firmware answers an FD query), and any longer than 8 bytes."""
        return len(frame.data) > 8 or frame.channel in self.fd_channels

    def route(self, arbitration_id: int, channel: str | None = None) -> Device | None:
        ch = channel if channel is not None else self.channels[0]
        return self._route.get((ch, arbitration_id))

    def handle(self, arbitration_id: int, data: bytes | bytearray, *, channel: str | None = None,
               is_remote: bool = False, t_now_s: float | None = None) -> list[Out]:
        """One received frame; the frames to send now (replies, and in lockstep whatever the
        period it completed made due; timed, replies wait on the wire: ``due``). ``t_now_s``:
        when it arrived, for scheduling a delayed reply (real time: finer than the period);
        default the emulated time."""
        ch = channel if channel is not None else self.channels[0]
        if self.wires:
            self._heard_on_wire(ch, arbitration_id, data, is_remote,
                                self.t_s if t_now_s is None else t_now_s)
        key = (ch, arbitration_id)
        dev = self._route.get(key)         # route()
        stats = self.stats
        if dev is None:
            stats.unknown_id += 1
            return []
        out: list[Out] = []
        if self.lockstep:
            if len(self._heard) == len(self.devices) and key in self._seen_ids:
                out = self.advance()       # a list of its own
                if self.finished:          # the process ends at the exit time: no answer
                    return out
            self._heard.add(dev.index)
            self._seen_ids.add(key)
        stats.frames_in += 1
        bad = dev.malformed
        replies = dev.receive(arbitration_id, bytes(data), is_remote, self.t_s)
        if dev.malformed != bad:
            stats.malformed += 1
        t_now = self.t_s if t_now_s is None else t_now_s
        for aid, payload in replies:
            self._emit(out, dev, Out(dev.channel, aid, payload), t_now, reply=True)
        return out

    def _heard_on_wire(self, channel: str, arbitration_id: int, data: bytes | bytearray,
                       is_remote: bool, t_end_s: float) -> None:
        """Another node's frame occupied the wire until it arrived (``handle`` calls it only
        where there are wires). (A remote frame's DLC does not reach ``handle``: it counts as 0.)"""
        wire = self.wires.get(channel)
        if wire is not None and 0 <= arbitration_id < 1 << 29:
            wire.heard(t_end_s, self._bit_times(wire, channel, arbitration_id, data, is_remote))

    def _bit_times(self, wire: Wire, channel: str, arbitration_id: int, data, remote: bool = False) -> float:
        """A frame's length on ``channel``'s wire: CAN FD on a channel with an FD device (every
        frame there is one; BRS at ``[bus] data_bitrate``), else classical (at most 8 bytes:
        what a fuzzer sends beyond is not on the wire); extended above 0x7FF."""
        extended = arbitration_id > 0x7FF
        if channel in self.fd_channels:
            return bit_times(arbitration_id, bytes(data[:64]), extended=extended, fd=True,
                             bitrate=wire.bitrate, data_bitrate=self._data_bitrate)
        return frame_bits(arbitration_id, bytes(data[:8]), extended=extended, remote=remote)

    def _emit(self, out: list[Out], dev: Device, frame: Out, t_now: float, reply: bool) -> None:
        fate = self.faults.reply_fate(dev.joint, self.t_s) if self._faulty else 0.0
        stats = self.stats
        if fate is None:
            stats.dropped += 1
            return
        if reply:
            stats.replies_out += 1
        else:
            stats.cyclic_out += 1
        if fate > 0.0:
            stats.delayed += 1
        wire = self.wires.get(frame.channel) if self.wires else None
        if wire is not None:               # else no wire modelled: the frame goes at once
            bits = self._bit_times(wire, frame.channel, frame.arbitration_id, frame.data)
            if self.timed:
                # ready once the drive has answered (an injected delay on top); it leaves when
                # the wire delivers it (due)
                ready = t_now + fate + (self.em.reply_delay_s if reply else 0.0)
                key = arbitration_key(frame.arbitration_id, extended=frame.arbitration_id > 0x7FF)
                wire.offer(ready, key, bits, (frame, t_now if reply else None))
                return
            wire.count(bits)
        if fate > 0.0:
            self._seq += 1
            heapq.heappush(self._queue, (t_now + fate, self._seq, frame))
        else:
            out.append(frame)

    def due(self, t_s: float | None = None) -> list[Out]:
        """Delayed frames whose time (default: the emulated time) has come; timed, the frames
        whose transmission has ended by ``t_s`` (the moment they are sent: the latencies)."""
        t = self.t_s if t_s is None else t_s
        out = []
        q = self._queue
        while q and q[0][0] <= t + 1e-12:
            out.append(heapq.heappop(q)[2])
        if self.timed:
            for wire in self.wires.values():
                for departure in wire.due(t):
                    frame, arrived = departure.item
                    self._late.append(t - departure.t_s)
                    if arrived is not None:
                        self._latency.append(t - arrived)
                    out.append(frame)
        return out

    def next_due_s(self) -> float | None:
        times = [w.next_due_s() for w in self.wires.values()] if self.timed else []
        if self._queue:
            times.append(self._queue[0][0])
        return min((t for t in times if t is not None), default=None)

    def bus_stats(self) -> EmulatorStats:
        """``stats`` with the bus figures filled in: each wire's load over the emulated time,
        the latencies of the frames sent so far."""
        s = self.stats
        s.bus_load = {ch: w.load(self.t_s) for ch, w in self.wires.items()}
        s.reply_latency_p50_s, s.reply_latency_max_s = _p50_max(self._latency)
        s.send_late_p50_s, s.send_late_max_s = _p50_max(self._late)
        return s

    def place(self, q, qdot=None) -> None:
        """Put the leg in another pose before the run starts (tests: a leg powered on wherever
        it lies); the rig still holds the body."""
        self.plant.set_state(None, q, [0.0] * len(q) if qdot is None else qdot)
        self._sense()

    # --- physics ----------------------------------------------------------------------------

    def _sense(self) -> None:
        q, qd = self.plant.q_joint, self.plant.qdot_joint
        for i, d in enumerate(self.devices):
            d.sense(q[i], qd[i])

    def advance(self) -> list[Out]:
        """Simulate one control period; the frames that fall due in it."""
        plant, devs, stats = self.plant, self.devices, self.stats
        faults = self.faults if self._faulty else None
        plant.run(self.substeps, self.dt_s)   # motors + leg, the devices' rows (kernel.cpp)
        self.t_s = t = (stats.periods + 1) * self.period_s
        stats.periods += 1
        self._heard.clear()
        self._seen_ids.clear()
        if faults is not None:
            faults.apply(devs, t)
        out: list[Out] = self.due(t) if self._queue or self.timed else []   # (due's own test)
        period = self.period_s
        for d in devs:
            for aid, payload in d.tick(t, period):
                self._emit(out, d, Out(d.channel, aid, payload), t, reply=False)
        if plant.held and plant.grf_z_N >= self._release_N:   # the leg carries the body
            plant.release()
            stats.released_at_s = t
        if self.truth is not None:
            self.truth.write(self.truth_row())
        if faults is not None and faults.exit_due(t):
            self.finished = True
        return out

    def truth_row(self) -> list:
        """The truth log's row now (``truth.columns``' order)."""
        p = self.plant
        motors, n = self._truth_motors(self._table), len(self.devices)   # tau..., tau_em..., tau_peak...
        z, zdot, q, qdot = p.state()
        row: list = [self.t_s]
        if p.has_body:
            row += (z, zdot)
        row += q
        row += qdot
        row += motors[:n]
        if p.has_foot:
            grf_x, grf_z, contact, grf_z_peak = p.foot_forces()
            row += (grf_z, grf_x, int(contact))
        if p.has_body:
            row.append(int(p.held))
        row += motors[n:]       # tau_em, then the period's peaks (from every physics substep)
        if p.has_foot:
            row.append(grf_z_peak)
        return row

    def close(self) -> None:
        if self.truth is not None:
            self.truth.close()


def _p50_max(samples: Sequence[float]) -> tuple[float | None, float | None]:
    return (statistics.median(samples), max(samples)) if samples else (None, None)


# --- offline: no bus -----------------------------------------------------------------------

class Offline:
    """The emulated leg stepped by a controller in-process, with no bus and no thread.

    Two ways in, the same plant, devices and faults:

    * ``cycle(frames)``: one control cycle's frames (``(arbitration_id, data)`` or
      ``(arbitration_id, data, is_remote)``, or ``drivers.protocols.base.Frame``); returns the
      replies (``Out``) answered from the state at the start of the cycle, then simulates one
      period with the commands received. Every protocol, the codec's bytes both ways.
    * ``enable()`` once, then ``step(commands)``: joint-side ``JointCommand`` per joint in, one
      ``JointState`` per joint out (the reply to this cycle's command, as ``MotorBus.cycle``
      reports it), then one period simulated. MIT joints only. No bytes: the values pass
      through the codec's quantisation (``mit.wire_command`` / ``mit.wire_reply``, equal to
      decoding the frames) and the drivers' ``JointMap``, so a sweep sees what the host would.
      Dropped replies (``drop``, ``silent`` faults) leave the joint's state stale
      (``fresh=False``, the last values); ``delay`` needs ``cycle`` (a late frame is bus timing).
    """

    def __init__(self, cfg: Config, *, channel_map: dict[str, str] | None = None,
                 faults: Iterable[Fault | str] = (), truth_log=None) -> None:
        self.emulator = Emulator(cfg, channel_map=channel_map, lockstep=False, faults=faults,
                                 truth_log=truth_log)
        self._joints: list[tuple] | None = None
        self._reply_faults = False
        self._last: list[JointState] = []

    @property
    def t_s(self) -> float:
        return self.emulator.t_s

    @property
    def finished(self) -> bool:
        return self.emulator.finished

    def cycle(self, frames: Iterable, channel: str | None = None) -> list[Out]:
        emu = self.emulator
        out: list[Out] = []
        for f in frames:
            remote = bool(f[2]) if len(f) > 2 else False
            out.extend(emu.handle(f[0], f[1], channel=channel, is_remote=remote))
        out.extend(emu.advance())
        return out

    # --- joint side, no bytes ---------------------------------------------------------------

    def _joint_maps(self) -> list[tuple]:
        """Per joint (device, JointMap, MitRanges), checked once."""
        if self._joints is None:
            emu = self.emulator
            for d in emu.devices:
                if d.protocol != "mit":
                    raise ValueError(f"joint {d.joint!r} speaks {d.protocol}: Offline.step drives "
                                     f"MIT joints only (use Offline.cycle with its frames)")
            faults = emu.faults
            if faults and faults.has("delay"):
                raise ValueError("fault 'delay' is bus timing: use Offline.cycle, not Offline.step")
            self._reply_faults = bool(faults) and (faults.has("drop") or faults.has("silent"))
            self._joints = [(d, JointMap(d.spec), d.ranges) for d in emu.devices]
            nan = float("nan")
            self._last = [JointState(nan, nan, nan, None, None, math.inf, False)
                          for _ in emu.devices]
        return self._joints

    def _special(self, kind) -> None:
        emu = self.emulator
        for d in emu.devices:
            emu.handle(d.spec.motor_id, kind.frame, channel=d.channel)

    def enable(self) -> None:
        """Enter motor mode on every motor (the frame each driver gets from ``MotorBus``)."""
        self._joint_maps()
        self._special(mit.Special.ENTER_MOTOR_MODE)

    def disable(self) -> None:
        """Exit motor mode on every motor."""
        self._joint_maps()
        self._special(mit.Special.EXIT_MOTOR_MODE)

    def step(self, commands: Sequence[JointCommand]) -> list[JointState]:
        """One control period: the commands (joint order) in, the replies' joint states out."""
        joints = self._joints or self._joint_maps()
        if len(commands) != len(joints):
            raise ValueError(f"Offline.step needs {len(joints)} commands (joints "
                             f"{[j[0].joint for j in joints]}), got {len(commands)}")
        emu = self.emulator
        t, stats = emu.t_s, emu.stats
        faults = emu.faults if self._reply_faults else None
        wire_command, wire_reply = mit.wire_command, mit.wire_reply
        out = []
        for i, ((d, jm, r), c) in enumerate(zip(joints, commands)):
            d.command_in(t, *wire_command(*jm.to_motor(c.q_d_rad, c.qdot_d_rad_s, c.kp_Nm_per_rad,
                                                       c.kd_Nm_s_per_rad, c.tau_ff_Nm), r))
            if faults is not None and faults.reply_fate(d.joint, t) is None:
                stats.dropped += 1
                last = self._last[i]
                out.append(last._replace(age_s=last.age_s + emu.period_s, fresh=False))
                continue
            stats.replies_out += 1
            q, qdot, tau = jm.to_joint(*wire_reply(*d.reading(), r))
            out.append(JointState(q, qdot, tau, d.temperature_C, d.error, 0.0, True))
        stats.frames_in += len(out)
        self._last = out
        emu.advance()
        return out

    def close(self) -> None:
        self.emulator.close()

    def __enter__(self) -> "Offline":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SimBus(can.BusABC):
    """A python-can bus whose other end is an in-process ``Emulator`` (lockstep).

    ``send`` hands the frame to ``emulator.handle`` at once and queues the replies for this
    channel; ``recv`` returns them (it never waits: nothing arrives later). Use it through the
    drivers' seam: ``MotorBus(specs, interface="sim", bus_factory=SimBus.factory(emulator))``.
    """

    def __init__(self, channel: str, emulator: Emulator, **kwargs: Any) -> None:
        self.channel = channel
        self.channel_info = f"sim_backend emulator, channel {channel}"
        self.emulator = emulator
        self._rx: collections.deque[can.Message] = collections.deque()
        super().__init__(channel=channel, **{k: v for k, v in kwargs.items()
                                             if k in ("can_filters",)})
        peers = getattr(emulator, "_sim_buses", None)
        if peers is None:
            peers = emulator._sim_buses = {}
        peers[channel] = self

    @staticmethod
    def factory(emulator: Emulator) -> Callable[..., "SimBus"]:
        def make(channel: str, **kwargs: Any) -> SimBus:
            kwargs.pop("interface", None)
            return SimBus(channel, emulator, **kwargs)
        return make

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._deliver(self.emulator.handle(msg.arbitration_id, bytes(msg.data), channel=self.channel,
                                           is_remote=msg.is_remote_frame))

    def _deliver(self, out: list[Out]) -> None:
        peers = self.emulator._sim_buses
        for f in out:
            bus = peers.get(f.channel)
            if bus is not None:
                bus._rx.append(f)

    def _recv_internal(self, timeout: float | None):
        if self._rx:
            f = self._rx.popleft()
            fd = self.emulator.sends_fd(f)
            return can.Message(arbitration_id=f.arbitration_id, data=f.data,
                               is_extended_id=f.arbitration_id > 0x7FF, is_fd=fd, bitrate_switch=fd,
                               channel=f.channel, timestamp=self.emulator.t_s), False
        return None, False

    def frame_io(self) -> "SimIO":
        """The drivers' control-cycle frames straight to ``handle`` (drivers.rawio.frame_io):
        no ``can.Message`` either way."""
        return SimIO(self)

    def shutdown(self) -> None:
        peers = getattr(self.emulator, "_sim_buses", {})
        if peers.get(self.channel) is self:
            del peers[self.channel]
        super().shutdown()


class SimIO(FrameIO):
    """``drivers.rawio``'s frame calls on a SimBus: frames to the emulator, its replies back."""

    kind = "sim-raw"

    def __init__(self, bus: SimBus) -> None:
        super().__init__(bus)
        self._handle = bus.emulator.handle
        self._channel = bus.channel
        self._rx = bus._rx
        self._deliver = bus._deliver

    def send(self, f, timeout: float | None) -> None:
        self._deliver(self._handle(f.arbitration_id, f.data, channel=self._channel, is_remote=f.is_remote))

    def recv(self, timeout: float):
        if self._rx:
            return self._rx.popleft()   # an Out: the received frame's fields (RawFrame's)
        return None


# --- python-can transport ------------------------------------------------------------------

@dataclass
class RunReport:
    mode: str
    emulated_s: float
    wall_s: float
    real_time_factor: float
    overruns: int
    max_lag_s: float
    send_errors: int
    ignored_frames: int          # extended, error or FD frames: not for these drivers
    recv_errors: int = 0
    stats: dict = field(default_factory=dict)
    end_reason: str = ""

    def line(self) -> str:
        s = self.stats
        return (f"emulated {self.emulated_s:.3f} s in {self.wall_s:.3f} s wall ({self.mode}): "
                f"real-time factor {self.real_time_factor:.3f}, {self.overruns} overruns "
                f"(max lag {self.max_lag_s * 1e3:.2f} ms); frames in {s.get('frames_in', 0)}, "
                f"replies {s.get('replies_out', 0)}, dropped {s.get('dropped', 0)}, "
                f"delayed {s.get('delayed', 0)}, unknown id {s.get('unknown_id', 0)}, "
                f"malformed {s.get('malformed', 0)}, send errors {self.send_errors}, "
                f"receive errors {self.recv_errors}; {bus_text(s)}; "
                f"ended: {self.end_reason}")


def fine_timer_slack() -> None:
    """Let Linux wake this thread within 1 us of its timeout instead of its timer slack (default
    50 us): replies are due 0.1-0.3 ms after their commands. Measured here: a 200 us select()
    woke 79 us late (median) at the default, 29 us at 1 us. Elsewhere: nothing."""
    try:
        ctypes.CDLL(None).prctl(29, 1000, 0, 0, 0)   # PR_SET_TIMERSLACK, in ns
    except (OSError, AttributeError):
        pass


def bus_text(stats: dict) -> str:
    """The bus figures of ``EmulatorStats`` (as a dict), in words."""
    us = lambda x: f"{x * 1e6:.0f} us"  # noqa: E731
    load = ", ".join(f"{ch} {x:.1%}" for ch, x in stats.get("bus_load", {}).items())
    text = f"bus load {load or '-'}"
    if stats.get("reply_latency_p50_s") is not None:
        text += (f", reply latency p50 {us(stats['reply_latency_p50_s'])} "
                 f"(max {us(stats['reply_latency_max_s'])})")
    if stats.get("send_late_p50_s") is not None:
        text += (f", sent after the wire's time by p50 {us(stats['send_late_p50_s'])} "
                 f"(max {us(stats['send_late_max_s'])})")
    return text


class BusServer:
    """Serve an ``Emulator`` on python-can buses (one per channel of its joint map).

    Real time, a reply is sent at its departure time on the wire (often 0.1-0.3 ms after its
    command). Where every bus has a socket (``fileno``: socketcan, local, udp_multicast) one
    thread waits on all of them and on the clock at once (``selectors``): the next frame, the
    next departure or the next period, whichever comes first. No thread hands the GIL to
    another: with a receive thread per bus and a clock thread, 12 motors on 4 buses took about
    2 ms to answer, each wake-up waiting its turn for the interpreter. Buses without a socket
    (python-can's ``virtual``), and lockstep, keep a receive thread per bus.
    """

    def __init__(self, emulator: Emulator, interface: str = "socketcan", *,
                 realtime: bool | None = None, bitrate: int | None = None,
                 bus_factory: Callable[..., can.BusABC] | None = None, **bus_kwargs: Any) -> None:
        self.emulator = emulator
        self.interface = interface
        self.realtime = (not emulator.lockstep) if realtime is None else realtime
        if self.realtime == emulator.lockstep:
            raise ValueError("a real-time server needs an Emulator with lockstep=False, and a "
                             "lockstep server one with lockstep=True")
        self.bitrate = bitrate
        emulator.use_bus(bitrate, timed=self.realtime)
        self.bus_factory = bus_factory or can.Bus
        self.bus_kwargs = bus_kwargs
        self.buses: dict[str, can.BusABC] = {}
        self._ios: dict[str, FrameIO] = {}   # per channel: frames without can.Message (drivers.rawio)
        self._lag = (0, 0.0)
        self.lock = threading.Lock()
        self.stop_event = threading.Event()
        self.send_errors = 0
        self.recv_errors = 0
        self.last_recv_error: str | None = None
        self.ignored = 0
        self.end_reason = ""
        self._t0 = 0.0
        self._threads: list[threading.Thread] = []
        self.error: BaseException | None = None

    def open(self) -> None:
        for ch in self.emulator.channels:
            kw = dict(self.bus_kwargs)
            kw.update(interface=self.interface, channel=ch, receive_own_messages=False)
            if self.bitrate is not None:
                kw["bitrate"] = self.bitrate
            if ch in self.emulator.fd_channels:
                kw.setdefault("fd", True)
            try:
                self.buses[ch] = self.bus_factory(**kw)
                self._ios[ch] = frame_io(self.buses[ch])
            except (can.CanError, OSError, ValueError, ImportError) as e:
                self.close()
                from drivers.errors import BusFault
                raise BusFault(f"cannot open {self.interface} bus: {e}", ch) from e
            except BaseException:
                self.close()
                raise

    def close(self) -> None:
        for bus in self.buses.values():
            try:
                bus.shutdown()
            except Exception:
                pass
        self.buses.clear()
        self._ios.clear()

    def _now(self) -> float:
        return time.monotonic() - self._t0

    def _send(self, frames: Sequence[Out]) -> None:
        ios = self._ios
        for f in frames:
            io = ios.get(f.channel)
            if io is None:
                continue
            try:
                io.send(Frame(f.arbitration_id, f.data, fd=self.emulator.sends_fd(f)), None)
            except (can.CanError, OSError):
                self.send_errors += 1   # a reply lost on the wire, as a real driver's would be

    def _receive(self, channel: str, bus: can.BusABC) -> None:
        emu, lock = self.emulator, self.lock
        realtime = self.realtime
        if realtime:
            fine_timer_slack()
        try:
            while not self.stop_event.is_set():
                timeout = 0.05
                if realtime:   # wake for the next departure too
                    with lock:
                        nxt = emu.next_due_s()
                    if nxt is not None:
                        timeout = min(timeout, max(0.0, nxt - self._now()))
                try:
                    msg = bus.recv(timeout=timeout)
                except (can.CanError, OSError) as e:
                    # an interface taken down (or bus-off): a real driver just hears nothing;
                    # keep listening, the link may come back
                    self.recv_errors += 1
                    self.last_recv_error = str(e)
                    self.stop_event.wait(0.01)
                    continue
                if msg is not None and not emu.hears(msg, channel):
                    self.ignored += 1
                    msg = None
                if msg is None and not realtime:
                    continue
                with lock:
                    if emu.finished:
                        continue
                    out = [] if msg is None else emu.handle(
                        msg.arbitration_id, msg.data, channel=channel,
                        is_remote=msg.is_remote_frame, t_now_s=self._now() if realtime else None)
                    if realtime:
                        out += emu.due(self._now())
                    self._send(out)
                    if emu.finished:
                        self.end_reason = f"exit fault at t = {emu.t_s:.3f} s"
                        self.stop_event.set()
        except BaseException as e:  # noqa: BLE001 - reported by serve()
            self.error = e
            self.stop_event.set()

    def serve(self, duration_s: float | None = None, ready: Callable[[], None] | None = None
              ) -> RunReport:
        """Open the buses, answer frames until stopped, the duration (emulated s) or an exit
        fault; then close them. ``ready`` is called once the buses are open."""
        if not self.buses:
            self.open()
        emu = self.emulator
        if self.realtime:
            # A full collection of the start-up heap (Pinocchio, numpy, the codecs) takes 25-29 ms
            # (measured); frozen once before serving, a later one, should it come mid-run, looks
            # only at what the run allocates.
            gc.collect()
            gc.freeze()
        self._t0 = time.monotonic()
        one_thread = self.realtime and self._sockets() is not None
        self._threads = [] if one_thread else [
            threading.Thread(target=self._receive, args=(ch, bus), daemon=True, name=f"emulator-rx-{ch}")
            for ch, bus in self.buses.items()]
        for t in self._threads:
            t.start()
        self._lag = (0, 0.0)    # (periods started more than one late, the longest lag)
        wall0 = time.monotonic()
        try:
            if ready is not None:
                ready()
            if one_thread:
                self._events(duration_s)
            elif self.realtime:
                self._clock(duration_s)
            else:
                while not self.stop_event.wait(0.02):
                    if duration_s is not None and emu.t_s >= duration_s - 1e-9:
                        self.end_reason = f"duration {duration_s:g} s"
                        break
        except KeyboardInterrupt:
            self.end_reason = "interrupted"
        finally:
            self.stop_event.set()
            for t in self._threads:
                t.join(timeout=2.0)
            self.close()
            emu.close()
        wall = time.monotonic() - wall0
        if self.error is not None:
            raise self.error
        if not self.end_reason:
            self.end_reason = "stopped"
        overruns, max_lag = self._lag   # (SIGTERM ends the clock loop by an exception)
        return RunReport("realtime" if self.realtime else "lockstep", emu.t_s, wall,
                         emu.t_s / wall if wall > 0 else 0.0, overruns, max_lag, self.send_errors,
                         self.ignored, self.recv_errors, asdict(emu.bus_stats()), self.end_reason)

    def _sockets(self) -> dict[int, tuple[str, can.BusABC]] | None:
        """fd -> (channel, bus) when every bus has a socket to wait on, else None."""
        fds = {}
        for ch, bus in self.buses.items():
            try:
                fd = bus.fileno()
            except (NotImplementedError, AttributeError, OSError, ValueError):
                return None
            if not isinstance(fd, int) or fd < 0:
                return None
            fds[fd] = (ch, bus)
        return fds

    def _events(self, duration_s: float | None) -> None:
        """Real time, one thread: frames, departures and periods from one wait (selectors)."""
        emu = self.emulator
        period = emu.period_s
        k = 0
        sel = selectors.SelectSelector()   # select(): microseconds; epoll and poll wait whole ms
        resting: dict[int, float] = {}      # fd -> when to listen again (after a receive error)
        sockets = self._sockets()
        for fd, chan_bus in sockets.items():
            sel.register(fd, selectors.EVENT_READ, chan_bus)
        fine_timer_slack()
        now_fn, send = self._now, self._send
        try:
            while not self.stop_event.is_set():
                now = now_fn()
                target = (k + 1) * period
                if now >= target:                       # the period is over: physics
                    k += 1
                    if self._period(now, target, duration_s):
                        break
                    continue
                for fd, t_back in list(resting.items()):
                    if now >= t_back:
                        del resting[fd]
                        sel.register(fd, selectors.EVENT_READ, sockets[fd])
                nxt = emu.next_due_s()
                wake = target if nxt is None or nxt >= target else nxt
                if resting:
                    wake = min(wake, min(resting.values()))
                for key, _ in sel.select(max(0.0, wake - now)):
                    channel, bus = key.data
                    if not self._drain(channel, bus):   # the interface went down: rest it
                        sel.unregister(key.fd)
                        resting[key.fd] = now_fn() + 0.01
                    if emu.finished:
                        self.end_reason = f"exit fault at t = {emu.t_s:.3f} s"
                        self.stop_event.set()
                        break
                if nxt is not None:
                    send(emu.due(now_fn()))
        finally:
            sel.close()

    def _drain(self, channel: str, bus: can.BusABC) -> bool:
        """Every frame waiting on one bus, answered; False on a receive error (as a real driver
        on a link gone down: it hears nothing, the link may come back)."""
        emu = self.emulator
        recv = self._ios[channel].recv
        while True:
            try:
                msg = recv(0.0)
            except (can.CanError, OSError) as e:
                self.recv_errors += 1
                self.last_recv_error = str(e)
                return False
            if msg is None:
                return True
            if not emu.hears(msg, channel):
                self.ignored += 1
                continue
            if emu.finished:
                return True
            self._send(emu.handle(msg.arbitration_id, msg.data, channel=channel,
                                  is_remote=msg.is_remote_frame, t_now_s=self._now()))

    def _clock(self, duration_s: float | None) -> None:
        """Real time: advance one period per wall-clock period; catch up when late."""
        emu, lock = self.emulator, self.lock
        period = emu.period_s
        k = 0
        fine_timer_slack()
        while not self.stop_event.is_set():
            target = (k + 1) * period
            now = self._now()
            if now < target:
                with lock:
                    nxt = emu.next_due_s()
                wake = target if nxt is None or nxt >= target else max(nxt, now)
                if wake > now:
                    time.sleep(wake - now)
                if nxt is not None:
                    with lock:
                        self._send(emu.due(self._now()))
                continue
            k += 1
            with lock:
                if self._period(now, target, duration_s):
                    break

    def _period(self, now: float, target: float, duration_s: float | None) -> bool:
        """Real time: the physics of the period that ended at ``target`` (now ``now``): its lag
        kept for the report (however the run ends), the frames the wire delivered before its
        end, the period's own. True when the run is over (an exit fault, the duration)."""
        emu = self.emulator
        overruns, max_lag = self._lag
        lag = now - target
        self._lag = (overruns + (lag > emu.period_s), max(max_lag, lag))
        self._send(emu.due(now))
        self._send(emu.advance())
        self._send(emu.due(self._now()))
        if emu.finished:
            self.end_reason = f"exit fault at t = {emu.t_s:.3f} s"
            return True
        if duration_s is not None and emu.t_s >= duration_s - 1e-9:
            self.end_reason = f"duration {duration_s:g} s"
            return True
        return False

    def stop(self) -> None:
        self.stop_event.set()


class EmulatorThread:
    """A ``BusServer`` in a background thread: the emulated leg for a controller test.

    ::

        with EmulatorThread(cfg, interface="virtual", channel_map={"can0": "t-123"}) as emu:
            ... the controller opens can.Bus(interface="virtual", channel="t-123") ...
        emu.report   # RunReport, after the block

    ``start()`` returns once the buses are open (ready means listening). ``emulator`` is there
    for the test's own assertions (truth), never for the controller under test.
    """

    def __init__(self, cfg: Config, *, interface: str = "virtual",
                 channel_map: dict[str, str] | None = None, lockstep: bool = True,
                 faults: Iterable[Fault | str] = (), truth_log=None,
                 duration_s: float | None = None, **bus_kwargs: Any) -> None:
        self.emulator = Emulator(cfg, channel_map=channel_map, lockstep=lockstep, faults=faults,
                                 truth_log=truth_log)
        self.server = BusServer(self.emulator, interface, realtime=not lockstep, **bus_kwargs)
        self.duration_s = duration_s
        self.report: RunReport | None = None
        self._ready = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    @property
    def channels(self) -> tuple[str, ...]:
        return self.emulator.channels

    def _run(self) -> None:
        try:
            self.report = self.server.serve(self.duration_s, ready=self._ready.set)
        except BaseException as e:  # noqa: BLE001 - re-raised by start()/stop()
            self._error = e
            self._ready.set()

    def start(self, timeout_s: float = 10.0) -> "EmulatorThread":
        self._thread = threading.Thread(target=self._run, daemon=True, name="emulator")
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise TimeoutError(f"the emulator did not open its buses within {timeout_s} s")
        if self._error is not None:
            raise self._error
        return self

    def stop(self, timeout_s: float = 10.0) -> RunReport | None:
        self.server.stop()
        if self._thread is not None:
            self._thread.join(timeout_s)
        if self._error is not None:
            raise self._error
        return self.report

    def __enter__(self) -> "EmulatorThread":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
