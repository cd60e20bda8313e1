"""What every diagnostic command shares: the config and joint selection, the bus, the
confirmation rule for commands that move a motor, and the one-JSON-document output.

Safety rules implemented here (and nowhere else in hil.diag):

* ``open_bus`` is the only way diag commands get a ``drivers.bus.MotorBus``; use it as a
  context manager. Leaving the ``with`` block in any way (normal end, exception, Ctrl-C,
  SIGTERM) damps and then disables every motor of that bus (MotorBus.close).
* ``confirm`` is called by every command that can move a motor, before the bus is opened: it
  prints what will happen (stderr) and needs ``--yes``, or the word ``yes`` typed on a terminal.
  On a non-terminal stdin without ``--yes`` it refuses (``DiagError``, exit status 2).
* Reading commands never call ``MotorBus.enable``.

Exit statuses: 0 success; 1 a check failed (no motor answered, a reply missing, a response
test out of bounds); 2 refused or bad input (limits, confirmation, unknown joint); 130 Ctrl-C
during a motion (``hil.cli.main``).
"""

from __future__ import annotations

import functools
import json
import math
import sys
import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence

EXIT_OK, EXIT_FAIL, EXIT_REFUSED = 0, 1, 2
DEFAULT_TIMEOUT_S = 0.02


class DiagError(Exception):
    """An expected failure of a diagnostic command: one line, and the exit status."""

    def __init__(self, message: str, status: int = EXIT_FAIL) -> None:
        super().__init__(message)
        self.status = status


def command(fn: Callable) -> Callable:
    """Decorator for ``run(args) -> int``: a DiagError becomes one line on stderr and its
    exit status (the package's own errors are handled by ``hil.cli.main``)."""

    @functools.wraps(fn)
    def run(args) -> int:
        try:
            return int(fn(args) or 0)
        except DiagError as e:
            print(f"hil {args.command}: {e}", file=sys.stderr)
            return e.status

    return run


# -- output ------------------------------------------------------------------------------------

def jsonable(x: Any) -> Any:
    """Plain JSON data: NaN / inf -> None, numpy scalars and arrays -> Python values."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if hasattr(x, "tolist") and not isinstance(x, (str, bytes)):
        return jsonable(x.tolist())
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, bytes):
        return x.hex()
    return x


def emit_json(doc: dict) -> None:
    json.dump(jsonable(doc), sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")
    sys.stdout.flush()


def say(args, text: str = "") -> None:
    """Human output on stdout (nothing with --json: stdout then holds the one document)."""
    if not getattr(args, "json", False):
        print(text, flush=True)


def note(text: str) -> None:
    """Messages for the person at the terminal (announcements, prompts): stderr."""
    print(text, file=sys.stderr, flush=True)


# -- confirmation --------------------------------------------------------------------------------

def confirm(args, what: str) -> None:
    """Say what is about to happen; go on only with --yes or a typed 'yes' on a terminal."""
    note(what)
    if getattr(args, "yes", False):
        return
    stdin = sys.stdin
    if stdin is None or not stdin.isatty():
        raise DiagError("refusing to move a motor without --yes (stdin is not a terminal to "
                        "confirm on)", EXIT_REFUSED)
    sys.stderr.write("type 'yes' to go on: ")  # the prompt too stays off stdout (--json)
    sys.stderr.flush()
    answer = stdin.readline()
    if answer.strip().lower() != "yes":
        raise DiagError("not confirmed: the motor was not enabled", EXIT_REFUSED)


def add_yes(p) -> None:
    p.add_argument("-y", "--yes", action="store_true",
                   help="do it without asking (needed when stdin is not a terminal)")


# -- config, joints and the bus ------------------------------------------------------------------

@dataclass
class Setup:
    cfg: Any                    # hil.config.Config
    specs: list                 # every joint's MotorSpec, channels mapped (-c)
    interface: str
    bitrate: int | None
    channel_map: dict

    @property
    def channels(self) -> list[str]:
        return list(dict.fromkeys(s.channel for s in self.specs))

    def index(self, spec) -> int:
        return self.specs.index(spec)

    def joint_config(self, spec):
        return self.cfg.joints[self.index(spec)]

    def actuator(self, spec):
        return self.cfg.actuator(self.joint_config(spec))

    def select(self, text: str | Sequence[str] | None, allow_all: bool = True) -> list:
        """Joints named by ``text``: "knee", "1", "1,2", "hip_pitch,knee", "1-3", "all";
        None or "" -> every joint. DiagError (exit 2) naming the known joints otherwise."""
        if text is None or text == "" or text == []:
            return list(self.specs)
        tokens: list[str] = []
        for part in ([text] if isinstance(text, str) else list(text)):
            tokens += [t.strip() for t in str(part).split(",") if t.strip()]
        out: list = []
        for tok in tokens:
            if tok == "all":
                if not allow_all:
                    raise DiagError("'all' is not allowed here: name one joint", EXIT_REFUSED)
                found = list(self.specs)
            elif tok.isdigit() or _is_range(tok):
                found = []
                for mid in parse_ids(tok):
                    hits = [s for s in self.specs if s.motor_id == mid]
                    if not hits:
                        raise DiagError(f"no joint with motor ID {mid} in {self.cfg.path.name} "
                                        f"(joints: {self.known()}); `hil scan` lists what "
                                        "answers", EXIT_REFUSED)
                    if len(hits) > 1:
                        raise DiagError(f"motor ID {mid} is used on several buses ("
                                        + ", ".join(f"{s.joint} on {s.channel}" for s in hits)
                                        + "): name the joint", EXIT_REFUSED)
                    found += hits
            else:
                hits = [s for s in self.specs if s.joint == tok]
                if not hits:
                    raise DiagError(f"unknown joint {tok!r} (joints of {self.cfg.path.name}: "
                                    f"{self.known()})", EXIT_REFUSED)
                found = hits
            for s in found:
                if s not in out:
                    out.append(s)
        return out

    def select_one(self, text: str) -> Any:
        specs = self.select(text, allow_all=False)
        if len(specs) != 1:
            raise DiagError(f"{text!r} names {len(specs)} joints: name one", EXIT_REFUSED)
        return specs[0]

    def known(self) -> str:
        return ", ".join(f"{s.joint}=ID {s.motor_id}" for s in self.specs)


def _is_range(tok: str) -> bool:
    a, sep, b = tok.partition("-")
    return bool(sep) and a.strip().isdigit() and b.strip().isdigit()


def id_list(text: str) -> str:
    """argparse type of --ids: checked by parse_ids, kept as written (it names the scan)."""
    import argparse

    try:
        parse_ids(text)
    except DiagError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


def parse_ids(text: str) -> list[int]:
    """"1-32" / "1,2,5" / "3" -> sorted unique IDs; DiagError (exit 2) otherwise."""
    ids: set[int] = set()
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        a, sep, b = part.partition("-")
        try:
            lo = int(a, 0)
            hi = int(b, 0) if sep else lo
        except ValueError:
            raise DiagError(f"bad ID list {text!r}: expected e.g. 1-32 or 1,2,5",
                            EXIT_REFUSED) from None
        if lo > hi or lo < 0 or hi > 0x7FF:
            raise DiagError(f"bad ID range {part!r}: IDs are 0..2047 and low-high",
                            EXIT_REFUSED)
        ids.update(range(lo, hi + 1))
    if not ids:
        raise DiagError(f"no IDs in {text!r}", EXIT_REFUSED)
    return sorted(ids)


def setup(args) -> Setup:
    """Load the config (``--config``, default config/leg.toml) and map its buses (-c)."""
    from hil.args import bus_options
    from hil.config import load_config

    cfg = load_config(args.config)
    try:
        opts = bus_options(args, cfg)
    except ValueError as e:  # channel_map: a -c that does not fit the joint map
        raise DiagError(str(e), EXIT_REFUSED) from None
    specs = cfg.motor_specs(opts["channel_map"])
    return Setup(cfg, specs, opts["interface"], opts["bitrate"], opts["channel_map"])


def open_bus(st: Setup, specs: Sequence, timeout_s: float = DEFAULT_TIMEOUT_S, **kw):
    """A MotorBus for ``specs`` (context manager: damping then disable on every way out)."""
    from drivers.bus import MotorBus
    from drivers.safety import SafetyConfig

    safety = kw.pop("safety", None) or SafetyConfig(
        watchdog_cycles=st.cfg.control.watchdog_cycles,
        overspeed_tolerance=st.cfg.control.overspeed_tolerance)
    return MotorBus(list(specs), interface=st.interface, bitrate=st.bitrate,
                    reply_timeout_s=timeout_s, safety=safety, **kw)




def data_frames(bus, seconds: float):
    """The standard data frames a bus receives in the next `seconds` (error, extended and
    remote frames skipped); ends early when the bus stays quiet until the deadline."""
    deadline = time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        msg = bus.recv(left)
        if msg is None:
            return
        if msg.is_error_frame or msg.is_extended_id or msg.is_remote_frame:
            continue
        yield msg


def refuse_if_driven(st: Setup, specs: Sequence, listen_s: float = 0.03) -> None:
    """Listen before querying: refuse if another host is commanding these motors.

    MIT has no read-only frame: a query is a zero-gain command that replaces, for a moment, the
    command of a controller another process runs (and scan's exit-motor-mode would disable it).
    A command frame to one of our IDs seen on the bus means someone is driving the leg."""
    import can

    from drivers.protocols import get_protocol

    ids: dict[tuple[str, int], object] = {}
    for s in specs:
        for aid in get_protocol(s.protocol).command_ids(s.motor_id):     # the protocol says which
            ids[(s.channel, aid)] = s
    for ch in dict.fromkeys(s.channel for s in specs):
        kw = {"interface": st.interface, "channel": ch}
        if st.bitrate is not None:
            kw["bitrate"] = st.bitrate
        try:
            bus = can.Bus(**kw)
        except Exception:  # noqa: BLE001 - the MotorBus opened next reports it in one line
            return
        try:
            for msg in data_frames(bus, listen_s):
                s = ids.get((ch, msg.arbitration_id))
                if s is not None:
                    raise DiagError(f"another host is commanding {s.joint} (ID {s.motor_id}) on {ch}: "
                                    "not sending queries into a running leg (watch it with hil record "
                                    "or candump, which only listen)", EXIT_REFUSED)
        finally:
            bus.shutdown()


def add_timeout(p, default: float = DEFAULT_TIMEOUT_S) -> None:
    from hil.args import POSITIVE

    p.add_argument("--timeout", metavar="S", type=POSITIVE, default=default,
                   help=f"how long to wait for a reply (default {default} s)")


def describe(specs: Sequence) -> str:
    return ", ".join(f"{s.joint} ID {s.motor_id}" for s in specs)


def silent_message(specs: Sequence, lead: str = "no motor answered on") -> str:
    """e.g. "no motor answered on vcan0 (shaft ID 1, protocol mit)"."""
    chans = ", ".join(dict.fromkeys(s.channel for s in specs))
    protos = ", ".join(dict.fromkeys(s.protocol for s in specs))
    return f"{lead} {chans} ({describe(specs)}, protocol {protos})"


def gains_text(spec, kp: float, kd: float) -> str:
    from drivers.protocols import get_protocol

    text = f"kp {kp:g} N*m/rad, kd {kd:g} N*m*s/rad"
    if not get_protocol(spec.protocol).per_frame_gains:
        text += (f" ({spec.protocol}: these only choose the control mode; the drive's own "
                 "gains apply)")
    return text


def error_words(spec, code) -> str:
    """The error code of a reply in words, from the protocol adapter."""
    if code is None:
        return "-"
    from drivers.protocols import get_protocol

    a = get_protocol(spec.protocol)(spec)
    return a.error_name(code) if a.is_fault(code) else "none"


def motor_mode(bus, index: int) -> str:
    """What the replies tell about the driver's own mode (Damiao's status nibble, ODrive's
    heartbeat axis state); '?' when the protocol does not say (AK replies carry no mode)."""
    mode = bus.driver_modes[bus.joints[index]]
    return "?" if mode is None else mode
