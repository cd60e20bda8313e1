"""Fault injection: ``--fault SPEC`` (repeatable), parsed with one-line errors.

Grammar: ``KIND[=VALUE][@T][:JOINT]`` with T the emulated time in seconds from which the fault
acts (default 0) and JOINT one joint of the config (default: every motor)::

    drop=0.05          drop that fraction of replies (seeded: emulator.seed)
    delay=0.003        send replies that many seconds late (emulated time)
    silent@1.2         stop replying from t = 1.2 s, as after bus-off (cyclic frames too)
    error=overtemp@1.0 a motor error code from t (overtemp, overcurrent, or a number)
    stuck@1.0          the encoder stops changing (the driver's own loop sees it too)
    exit@1.5           the emulator process ends at t

Faults act at the lowest seam (like moteus' ``inject_response_drop``): the devices still see
and obey every frame; only what comes back (or the device's sensors and error state) changes.
"""

from __future__ import annotations

import math
import random
import re
from dataclasses import dataclass
from typing import Iterable, Sequence

from hil.config import ConfigError

KINDS = ("drop", "delay", "silent", "error", "stuck", "exit")
_NEEDS_VALUE = {"drop", "delay", "error"}
_NEEDS_TIME = {"silent", "stuck", "exit"}
_SPEC = re.compile(r"^(?P<kind>[a-z]+)(?:=(?P<value>[^@:]+))?(?:@(?P<t>[^:]+))?(?::(?P<joint>.+))?$")


class FaultSpecError(ConfigError):
    """A --fault SPEC that cannot be used; the message is one line naming the spec.

    A ``hil.config.ConfigError`` (a ValueError), so ``hil`` prints it as one line."""


@dataclass(frozen=True)
class Fault:
    kind: str
    value: float | str | None = None
    t_s: float = 0.0
    joint: str | None = None

    def applies(self, joint: str, t_s: float) -> bool:
        return t_s >= self.t_s - 1e-12 and (self.joint is None or self.joint == joint)

    def __str__(self) -> str:
        s = self.kind + (f"={self.value}" if self.value is not None else "")
        s += f"@{self.t_s:g}" if self.t_s or self.kind in _NEEDS_TIME else ""
        return s + (f":{self.joint}" if self.joint else "")


def _number(spec: str, what: str, text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise FaultSpecError(f"--fault {spec!r}: {what} must be a number, got {text!r}") from None
    if not math.isfinite(x) or x < 0:
        raise FaultSpecError(f"--fault {spec!r}: {what} must be a finite number >= 0, got {text!r}")
    return x


def parse_fault(spec: str, joints: Sequence[str] | None = None) -> Fault:
    """One --fault SPEC; FaultSpecError (one line) if it is wrong."""
    m = _SPEC.match(spec.strip())
    if not m:
        raise FaultSpecError(f"--fault {spec!r}: expected KIND[=VALUE][@T][:JOINT], e.g. drop=0.05, "
                             f"silent@1.2, error=overtemp@1.0:knee")
    kind, value, t, joint = m["kind"], m["value"], m["t"], m["joint"]
    if kind not in KINDS:
        raise FaultSpecError(f"--fault {spec!r}: unknown fault {kind!r}; known: {', '.join(KINDS)}")
    if kind in _NEEDS_VALUE and value is None:
        example = {"drop": "drop=0.05", "delay": "delay=0.003", "error": "error=overtemp@1.0"}[kind]
        raise FaultSpecError(f"--fault {spec!r}: {kind} needs a value, e.g. {example}")
    if kind not in _NEEDS_VALUE and value is not None:
        raise FaultSpecError(f"--fault {spec!r}: {kind} takes no value (write {kind}@T)")
    if kind in _NEEDS_TIME and t is None:
        raise FaultSpecError(f"--fault {spec!r}: {kind} needs a time, e.g. {kind}@1.5")
    t_s = _number(spec, "the time", t) if t is not None else 0.0
    val: float | str | None = None
    if kind == "drop":
        val = _number(spec, "the fraction", value)
        if val > 1.0:
            raise FaultSpecError(f"--fault {spec!r}: the fraction must be between 0 and 1, got {value}")
    elif kind == "delay":
        val = _number(spec, "the delay", value)
        if val > 10.0:
            raise FaultSpecError(f"--fault {spec!r}: a delay over 10 s is not a delay, got {value}")
    elif kind == "error":
        if value in ("overtemp", "overcurrent"):
            val = value
        else:
            try:
                code = int(value, 0)
            except ValueError:
                raise FaultSpecError(f"--fault {spec!r}: error must be overtemp, overcurrent or an "
                                     f"error code, got {value!r}") from None
            if code <= 0:
                raise FaultSpecError(f"--fault {spec!r}: an error code must be > 0 (0 means no error)")
            val = str(code)
    if joint is not None:
        if kind == "exit":
            raise FaultSpecError(f"--fault {spec!r}: exit ends the whole emulator, not one joint")
        if joints is not None and joint not in joints:
            raise FaultSpecError(f"--fault {spec!r}: no joint {joint!r} (the config has: "
                                 f"{', '.join(joints)})")
    return Fault(kind, val, t_s, joint)


class Faults:
    """The active faults of one emulator, and the decisions they make (seeded, deterministic)."""

    def __init__(self, faults: Iterable[Fault | str] = (), joints: Sequence[str] | None = None,
                 seed: int = 1) -> None:
        self.faults: tuple[Fault, ...] = tuple(
            f if isinstance(f, Fault) else parse_fault(f, joints) for f in faults)
        if joints is not None:
            for f in self.faults:
                if f.joint is not None and f.joint not in joints:
                    raise FaultSpecError(f"--fault {f}: no joint {f.joint!r} (the config has: "
                                         f"{', '.join(joints)})")
        self._rng = random.Random(int(seed) * 7919 + 17)
        self._by_kind = {k: tuple(f for f in self.faults if f.kind == k) for k in KINDS}
        exits = [f.t_s for f in self._by_kind["exit"]]
        self.exit_t_s = min(exits) if exits else None

    def __bool__(self) -> bool:
        return bool(self.faults)

    def has(self, kind: str) -> bool:
        """Any fault of this kind (``drop``, ``delay``, ...)."""
        return bool(self._by_kind[kind])

    def reply_fate(self, joint: str, t_s: float) -> float | None:
        """None: drop this reply; otherwise the delay (s, 0: now) to send it with."""
        for f in self._by_kind["silent"]:
            if f.applies(joint, t_s):
                return None
        for f in self._by_kind["drop"]:
            if f.applies(joint, t_s) and self._rng.random() < f.value:
                return None
        delay = 0.0
        for f in self._by_kind["delay"]:
            if f.applies(joint, t_s):
                delay = max(delay, f.value)
        return delay

    def silent(self, joint: str, t_s: float) -> bool:
        return any(f.applies(joint, t_s) for f in self._by_kind["silent"])

    def apply(self, devices, t_s: float) -> None:
        """Switch on the device faults (error codes, stuck encoders) whose time has come."""
        for f in self._by_kind["error"]:
            for d in devices:
                if f.applies(d.joint, t_s) and d.forced_error is None:
                    d.forced_error = d.code(f.value) if f.value in ("overtemp", "overcurrent") else int(f.value)
                    d.set_error(d.forced_error)
        for f in self._by_kind["stuck"]:
            for d in devices:
                if f.applies(d.joint, t_s):
                    d.freeze_encoder()

    def exit_due(self, t_s: float) -> bool:
        return self.exit_t_s is not None and t_s >= self.exit_t_s - 1e-12
