"""The fault matrix (issue 8): each fault injected during a hop; its detection and the safe
stop, measured on the bus.

    hil faults [--quick] [--json] [--markdown] [--vcan CHANNEL] [--out DIR]

Every case runs the real controller (``hil.run.run_hop``) against the emulated leg
(``sim_backend``) over a python-can bus, and records every frame on that bus with a third node,
the tap (``BusTap``: a bus opened on the same channel before the two others). The figures come
from the tap's recording and the telemetry read back from its file, never from what the
controller says about itself:

  detected after  control cycles from the first one in which the fault shows to the one in which
                  the controller detects it (its telemetry fault row), both counted: 1 = in the
                  same cycle. "Shows": on the bus, the first reply missing, carrying an error code
                  or a position outside the soft limits; for a fault injected into the controller
                  (exception, signal), the cycle it is injected in; for a command outside the
                  limits and a CAN error frame, the cycle in which it would reach the motors / is
                  on the bus when the cycle starts.
  damped after    cycles from the detection to the one by which every motor had received a damping
                  frame (kp = 0, kd > 0, t_ff = 0, v = 0), counted on the bus; 0 = in place of the
                  refused command of the detection cycle. After it a motor receives nothing but
                  damping, then exit-motor-mode (disable), possibly re-sent, as its last frames:
                  checked per motor.
  hold            the damping's duration before the disable, from the frames' own timestamps:
                  the first damping frame to the first disable frame (the hop holds it
                  control.safe_stop_damp_s, re-sent every SafetyConfig.damp_resend_s). Wall time,
                  reported; tests check only that it is not shorter than the configured hold.
  acknowledged    whether every motor replied during its damping and after its disable, seen on
                  the bus; it must agree with the controller's own stop report (MotorBus
                  .stop_report, in the summary's safe_stop), which names the motors that did not.
  rows lost       cycles before the detection with no telemetry row. The log is read back with
                  ``hil.telemetry.read_log`` and must end with the fault row and its reason.

Cycles on the bus: the controller sends one frame per motor per cycle (MIT protocol), so the
tap cuts the frames into rounds where a motor is addressed a second time; the rounds before the
first command with a gain or a torque belong to ``enable()``; loop cycle c >= 1 is the round
``first command round + c - 1`` (cycle 0 works on the replies to enable).

In-process cases (``transport == "virtual"``) run the emulator in a thread (``EmulatorThread``,
lockstep) on a unique python-can ``virtual`` channel; they are what the fast tests and
``hil faults`` run; the thread is passed in (``hil.commands.faults.emulated_leg``), so this module
does not import the emulator. The emulated leg is the controller's mirror (``hil emulate --mirror``): the
matrix measures the controller's detection and stop on the leg it was designed for, with its
timings (FIRST_DESCENT_S, the hooks' cycles) those of that leg; the leg as built is the hop's
acceptance (tests/hop/test_hop_built_plant.py). The ``vcan`` cases need separate processes and a kernel bus (``hil emulate``
and ``hil hop`` on SocketCAN): the interface going away, the emulator killed, SIGINT and SIGTERM
from outside. ``hil faults --vcan vcan0`` runs them too (root for ``ip link``), as do the tests
in tests/vcan/test_faults_vcan.py. A fault injected into the controller goes through
``run_hop``'s documented ``fault_hook`` seam.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import can

from drivers.motor import JointMap, MotorSpec
from drivers.protocols import mit
from drivers.rawio import big_receive_buffer

# The lockstep run from the emulator's start pose (hil demo prints it): the bring-up (move
# min_move_s 1 s, reach 0.19 s, load 1.5 s, lift 1.13 s, stand up 1 s) reaches the first descent
# at 4.821 s, the push 0.444 s later. tests/faults checks that the hook's cycle falls in the push.
FIRST_DESCENT_S = 4.821
HOOK_CYCLE = round((FIRST_DESCENT_S + 0.7) * 1000)    # the push: the knee near its peak torque (about 640 N*m)
FAULT_T_S = round(FIRST_DESCENT_S + 0.7, 3)           # emulated time of the emulator's faults (lockstep: cycle + 2)
RIDE_T_S = round(FIRST_DESCENT_S - 0.5, 3)            # small losses start in the first stand and last to the end
MATRIX_REPLY_TIMEOUT_S = 0.01  # lockstep: a lost reply costs this, not LOCKSTEP_REPLY_TIMEOUT_S
VCAN_REPLY_TIMEOUT_S = 0.25  # processes on vcan0 (user-mode Linux is slow)
VCAN_ACTION_CYCLE = round((FIRST_DESCENT_S + 0.2) * 1000)   # the vcan cases act in the descent (about 300 N*m at the knee)


# --- the cases ------------------------------------------------------------------------------

@dataclass(frozen=True)
class Case:
    """One row of the matrix."""

    key: str
    fault: str                              # what the row says
    faults: tuple[str, ...] = ()            # the emulator's --fault specs
    hook: str | None = None                 # injected into the controller: raise, limit,
                                            # sigint, sigterm, error-frame (the tap sends one)
    soft_limit: tuple[str, str, float] | None = None  # (joint, q_min_rad|q_max_rad|
                                            # qdot_max_rad_s, value): the controller's config variant
    expect: str = "stop"                    # "stop", "ride" (through, counted) or "any"
                                            # (what happens is documented, either is checked)
    expect_fault: tuple[str, ...] = ()      # the exception class names accepted
    onset: str = "reply"                    # how the fault shows: reply (missing), error,
                                            # soft-limit, overspeed, injected, action (vcan: when the test
                                            # acted), silence (the last cycle seen on the bus)
    transport: str = "virtual"              # "virtual" (in-process) or "vcan" (processes)
    action: str | None = None               # vcan: link-down, kill-emulator, sigint, sigterm
    quick: bool = True                      # in `hil faults --quick`
    note: str = ""

    @property
    def starts_s(self) -> float | None:
        """When the first of its emulator faults begins (emulated s: ``kind=value@t[:joint]``)."""
        ts = [float(f.split("@", 1)[1].split(":", 1)[0]) for f in self.faults if "@" in f]
        return min(ts) if ts else None


CASES: tuple[Case, ...] = (
    Case("loss-1", "reply loss 1 %", (f"drop=0.01@{RIDE_T_S}",), expect="ride",
         note="ridden through: the joint keeps its last reading, the Kalman filter predicts, "
              "every loss counted"),
    Case("loss-5", "reply loss 5 %", (f"drop=0.05@{RIDE_T_S}",), expect="ride", quick=False,
         note="ridden through: under 10 % of any 200-cycle window"),
    Case("loss-20", "reply loss 20 %", (f"drop=0.2@{FAULT_T_S}",), expect_fault=("LinkFault",)),
    Case("delay-20ms", "replies delayed 20 ms (beyond the deadline and the watchdog)",
         (f"delay=0.02@{FAULT_T_S}",), expect_fault=("WatchdogFault",)),
    Case("delay-5ms", "replies delayed 5 ms (beyond the deadline, within the watchdog)",
         (f"delay=0.005@{FAULT_T_S}",), expect="ride", quick=False,
         note="not seen as a delay: 5 replies per joint lost, then every reply 5 cycles old (MIT "
              "replies carry no sequence number); the hop goes on, on stale data: its references "
              "are kept inside the limits (joint speeds scaled, feed-forward saturated)"),
    Case("bus-off", "bus-off: the emulator stops replying", (f"silent@{FAULT_T_S}",),
         expect_fault=("WatchdogFault",)),
    Case("error-frame", "CAN error frame: bus-off (from another node)", hook="error-frame",
         expect_fault=("BusFault",), onset="injected"),
    Case("overtemp", "motor error code: over-temperature (knee)",
         (f"error=overtemp@{FAULT_T_S}:knee",), expect_fault=("MotorErrorFault",), onset="error"),
    Case("soft-limit", "soft-limit crossing (knee q_min 0.80 rad, crossed at lift-off)",
         soft_limit=("knee", "q_min_rad", 0.80), expect_fault=("SoftLimitFault",),
         onset="soft-limit"),
    Case("overspeed", "measured joint speed beyond 1.2 x qdot_max (knee qdot_max 6 rad/s)",
         soft_limit=("knee", "qdot_max_rad_s", 6.0), expect_fault=("OverspeedFault",),
         onset="overspeed",
         note="a drive's overspeed trip (ODrive: vel_limit x vel_limit_tolerance), on the host: "
              "control.overspeed_tolerance"),
    Case("exception", "exception inside the controller", hook="raise",
         expect_fault=("RuntimeError",), onset="injected"),
    Case("limit", "command outside the limits (knee t_ff 1.5 x tau_max)", hook="limit",
         expect_fault=("LimitFault",), onset="injected",
         note="refused before any frame of the cycle goes out"),
    Case("sigint", "SIGINT to the controller (in-process)", hook="sigint",
         expect_fault=("KeyboardInterrupt",), onset="injected"),
    Case("sigterm", "SIGTERM to the controller (in-process)", hook="sigterm",
         expect_fault=("Terminated",), onset="injected"),
    Case("vcan-down", "the bus interface going away (ip link set down)", transport="vcan",
         action="link-down", expect_fault=("BusFault",), onset="silence",
         note="nothing can reach the motors any more: the safe stop's frames fail "
              "(close_errors); only the drivers' own timeout can act"),
    Case("emulator-killed", "the emulator process killed (SIGKILL)", transport="vcan",
         action="kill-emulator", expect_fault=("WatchdogFault",), onset="reply"),
    Case("vcan-sigint", "SIGINT to the controller process", transport="vcan", action="sigint",
         expect_fault=("KeyboardInterrupt",), onset="action"),
    Case("vcan-sigterm", "SIGTERM to the controller process", transport="vcan",
         action="sigterm", expect_fault=("Terminated",), onset="action"),
)


def case(key: str) -> Case:
    for c in CASES:
        if c.key == key:
            return c
    raise KeyError(f"no fault case {key!r}; known: {', '.join(c.key for c in CASES)}")


# --- the tap: a third node on the bus -------------------------------------------------------

@dataclass(frozen=True)
class Seen:
    """One frame on the bus, as the tap saw it (t: time.monotonic() when received)."""

    t: float
    channel: str
    arbitration_id: int
    data: bytes
    is_error: bool = False
    is_remote: bool = False
    is_extended: bool = False
    by_tap: bool = False          # a frame the tap itself sent (error-frame injection)
    ts: float = math.nan          # the frame's own timestamp (SocketCAN: the kernel's, time.time();
                                  # virtual: when it was sent)


class BusTap:
    """Records every frame on one or more channels (one bus per channel, one thread each).

    Open it BEFORE the controller and the emulator on a ``virtual`` channel: python-can's
    virtual bus hands a frame to the receivers in the order they joined, so the tap then sees
    every frame before anyone can answer it. On SocketCAN every socket sees every frame.
    ``commands_to(channel, motor_id)`` counts the frames sent to one motor so far (live)."""

    def __init__(self, interface: str, channels: Sequence[str], **bus_kwargs: Any) -> None:
        self.interface = interface
        self.channels = list(dict.fromkeys(channels))
        self.bus_kwargs = bus_kwargs
        self.frames: list[Seen] = []
        self.errors: list[str] = []
        self._buses: dict[str, can.BusABC] = {}
        self._threads: list[threading.Thread] = []
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._count: dict[tuple[str, int], int] = {}
        self.receive_buffer_bytes: dict[str, int | None] = {}   # per channel, as the kernel granted

    def start(self) -> "BusTap":
        for ch in self.channels:
            self._buses[ch] = bus = can.Bus(interface=self.interface, channel=ch,
                                            receive_own_messages=False, **self.bus_kwargs)
            # a tap that falls behind for a while (a loaded one-CPU guest) must not lose frames, or the
            # rounds it cuts them into are wrong
            self.receive_buffer_bytes[ch] = big_receive_buffer(bus)
        for ch, bus in self._buses.items():
            th = threading.Thread(target=self._run, args=(ch, bus), daemon=True, name=f"tap-{ch}")
            th.start()
            self._threads.append(th)
        return self

    def _run(self, channel: str, bus: can.BusABC) -> None:
        while not self._stop.is_set():
            try:
                msg = bus.recv(0.05)
            except (can.CanError, OSError) as e:  # e.g. the link went down: keep listening
                self.errors.append(f"{channel}: {e}")
                time.sleep(0.01)
                continue
            if msg is not None:
                self._record(channel, msg)

    def _record(self, channel: str, msg: can.Message) -> None:
        seen = Seen(time.monotonic(), channel, msg.arbitration_id, bytes(msg.data),
                    msg.is_error_frame, msg.is_remote_frame, msg.is_extended_id, ts=msg.timestamp)
        with self._lock:
            self.frames.append(seen)
            key = (channel, msg.arbitration_id)
            self._count[key] = self._count.get(key, 0) + 1

    def commands_to(self, channel: str, motor_id: int) -> int:
        with self._lock:
            return self._count.get((channel, motor_id), 0)

    def send_error_frame(self, channel: str | None = None, error_class: int = 0x040) -> None:
        """Put a CAN error frame on the bus (default class: bus-off), as a controller or a
        transceiver reports it; recorded in ``frames`` as sent by the tap."""
        ch = channel or self.channels[0]
        msg = can.Message(arbitration_id=error_class, is_error_frame=True, is_extended_id=False,
                          data=bytes(8))
        with self._lock:
            self.frames.append(Seen(time.monotonic(), ch, error_class, bytes(8), True, by_tap=True))
        self._buses[ch].send(msg)

    def caught_up(self, quiet_s: float = 0.03, at_most_s: float = 2.0) -> tuple[int, bool]:
        """Wait until the tap has read everything the kernel queued for it (a non-consuming peek
        at each of its sockets finds nothing) and has seen no new frame for quiet_s, at most
        at_most_s (below the vcan cases' watchdog: 10 reply timeouts of 0.25 s). (frames seen,
        caught up). In the one-CPU guest the tap's thread can be a few hundred frames behind."""
        socks = [getattr(b, "socket", None) for b in self._buses.values()]

        def queued() -> bool:
            for sock in socks:
                if sock is None:
                    continue
                try:
                    sock.recv(64, socket.MSG_PEEK | socket.MSG_DONTWAIT)
                    return True
                except OSError:          # BlockingIOError among them: nothing queued there
                    continue
            return False

        n, since, end = len(self.frames), time.monotonic(), time.monotonic() + at_most_s
        while time.monotonic() < end:
            time.sleep(0.003)
            m = len(self.frames)
            if m != n or queued():
                n, since = m, time.monotonic()
            elif time.monotonic() - since >= quiet_s:
                return n, True
        return len(self.frames), False

    def stop(self) -> list[Seen]:
        time.sleep(0.05)  # let the last frames in
        self._stop.set()
        for th in self._threads:
            th.join(timeout=2.0)
        for ch, bus in self._buses.items():
            try:
                # what is still queued for the tap was on the bus: read it, or the trace is short
                while (msg := bus.recv(0.0)) is not None:
                    self._record(ch, msg)
            except (can.CanError, OSError) as e:
                self.errors.append(f"{ch}: {e}")
            try:
                bus.shutdown()
            except Exception:  # noqa: BLE001 - a tap that cannot close is not a finding
                pass
        with self._lock:
            return list(self.frames)

    def __enter__(self) -> "BusTap":
        return self.start()

    def __exit__(self, *exc) -> None:
        if not self._stop.is_set():
            self.stop()


# --- reading the bus ------------------------------------------------------------------------

@dataclass
class Round:
    """One control cycle's worth of frames: what each motor was sent, what it answered."""

    index: int
    ts: float = math.nan          # the first frame's own timestamp
    sent: dict[str, list[tuple[str, float]]] = field(default_factory=dict)   # joint -> (kind, t):
                                  # t is the frame's own timestamp where it has one, else the tap's
    replies: dict[str, list[mit.MitReply]] = field(default_factory=dict)
    injected: list[Seen] = field(default_factory=list)   # error frames, strangers

    def kinds(self, joint: str) -> list[str]:
        return [k for k, _ in self.sent.get(joint, [])]


def frame_kind(data: bytes, ranges: mit.MitRanges) -> str:
    """What one MIT command frame does: command, damping, hold (zero gains), enter, disable,
    zero, clear, or malformed."""
    try:
        cmd = mit.decode_command(data, ranges)
    except Exception:  # noqa: BLE001 - FrameError: not 8 bytes
        return "malformed"
    if isinstance(cmd, mit.Special):
        return {mit.Special.ENTER_MOTOR_MODE: "enter", mit.Special.EXIT_MOTOR_MODE: "disable",
                mit.Special.SET_ZERO: "zero", mit.Special.CLEAR_ERROR: "clear"}[cmd]
    zero = lambda x, f: abs(x) <= ranges.step(f)  # noqa: E731 - one quantisation step
    if cmd.kp <= ranges.step("kp") / 2 and zero(cmd.t_ff_Nm, "t_ff"):
        if cmd.kd <= ranges.step("kd") / 2:
            return "hold"
        if zero(cmd.v_des_rad_s, "v_des"):
            return "damping"
    return "command"


class BusTrace:
    """The tap's frames cut into rounds (see the module doc), for MIT motors."""

    def __init__(self, frames: Sequence[Seen], specs: Sequence[MotorSpec]) -> None:
        self.specs = list(specs)
        bad = [s.joint for s in self.specs if s.protocol != "mit"]
        if bad:
            raise ValueError(f"the fault matrix reads MIT frames only; joints {bad} are not MIT")
        opts = {s.joint: mit.spec_options(s) for s in self.specs}   # ranges, layout (checked)
        self.by_cmd = {(s.channel, s.motor_id): s for s in self.specs}
        self.by_reply = {(s.channel, s.master_id,
                          s.motor_id & (0x0F if opts[s.joint].layout is mit.ReplyLayout.DAMIAO else 0xFF)): s
                         for s in self.specs}
        self.jmap = {s.joint: JointMap(s) for s in self.specs}
        self.rounds: list[Round] = []
        self.times: list[float] = [f.t for f in frames]
        self.last_t = frames[-1].t if frames else math.nan
        self.events: list[tuple[str, str]] = []   # in bus order: (joint, frame kind or "reply")
        cur: Round | None = None
        for f in frames:
            if f.is_error or f.is_extended or f.is_remote:
                (cur or self._new()).injected.append(f)
                continue
            spec = self.by_cmd.get((f.channel, f.arbitration_id))
            if spec is not None:
                if cur is None or spec.joint in cur.sent:
                    cur = self._new()
                    cur.ts = f.ts
                kind = frame_kind(f.data, opts[spec.joint].ranges)
                cur.sent.setdefault(spec.joint, []).append((kind, f.ts if math.isfinite(f.ts) else f.t))
                self.events.append((spec.joint, kind))
                continue
            if f.data:
                mask = 0xFF
                spec = self.by_reply.get((f.channel, f.arbitration_id, f.data[0] & mask)) or \
                    self.by_reply.get((f.channel, f.arbitration_id, f.data[0] & 0x0F))
            if spec is not None and cur is not None:
                try:
                    o = opts[spec.joint]
                    r = mit.decode_reply(f.data, o.ranges, o.layout, f.arbitration_id)
                except Exception:  # noqa: BLE001 - a malformed reply is a stranger here
                    cur.injected.append(f)
                    continue
                cur.replies.setdefault(spec.joint, []).append(r)
                self.events.append((spec.joint, "reply"))
            elif cur is not None:
                cur.injected.append(f)
        cmd_rounds = [r.index for r in self.rounds if any("command" in r.kinds(j) for j in r.sent)]
        self.first_command = cmd_rounds[0] if cmd_rounds else None
        self.last_command = cmd_rounds[-1] if cmd_rounds else None

    def _new(self) -> Round:
        r = Round(len(self.rounds))
        self.rounds.append(r)
        return r

    # cycles <-> rounds
    def replies_seen(self) -> dict[str, int]:
        """Per joint, the replies on the bus (all of the recording)."""
        n: dict[str, int] = {}
        for joint, kind in self.events:
            if kind == "reply":
                n[joint] = n.get(joint, 0) + 1
        return n

    def cycle_of(self, round_index: int) -> int:
        return round_index - self.first_command + 1

    def round_of(self, cycle: int) -> int:
        return self.first_command + cycle - 1

    def loop_rounds(self) -> list[Round]:
        if self.first_command is None:
            return []
        return self.rounds[self.first_command:self.last_command + 1]

    def q_joint(self, joint: str, r: mit.MitReply) -> float:
        return self.jmap[joint].to_joint(r.p_rad, r.v_rad_s, r.t_Nm)[0]

    def qdot_joint(self, joint: str, r: mit.MitReply) -> float:
        return self.jmap[joint].to_joint(r.p_rad, r.v_rad_s, r.t_Nm)[1]

    # onsets: the first loop round in which the fault shows
    def first_missing(self, from_cycle: int = 1) -> int | None:
        """From loop cycle ``from_cycle`` on (a reply a loaded machine missed before the fault
        began is not its onset)."""
        for r in self.loop_rounds()[max(0, from_cycle - 1):]:
            if any(j not in r.replies for j in r.sent):
                return r.index
        return None

    def first_error(self) -> int | None:
        for r in self.loop_rounds():
            if any(rep.error for reps in r.replies.values() for rep in reps):
                return r.index
        return None

    def _first_reply(self, bad: Callable[[str, mit.MitReply], bool]) -> int | None:
        """The first loop round with a reply for which ``bad(joint, reply)``."""
        for r in self.loop_rounds():
            for j, reps in r.replies.items():
                if any(bad(j, rep) for rep in reps):
                    return r.index
        return None

    def first_outside(self, limits: dict[str, tuple[float, float, float]]) -> int | None:
        """A reply's q outside the joint's soft limits (``limits[joint][:2]``)."""
        return self._first_reply(lambda j, rep: not limits[j][0] <= self.q_joint(j, rep) <= limits[j][1])

    def first_overspeed(self, limits: dict[str, tuple[float, float, float]]) -> int | None:
        """A reply's |qdot| beyond the joint's trip speed (``limits[joint][2]``)."""
        return self._first_reply(lambda j, rep: abs(self.qdot_joint(j, rep)) > limits[j][2])

    def cycle_at(self, ts: float) -> int | None:
        """The last loop cycle whose frames went out (by their own timestamps) before ts."""
        before = [r.index for r in self.loop_rounds() if r.ts <= ts]
        return self.cycle_of(before[-1]) if before else None

    def lost_replies(self) -> int:
        """Loop commands that never got a reply, per motor: its commands in the loop's rounds less
        the replies it sent in them. An MIT reply carries no sequence number: one that comes after
        the motor's next command (hil.run reads replies at the next tick, and sends that tick's
        command right after) is late, not lost, here as in the controller's count."""
        sent: dict[str, int] = {}
        got: dict[str, int] = {}
        for r in self.loop_rounds():
            for j in r.sent:
                sent[j] = sent.get(j, 0) + sum(1 for k in r.kinds(j) if k == "command")
            for j, reps in r.replies.items():
                got[j] = got.get(j, 0) + len(reps)
        return sum(max(0, n - got.get(j, 0)) for j, n in sent.items())

    def commands(self) -> int:
        return sum(1 for r in self.loop_rounds() for j in r.sent for k in r.kinds(j) if k == "command")

    def stop_acks(self) -> dict[str, tuple[bool, bool]]:
        """Per joint, whether it replied after its stop's first damping frame (before its first
        disable) and after its first disable frame, in bus order."""
        out = {}
        for s in self.specs:
            seq = [k for j, k in self.events if j == s.joint]
            last = max((i for i, k in enumerate(seq) if k == "command"), default=-1)
            tail = seq[last + 1:]
            damp = tail.index("damping") if "damping" in tail else len(tail)
            dis = tail.index("disable") if "disable" in tail else len(tail)
            out[s.joint] = ("reply" in tail[damp:dis], "reply" in tail[dis + 1:])
        return out

    def safe_stop(self) -> dict[str, list[tuple[int, str, float]]]:
        """Per joint, the frames it received after its last command: (round, kind, t)."""
        last_cmd: dict[str, int] = {}
        for r in self.rounds:
            for j in r.sent:
                if "command" in r.kinds(j):
                    last_cmd[j] = r.index
        out: dict[str, list[tuple[int, str, float]]] = {s.joint: [] for s in self.specs}
        for r in self.rounds:
            for j, sent in r.sent.items():
                if r.index > last_cmd.get(j, len(self.rounds)):
                    out[j].extend((r.index, k, t) for k, t in sent)
        return out


# --- one case's result ----------------------------------------------------------------------

@dataclass
class CaseResult:
    key: str
    fault: str
    transport: str
    expect: str
    outcome: str = ""                 # "stopped", "rode through", or what went wrong
    detected_by: str = ""             # the exception and its reason
    onset_cycle: int | None = None
    fault_cycle: int | None = None
    detected_after: int | None = None
    damped_after: int | None = None
    hold_ms: float | None = None
    not_acknowledged: list[str] | None = None   # on the bus: motors that did not reply to the stop
    rows: int = 0
    rows_lost: int | None = None
    replies_lost: int | None = None   # the controller's count (missing - late)
    replies_lost_bus: int | None = None  # the tap's count
    commands_on_bus: int = 0
    hops_completed: int = 0
    note: str = ""
    problems: list[str] = field(default_factory=list)
    seconds: float = 0.0
    log: str | None = None
    extra: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.problems

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["ok"] = self.ok
        return d


def _fault_row(log: dict) -> tuple[int | None, str | None]:
    events = [(i, e) for i, e in enumerate(log["event"]) if e]
    for i, e in reversed(events):
        if e.startswith("fault: "):
            c = log["cycle"][i]
            return (int(c) if isinstance(c, float) and math.isfinite(c) else None), e
    return None, None


def evaluate(c: Case, frames: Sequence[Seen], specs: Sequence[MotorSpec], summary: dict | None,
             log_path: Path, limits: dict[str, tuple[float, float, float]], injected_cycle: int | None,
             result: CaseResult, fault_from_cycle: int = 1) -> CaseResult:
    """Fill `result` from the tap's frames, the telemetry and the summary; every check that
    fails is appended to result.problems (an empty list: the row holds)."""
    from hil.telemetry import data_rows, read_log

    P = result.problems
    trace = BusTrace(frames, specs)
    if trace.first_command is None:
        P.append("no command frame seen on the bus: the hop never started")
        return result
    result.commands_on_bus = trace.commands()
    result.replies_lost_bus = trace.lost_replies()
    try:
        log = read_log(log_path)
    except Exception as e:  # noqa: BLE001 - an unreadable log is the finding
        P.append(f"telemetry does not parse: {type(e).__name__}: {e}")
        return result
    rows = data_rows(log)
    cycles = [int(log["cycle"][i]) for i in rows]
    result.rows = len(rows)
    if cycles != sorted(set(cycles)):
        P.append("telemetry cycles are not strictly increasing")
    fault_cycle, fault_text = _fault_row(log)
    last_event = next((e for e in reversed(log["event"]) if e), "")
    if summary is not None:
        result.hops_completed = int(summary.get("hops_completed") or 0)
        link = summary.get("link") or {}
        frames_s = summary.get("frames") or {}
        missing = sum(f["missing"] for f in frames_s.values())
        late = sum(f["late"] for f in frames_s.values())
        result.replies_lost = missing - late
        result.extra["missing"], result.extra["late"] = missing, late
        result.extra["peak_window_loss"] = link.get("peak_window_loss_fraction")
        P.extend(tap_losses(trace, summary))
    ride = c.expect == "ride" or (c.expect == "any" and fault_text is None)
    if ride:
        result.outcome = "rode through" if fault_text is None else "stopped"
        if fault_text is not None:
            P.append(f"expected to ride through, stopped: {fault_text}")
        if last_event != "done":
            P.append(f"the log does not end with 'done' (last event {last_event!r})")
        if cycles != list(range(len(cycles))):
            P.append("telemetry rows are not the cycles 0..N-1")
        if summary is not None and summary.get("cycles") is not None and len(cycles) != summary["cycles"]:
            P.append(f"{len(cycles)} rows for {summary['cycles']} cycles")
        result.rows_lost = (summary["cycles"] - len(cycles)) if summary else None
        if summary is not None:
            if summary.get("hops_completed") != summary.get("hops_planned"):
                P.append(f"{summary.get('hops_completed')}/{summary.get('hops_planned')} hops")
            if result.replies_lost != result.replies_lost_bus:
                P.append(f"the controller counted {result.replies_lost} replies lost, the bus shows "
                         f"{result.replies_lost_bus}")
            if rows and log["missing"][rows[-1]] != result.extra["missing"]:
                P.append("telemetry's missing column disagrees with the summary")
        if not result.replies_lost_bus and c.faults and any(f.startswith(("drop", "delay")) for f in c.faults):
            P.append("no reply was lost on the bus: the fault did not act")
        _safe_stop(trace, None, result)
    else:
        result.outcome = "stopped" if fault_text else "did not stop"
        if fault_text is None:
            P.append(f"expected a stop ({'/'.join(c.expect_fault)}), the log has no fault row "
                     f"(last event {last_event!r})")
            return _safe_stop(trace, None, result)
        result.detected_by = fault_text.removeprefix("fault: ")
        kind = result.detected_by.split(":", 1)[0]
        if c.expect_fault and kind not in c.expect_fault and c.expect != "any":
            P.append(f"detected as {kind}, expected {'/'.join(c.expect_fault)}")
        if last_event != fault_text:
            P.append("the fault row is not the log's last event")
        result.fault_cycle = fault_cycle
        if summary is not None and summary.get("fault_cycle") is not None and summary["fault_cycle"] != fault_cycle:
            P.append(f"fault row cycle {fault_cycle} != summary fault_cycle {summary['fault_cycle']}")
        if fault_cycle is not None:
            logged = set(cycles)
            missing_rows = [k for k in range(fault_cycle) if k not in logged]
            result.rows_lost = len(missing_rows)
            if missing_rows:
                P.append(f"{len(missing_rows)} rows lost before the fault (first: cycle {missing_rows[0]})")
            if any(k > fault_cycle for k in cycles):
                P.append("rows after the fault cycle")
        onset = None
        if c.onset == "reply":
            r = trace.first_missing(fault_from_cycle)
            onset = None if r is None else trace.cycle_of(r)
        elif c.onset == "error":
            r = trace.first_error()
            onset = None if r is None else trace.cycle_of(r)
        elif c.onset == "soft-limit":
            r = trace.first_outside(limits)
            onset = None if r is None else trace.cycle_of(r)
        elif c.onset == "overspeed":
            r = trace.first_overspeed(limits)
            onset = None if r is None else trace.cycle_of(r)
        elif c.onset in ("injected", "action"):
            onset = injected_cycle
        elif c.onset == "silence":
            # the cycle in flight when the bus went silent: its frames are the last seen (whether
            # its replies still reached the controller's socket cannot be seen from outside)
            onset = trace.cycle_of(trace.last_command)
        result.onset_cycle = onset
        if onset is None:
            P.append(f"the fault's onset ({c.onset}) was not seen on the bus")
        elif fault_cycle is not None:
            result.detected_after = fault_cycle - onset + 1
            if result.detected_after < 1:
                P.append(f"detected in cycle {fault_cycle}, before the fault showed (cycle {onset})")
        _safe_stop(trace, fault_cycle, result)
    _check_stop_report(result, summary)
    return result


def tap_losses(trace: BusTrace, summary: dict) -> list[str]:
    """The tap hears every frame on the bus, so it has at least every reply the controller got
    (the run summary's ``frames``); fewer: it lost frames (its receive buffer overran), and the
    rounds it cuts, and every onset and count taken from them, are short by as many. One line
    per joint whose replies the tap lacks."""
    seen = trace.replies_seen()
    return [f"the tap saw {seen.get(joint, 0)} replies from {joint}, the controller received "
            f"{f['replies']}: the tap lost frames, so its cycle counts are short"
            for joint, f in (summary.get("frames") or {}).items() if f.get("replies", 0) > seen.get(joint, 0)]


def _safe_stop(trace: BusTrace, fault_cycle: int | None, result: CaseResult) -> CaseResult:
    """Every motor: after its last command, damping only, then disable as its last frame."""
    P = result.problems
    stop = trace.safe_stop()
    detect = trace.round_of(fault_cycle) if fault_cycle is not None else None
    for j in stop:
        damped = False
        for r in trace.rounds[trace.first_command or 0:]:
            kinds = r.kinds(j)
            if "command" in kinds and (damped or (detect is not None and r.index > detect)):
                P.append(f"{j}: received a command in cycle {trace.cycle_of(r.index)}, after "
                         f"{'damping' if damped else 'the detection'}")
                break
            damped = damped or "damping" in kinds
    first_damp, disable_t, first_damp_t = {}, {}, {}
    for j, seq in stop.items():
        kinds = [k for _, k, _ in seq]
        if not kinds:
            P.append(f"{j}: no frame after its last command (no damping, no disable seen)")
            continue
        if kinds[-1] != "disable":
            P.append(f"{j}: last frame is {kinds[-1]!r}, not disable")
        if kinds[0] != "damping":
            P.append(f"{j}: first frame after its last command is {kinds[0]!r}, not damping")
        n = kinds.index("disable") if "disable" in kinds else len(kinds)
        others = sorted((set(kinds[:n]) - {"damping"}) | (set(kinds[n:]) - {"disable"}))
        if others:
            P.append(f"{j}: between damping and disable it received {others}")
        damp = [(r, t) for r, k, t in seq if k == "damping"]
        if damp:
            first_damp[j], first_damp_t[j] = damp[0]
        dis = [t for _, k, t in seq if k == "disable"]
        if dis:
            disable_t[j] = dis[0]
    if first_damp and len(first_damp) == len(stop) and trace.last_command is not None:
        ref = trace.round_of(fault_cycle) if fault_cycle is not None else trace.last_command
        result.damped_after = max(first_damp.values()) - ref
        if result.damped_after > 2:
            P.append(f"every motor damped only {result.damped_after} cycles after the detection (> 2)")
    if disable_t and len(disable_t) == len(stop) and first_damp_t:
        result.hold_ms = (min(disable_t.values()) - min(first_damp_t.values())) * 1e3
        result.not_acknowledged = [j for j, (d, x) in trace.stop_acks().items() if not (d and x)]
    return result


def _check_stop_report(result: CaseResult, summary: dict | None) -> None:
    """The controller's stop report must say what the bus shows."""
    stop = (summary or {}).get("safe_stop") or {}
    if result.not_acknowledged is None or "not_acknowledged" not in stop:
        return
    if sorted(stop["not_acknowledged"]) != sorted(result.not_acknowledged):
        result.problems.append(f"the stop report says {stop['not_acknowledged']} did not acknowledge, "
                               f"the bus shows {result.not_acknowledged}")


# --- running the cases ----------------------------------------------------------------------

def _controller_config(cfg, c: Case):
    """The controller's config for a case: the leg's, or a soft-limit variant of it."""
    if c.soft_limit is None:
        return cfg
    joint, key, value = c.soft_limit
    joints = []
    for j in cfg.joints:
        joints.append(j.model_copy(update={key: value}) if j.name == joint else j)
    if not any(j.name == joint for j in cfg.joints):
        raise ValueError(f"case {c.key}: the config has no joint {joint!r}")
    return dataclasses.replace(cfg, joints=tuple(joints))


def _limits(cfg) -> dict[str, tuple[float, float, float]]:
    """Per joint: the soft limits q_min, q_max and the speed an OverspeedFault trips at."""
    over = cfg.control.overspeed_tolerance
    return {j.name: (j.q_min_rad, j.q_max_rad, over * j.qdot_max_rad_s if over else math.inf)
            for j in cfg.joints}


def _hook(c: Case, cfg, tap: BusTap, fired: dict) -> Callable | None:
    if c.hook is None:
        return None
    names = [j.name for j in cfg.joints]
    knee = names.index("knee") if "knee" in names else len(names) - 1
    tau_max = cfg.joints[knee].tau_max_Nm

    def hook(cycle: int, t_s: float, cmd):
        if cycle != HOOK_CYCLE:
            return cmd
        fired["cycle"] = cycle
        if c.hook == "raise":
            raise RuntimeError(f"injected controller exception at cycle {cycle} (fault matrix)")
        if c.hook == "limit":
            fired["cycle"] = cycle        # sent at this cycle's end (hil.run): refused there
            tau = list(cmd.tau_ff)        # a LegCommand's pairs are tuples of floats
            tau[knee] = 1.5 * tau_max
            return dataclasses.replace(cmd, tau_ff=tuple(tau))
        if c.hook == "error-frame":
            fired["cycle"] = cycle + 1    # on the bus when the next cycle starts
            tap.send_error_frame()
            return cmd
        if c.hook in ("sigint", "sigterm"):
            signal.raise_signal(signal.SIGINT if c.hook == "sigint" else signal.SIGTERM)
            return cmd
        raise ValueError(f"unknown hook {c.hook!r}")

    return hook


def run_case(c: Case, cfg=None, workdir: str | Path | None = None,
             reply_timeout_s: float = MATRIX_REPLY_TIMEOUT_S, *, emulator: Callable) -> CaseResult:
    """Run one in-process case (transport "virtual") and check it. ``emulator(cfg, interface=,
    channel_map=, lockstep=, faults=)`` is the emulated leg in a thread on the bus (a context
    manager with ``.emulator`` and ``.report``: ``hil.commands.faults.emulated_leg``); passed in,
    so this module does not import the emulator (the layer rule)."""
    from hil.config import load_config
    from hil.run import run_hop

    if c.transport != "virtual":
        raise ValueError(f"case {c.key} needs {c.transport}: use run_vcan_case")
    if c.hook in ("sigint", "sigterm") and threading.current_thread() is not threading.main_thread():
        raise RuntimeError(f"case {c.key} raises a signal: it must run in the main thread")
    cfg = cfg if cfg is not None else load_config()
    work = Path(workdir) if workdir is not None else Path(tempfile.mkdtemp(prefix="hil-faults-"))
    work.mkdir(parents=True, exist_ok=True)
    log_path = work / f"{c.key}.csv"
    result = CaseResult(c.key, c.fault, c.transport, c.expect, note=c.note, log=str(log_path))
    ctrl_cfg = _controller_config(cfg, c)
    tag = f"faults-{c.key}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
    cmap = {ch: f"{tag}-{ch}" for ch in cfg.channels}
    specs = ctrl_cfg.motor_specs(cmap)
    t0 = time.monotonic()
    tap = BusTap("virtual", list(cmap.values())).start()   # first on the channel: sees all
    fired: dict = {}
    res = report = None
    try:
        emu = emulator(cfg, interface="virtual", channel_map=cmap, lockstep=True, faults=c.faults)
        with emu:
            res = run_hop(ctrl_cfg, interface="virtual", channel_map=cmap, hops=1, log_path=log_path,
                          lockstep=True, handle_signals=c.hook in ("sigint", "sigterm"),
                          reply_timeout_s=reply_timeout_s, fault_hook=_hook(c, ctrl_cfg, tap, fired))
            _settle(emu.emulator, tap, specs)
        report = emu.report
    finally:
        frames = tap.stop()
    result.seconds = time.monotonic() - t0
    devices = emu.emulator.devices
    still_on = [d.joint for d in devices if d.enabled]
    if still_on:
        result.problems.append(f"the emulated drivers of {still_on} are still in motor mode")
    if report is not None:
        result.extra["emulator"] = {k: report.stats.get(k) for k in ("frames_in", "replies_out", "dropped", "delayed")}
    # lockstep: the emulator's fault at emulated t shows in the replies of cycle t * rate - 3
    # (the emulator's clock runs a few periods ahead of the cycle count); 10 cycles' margin
    t_fault = c.starts_s
    evaluate(c, frames, specs, res.summary if res else None, log_path, _limits(ctrl_cfg),
             fired.get("cycle"), result,
             1 if t_fault is None else max(1, round(t_fault * ctrl_cfg.control.rate_Hz) - 10))
    if res is not None and res.summary.get("safe_stop", {}).get("errors"):
        result.problems.append(f"safe stop errors: {res.summary['safe_stop']['errors']}")
    return result


def _settle(emulator, tap: BusTap, specs, timeout_s: float = 5.0) -> None:
    """Wait until the emulator has taken in every frame the tap saw sent to a motor (the last
    ones are the disables) and no more come, so its final device states can be checked."""
    ids = {(s.channel, s.motor_id) for s in specs}
    deadline = time.monotonic() + timeout_s
    last, stable = -1, 0
    while time.monotonic() < deadline and stable < 3:
        with tap._lock:
            sent = sum(1 for f in tap.frames if (f.channel, f.arbitration_id) in ids and not f.is_error)
        stable = stable + 1 if sent == last and emulator.stats.frames_in >= sent else 0
        last = sent
        time.sleep(0.02)


def run_vcan_case(c: Case, channel: str, cfg_path: str | Path | None = None,
                  workdir: str | Path | None = None, python: str = sys.executable,
                  action_cycle: int = VCAN_ACTION_CYCLE, reply_timeout_s: float = VCAN_REPLY_TIMEOUT_S,
                  timeout_s: float = 300.0) -> CaseResult:
    """Run one vcan case: `hil emulate --lockstep` and `hil hop --lockstep` as their own
    processes on SocketCAN `channel`, the tap in this process. Link-down needs root."""
    from hil.config import load_config

    if c.transport != "vcan":
        raise ValueError(f"case {c.key} is in-process: use run_case")
    cfg = load_config(cfg_path)
    work = Path(workdir) if workdir is not None else Path(tempfile.mkdtemp(prefix="hil-faults-"))
    work.mkdir(parents=True, exist_ok=True)
    log_path = work / f"{c.key}.csv"
    result = CaseResult(c.key, c.fault, c.transport, c.expect, note=c.note, log=str(log_path))
    if len(cfg.channels) != 1:
        raise ValueError("the vcan cases run a config with one bus")
    cmap = {cfg.channels[0]: channel}
    specs = cfg.motor_specs(cmap)
    first = specs[0]
    cfg_args = ["--config", str(cfg_path)] if cfg_path else []
    t0 = time.monotonic()
    tap = BusTap("socketcan", [channel]).start()
    result.extra["tap_receive_buffer_bytes"] = tap.receive_buffer_bytes.get(channel)
    emu = ctl = None
    link_down = False
    signalled_at: int | None = None   # a signal case: how many frames the tap had when it went out
    try:
        emu = subprocess.Popen([python, "-m", "sim_backend", "-i", "socketcan", "-c", channel, "--lockstep",
                                "--mirror", *cfg_args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = emu.stdout.readline()
        if not line.startswith("ready"):
            raise RuntimeError(f"the emulator did not start: {line.strip() or emu.stderr.read().strip()}")
        ctl = subprocess.Popen([python, "-m", "hil.cli", "hop", "-i", "socketcan", "-c", channel, "--lockstep",
                                "--reply-timeout", str(reply_timeout_s), "--hops", "1", "--log", str(log_path),
                                "--json", "--yes", *cfg_args],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        # enable() takes 3 rounds; cycle c >= 1 sends the first motor its (3 + c)-th frame
        target = 3 + action_cycle
        deadline = time.monotonic() + timeout_s
        while tap.commands_to(channel, first.motor_id) < target:
            if ctl.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the hop ended or stalled before cycle {action_cycle}: "
                                   f"{ctl.stderr.read().strip() if ctl.poll() is not None else 'timeout'}")
            time.sleep(0.002)
        t_action = time.time()     # the clock of the frames' timestamps (the kernel's)
        if c.action == "link-down":
            _ip(channel, "down")
            link_down = True
        elif c.action == "kill-emulator":
            emu.kill()
        elif c.action in ("sigint", "sigterm"):
            # The lockstep pair held still while the signal goes out: the emulator stopped, the
            # controller waiting for its replies, the tap reads what was sent to its end. The
            # onset is then the last cycle the tap counted, not a clock reading compared with the
            # frames' timestamps, which need the tap's thread to keep up (the early CI runs'
            # 13-113 cycles were a tap that had lost frames: drivers.rawio.big_receive_buffer).
            emu.send_signal(signal.SIGSTOP)
            try:
                signalled_at, caught_up = tap.caught_up()
                ctl.send_signal(signal.SIGINT if c.action == "sigint" else signal.SIGTERM)
            finally:
                emu.send_signal(signal.SIGCONT)
            if not caught_up:
                result.problems.append("the tap did not catch up with the bus in 2 s while the emulator "
                                       "was held: the signal's onset cycle is not known")
        else:
            raise ValueError(f"unknown action {c.action!r}")
        out, err = ctl.communicate(timeout=timeout_s)
        if link_down:
            _ip(channel, "up")
            link_down = False
    finally:
        if link_down:
            _ip(channel, "up")
        for p in (ctl, emu):
            if p is not None and p.poll() is None:
                p.terminate()
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()
        frames = tap.stop()
    result.seconds = time.monotonic() - t0
    summary = None
    try:
        summary = json.loads(out)
    except (ValueError, TypeError):
        result.problems.append(f"hil hop printed no JSON summary: {out[:200]!r}")
    err_lines = [ln for ln in (err or "").splitlines() if ln.strip()]
    result.extra["exit_status"] = ctl.returncode
    result.extra["stderr"] = err_lines
    if ctl.returncode == 0:
        result.problems.append("hil hop exited 0 after the fault")
    if "Traceback" in (err or "") or len(err_lines) != 1:
        result.problems.append(f"hil hop's stderr is not one line: {err_lines[:3]}")
    injected = None
    try:
        if signalled_at is not None:      # the last cycle out before the signal (see above)
            before = BusTrace(frames[:signalled_at], specs)
            injected = None if before.last_command is None else before.cycle_of(before.last_command)
        else:
            injected = BusTrace(frames, specs).cycle_at(t_action)   # the last cycle out before it acted
    except (ValueError, TypeError):
        pass
    # a reply the loaded guest missed before the test acted is not the fault's onset
    evaluate(c, frames, specs, summary, log_path, _limits(cfg), injected, result,
             1 if injected is None else max(1, injected))
    if c.action == "link-down":
        # nothing can leave a downed interface: the safe stop's frames are expected to fail,
        # and say so; what the tap saw before the link went down is all there is
        result.problems[:] = [p for p in result.problems if "no frame after its last command" not in p
                              and "last frame is" not in p and "first frame after" not in p]
        errors = (summary or {}).get("safe_stop", {}).get("errors") or []
        result.extra["close_errors"] = errors
        if not errors:
            result.problems.append("the safe stop reported no error on a downed interface")
        result.damped_after = result.hold_ms = result.not_acknowledged = None
    return result


def _ip(channel: str, state: str) -> None:
    res = subprocess.run(["ip", "link", "set", channel, state], capture_output=True, text=True, timeout=30)
    if res.returncode != 0:
        raise RuntimeError(f"ip link set {channel} {state}: {res.stderr.strip()}")
    deadline = time.monotonic() + 10
    flags = Path(f"/sys/class/net/{channel}/flags")
    while (int(flags.read_text(), 16) & 1) != (state == "up"):
        if time.monotonic() > deadline:
            raise RuntimeError(f"{channel} did not go {state}")
        time.sleep(0.01)


def run_matrix(quick: bool = False, vcan: str | None = None, cfg_path: str | Path | None = None,
               workdir: str | Path | None = None, keys: Sequence[str] | None = None,
               progress: Callable[[CaseResult], None] | None = None, *, emulator: Callable) -> list[CaseResult]:
    """Every case (in-process; the vcan ones too when `vcan` names an up SocketCAN interface);
    ``emulator`` as for run_case."""
    from hil.config import load_config

    cfg = load_config(cfg_path)
    work = Path(workdir) if workdir is not None else Path(tempfile.mkdtemp(prefix="hil-faults-"))
    out = []
    for c in CASES:
        if keys and c.key not in keys:
            continue
        if not keys and quick and not c.quick:
            continue
        if c.transport == "vcan":
            if vcan is None:
                continue
            r = run_vcan_case(c, vcan, cfg_path, work)
        else:
            r = run_case(c, cfg, work, emulator=emulator)
        out.append(r)
        if progress is not None:
            progress(r)
    return out


# --- the table ------------------------------------------------------------------------------

def _cell(x, fmt="{}") -> str:
    return "-" if x is None else fmt.format(x)


def markdown(results: Sequence[CaseResult], vcan_listed: bool = True) -> str:
    """The README table; notes (what a row means) as numbered footnotes below it."""
    head = ("| fault | outcome | detected by | detected after (cycles) | damped after (cycles) "
            "| hold before disable (ms) | acknowledged | log rows lost | check |")
    lines = [head, "|" + "---|" * 9]
    notes: list[str] = []
    done = {r.key for r in results}
    for r in results:
        if r.outcome == "rode through":
            by = f"counted: {r.replies_lost} replies lost (bus: {r.replies_lost_bus}); hop completed"
            detected = "-"
        else:
            by = r.detected_by
            detected = _cell(r.detected_after)
        if r.note:
            notes.append(r.note)
            by += f" [{len(notes)}]"
        by = by.replace("|", "/")
        check = "ok" if r.ok else "FAILED: " + "; ".join(r.problems).replace("|", "/")
        lines.append(f"| {r.fault} | {r.outcome} | {by} | {detected} | {_cell(r.damped_after)} | "
                     f"{_cell(r.hold_ms, '{:.0f}')} | {_acked(r)} | {_cell(r.rows_lost)} | {check} |")
    if vcan_listed:
        for c in CASES:
            if c.transport == "vcan" and c.key not in done:
                lines.append(f"| {c.fault} | not run here: tests/vcan/test_faults_vcan.py, or `hil faults "
                             f"--vcan vcan0` (root) | | | | | | | |")
    if notes:
        lines.append("")
        lines += [f"[{i}] {n}" for i, n in enumerate(notes, 1)]
    return "\n".join(lines)


def _acked(r: CaseResult) -> str:
    if r.not_acknowledged is None:
        return "-"
    return "every motor" if not r.not_acknowledged else "not " + ", ".join(r.not_acknowledged)


def text_table(results: Sequence[CaseResult]) -> str:
    rows = [("fault", "outcome", "detected after", "damped after", "hold ms", "acknowledged", "rows lost",
             "check")]
    for r in results:
        rows.append((r.fault[:58], r.outcome, "-" if r.outcome == "rode through" else _cell(r.detected_after),
                     _cell(r.damped_after), _cell(r.hold_ms, "{:.0f}"), _acked(r), _cell(r.rows_lost),
                     "ok" if r.ok else "FAILED"))
    w = [max(len(str(x[i])) for x in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(str(x[i]).ljust(w[i]) for i in range(len(w))).rstrip() for x in rows)
