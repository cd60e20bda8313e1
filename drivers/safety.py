"""Safety rules of the motor bus: limits, watchdog settings, signal handling.

On by default.  ``drivers.bus.MotorBus`` applies them; nothing here does I/O.

* Command limits (joint side, from ``MotorSpec.limits``) are checked BEFORE
  any frame of a cycle goes out: q_d is clamped to [q_min, q_max], qdot_d to
  +-qdot_max, tau_ff to +-tau_max, kp to [0, kp_max], kd to [0, kd_max].
  Each clamp is counted per field per motor (``MotorStats.clamped``).  With
  ``SafetyConfig.strict_limits`` a value beyond a limit raises ``LimitFault``
  instead.  NaN / inf raises ``EncodeError`` (never clamped, never sent).
* Soft limits: a measured q outside [q_min, q_max] on an enabled joint
  switches that joint to damping and raises ``SoftLimitFault``; a measured
  |qdot| beyond ``overspeed_tolerance`` * qdot_max the same, with
  ``OverspeedFault`` (0: not checked).
* Host watchdog: a motor that has not replied for ``watchdog_cycles``
  consecutive cycles raises ``WatchdogFault``.  Firmware timeouts are not
  trusted (many ship disabled; the one that exists makes the motor limp).
* Motor error codes raise ``MotorErrorFault``; CAN error frames, bus-off /
  error state and failed sends/receives raise ``BusFault``.
* Every way out of ``with MotorBus(...)`` (normal end, exception, Ctrl-C,
  SIGTERM via ``shutdown_signals``, lost bus) sends every motor damping, holds
  it ``damp_hold_s`` (re-sent every ``damp_resend_s``), then disables every
  motor; per motor, a failed send is retried and the drivers' replies confirm
  damping and disable (``MotorBus.stop_report``).  The disable waits up to
  ``stop_ack_timeout_s`` for the confirmations, sending the disable frames up
  to ``stop_attempts`` times to a motor that has not confirmed.  A hard kill
  (SIGKILL, power loss of the host) cannot send anything: that is what the
  firmware timeout is for, as a second layer.

Public API::

    @dataclass(frozen) SafetyConfig(watchdog_cycles=10, strict_limits=False,
        soft_limits=True, error_frames_fatal=True, damp_hold_s=0.05,
        zero_settle_s=1.0, zero_tolerance_rad=0.05, enable_retries=3,
        send_timeout_s=0.005, damp_resend_s=0.01, stop_ack_timeout_s=0.25,
        stop_attempts=3, overspeed_tolerance=1.2)
    class Terminated(SystemExit)      raised by the SIGTERM handler; .signum;
                                      exit code 128 + signum when uncaught
    shutdown_signals(signals=(SIGINT, SIGTERM)) -> context manager
        inside it SIGTERM raises Terminated and SIGINT raises
        KeyboardInterrupt in the main thread, so context managers' exits run;
        previous handlers are restored on exit.  Yields False (and does
        nothing) outside the main thread.
    signals_deferred() -> context manager yielding the list of signals held
        SIGINT/SIGTERM arriving inside are held (appended to the list) and
        re-delivered on exit.  MotorBus.close runs inside it: a further Ctrl-C
        cannot kill the safe stop, it only ends the damping hold early.
    clamp_command(limits, q_d, qdot_d, kp, kd, tau_ff, strict=False, joint=None)
        -> (q_d, qdot_d, kp, kd, tau_ff, clamped_field_names)
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
from dataclasses import dataclass
from typing import Iterator

from drivers.errors import EncodeError, LimitFault
from drivers.motor import JointLimits


@dataclass(frozen=True)
class SafetyConfig:
    watchdog_cycles: int = 10
    strict_limits: bool = False
    soft_limits: bool = True
    error_frames_fatal: bool = True
    damp_hold_s: float = 0.05
    zero_settle_s: float = 1.0
    zero_tolerance_rad: float = 0.05
    enable_retries: int = 3
    send_timeout_s: float = 0.005
    damp_resend_s: float = 0.01         # shorter than any drive's command timeout
    stop_ack_timeout_s: float = 0.25    # > an ODrive heartbeat period (0.1 s by default)
    stop_attempts: int = 3
    overspeed_tolerance: float = 1.2    # x qdot_max (ODrive's vel_limit_tolerance default); 0: off

    def __post_init__(self) -> None:
        if int(self.watchdog_cycles) < 1:
            raise ValueError("SafetyConfig.watchdog_cycles must be >= 1")
        for name in ("damp_hold_s", "zero_settle_s", "zero_tolerance_rad", "send_timeout_s",
                     "stop_ack_timeout_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"SafetyConfig.{name} must be a finite number >= 0")
        if not (isinstance(self.damp_resend_s, (int, float)) and 0 < self.damp_resend_s < math.inf):
            raise ValueError("SafetyConfig.damp_resend_s must be a finite number > 0")
        if int(self.enable_retries) < 1:
            raise ValueError("SafetyConfig.enable_retries must be >= 1")
        if int(self.stop_attempts) < 1:
            raise ValueError("SafetyConfig.stop_attempts must be >= 1")
        o = self.overspeed_tolerance
        if not (isinstance(o, (int, float)) and (o == 0 or 1 <= o < math.inf)):
            raise ValueError(f"SafetyConfig.overspeed_tolerance must be 0 (off) or a finite number >= 1, got {o!r}")


class Terminated(SystemExit):
    """SIGTERM (or another handled signal) as an exception, so ``with`` blocks
    and ``finally`` clauses run.  Not an ``Exception``: ``except Exception``
    in user code does not swallow it."""

    def __init__(self, signum: int = signal.SIGTERM) -> None:
        self.signum = int(signum)
        super().__init__(128 + self.signum)

    def __str__(self) -> str:
        try:
            name = signal.Signals(self.signum).name
        except ValueError:
            name = str(self.signum)
        return f"terminated by {name}"


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _raise_for(signum: int, frame) -> None:
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Terminated(signum)


@contextlib.contextmanager
def shutdown_signals(signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)
                     ) -> Iterator[bool]:
    if not _in_main_thread():
        yield False
        return
    previous = {s: signal.getsignal(s) for s in signals}
    try:
        for s in signals:
            signal.signal(s, _raise_for)
        yield True
    finally:
        for s, h in previous.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)


@contextlib.contextmanager
def signals_deferred(signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)
                     ) -> Iterator[list[int]]:
    pending: list[int] = []
    if not _in_main_thread():
        yield pending
        return
    previous = {s: signal.getsignal(s) for s in signals}
    try:
        for s in signals:
            signal.signal(s, lambda signum, frame: pending.append(signum))
        yield pending
    finally:
        for s, h in previous.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)
        for s in dict.fromkeys(pending):
            signal.raise_signal(s)  # delivered to the restored handler


def _check(name: str, x: float) -> None:
    if x != x or x in (math.inf, -math.inf):
        raise EncodeError(name, x)


def clamp_command(limits: JointLimits, q_d: float, qdot_d: float, kp: float, kd: float,
                  tau_ff: float, strict: bool = False, joint: str | None = None
                  ) -> tuple[float, float, float, float, float, tuple[str, ...]]:
    """Apply the joint limits to one command (joint side).

    Raises EncodeError for NaN / inf, LimitFault in strict mode, else clamps
    and returns the names of the clamped fields ("q_d", "qdot_d", "kp",
    "kd", "tau_ff").
    """
    try:
        lim = limits
        clamped: tuple[str, ...] = ()
        if not lim.q_min_rad <= q_d <= lim.q_max_rad:
            _check("q_d", q_d)
            clamped = ("q_d",)
            q_d = lim.q_min_rad if q_d < lim.q_min_rad else lim.q_max_rad
        m = lim.qdot_max_rad_s
        if not -m <= qdot_d <= m:
            _check("qdot_d", qdot_d)
            clamped = (*clamped, "qdot_d")
            qdot_d = -m if qdot_d < -m else m
        if not 0.0 <= kp <= lim.kp_max_Nm_per_rad:
            _check("kp", kp)
            clamped = (*clamped, "kp")
            kp = 0.0 if kp < 0.0 else lim.kp_max_Nm_per_rad
        if not 0.0 <= kd <= lim.kd_max_Nm_s_per_rad:
            _check("kd", kd)
            clamped = (*clamped, "kd")
            kd = 0.0 if kd < 0.0 else lim.kd_max_Nm_s_per_rad
        m = lim.tau_max_Nm
        if not -m <= tau_ff <= m:
            _check("tau_ff", tau_ff)
            clamped = (*clamped, "tau_ff")
            tau_ff = -m if tau_ff < -m else m
    except TypeError as e:
        raise EncodeError("command", (q_d, qdot_d, kp, kd, tau_ff), f"not a number ({e})") \
            from None
    if clamped and strict:
        raise LimitFault(f"command outside limits: {', '.join(clamped)}", joint)
    return q_d, qdot_d, kp, kd, tau_ff, clamped
