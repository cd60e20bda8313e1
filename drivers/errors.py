"""Exceptions raised by ``drivers`` (one tree, one base class).

Public API::

    DriverError(Exception)                  base of everything drivers raises
    ├── FrameError(DriverError, ValueError)  malformed / short / wrong-DLC frame
    ├── EncodeError(DriverError, ValueError) NaN / inf / unencodable value
    ├── ProtocolNotFound(DriverError, LookupError)  unknown protocol name
    └── SafetyFault(DriverError)             .reason, .joint (None: not one joint)
        ├── SoftLimitFault                   joint crossed a position soft limit
        ├── LimitFault                       command outside limits (strict mode)
        ├── WatchdogFault                    motor silent for N cycles
        ├── MotorErrorFault                  driver reported an error code (.code)
        └── BusFault                         error frame, bus-off, send/recv failed
                                             (.channel)

A cycle that finds several faults raises the first; the others are in its
``also`` list, and every fault ever raised is in ``MotorBus.faults``.
Every ``SafetyFault`` leaving ``MotorBus.cycle`` has already put the affected
joint(s) in damping; leaving the ``with MotorBus(...)`` block then damps and
disables every motor.  Catching a fault and carrying on is allowed but the
faulted joints stay in damping until ``MotorBus.enable`` is called again.
"""

from __future__ import annotations


class DriverError(Exception):
    """Base class of every exception raised by ``drivers``."""


class FrameError(DriverError, ValueError):
    """A received frame cannot be decoded.

    The message names the arbitration id, the DLC and what was expected.
    """

    def __init__(self, reason: str, arbitration_id: int | None = None,
                 dlc: int | None = None) -> None:
        self.reason = reason
        self.arbitration_id = arbitration_id
        self.dlc = dlc
        where = []
        if arbitration_id is not None:
            where.append(f"id 0x{arbitration_id:03X}")
        if dlc is not None:
            where.append(f"DLC {dlc}")
        prefix = f"frame {' '.join(where)}: " if where else "frame: "
        super().__init__(prefix + reason)


class EncodeError(DriverError, ValueError):
    """A value cannot be put on the wire (NaN, inf, wrong type); names the field."""

    def __init__(self, field: str, value: object, reason: str = "not finite") -> None:
        self.field = field
        self.value = value
        super().__init__(f"cannot encode {field}={value!r}: {reason}")


class ProtocolNotFound(DriverError, LookupError):
    """``get_protocol(name)`` with a name that is not registered."""


class SafetyFault(DriverError):
    """A safety rule was broken.  ``reason`` says which; ``joint`` is the joint
    concerned, or None when the fault is not about one joint (a bus)."""

    kind = "safety"

    def __init__(self, reason: str, joint: str | None = None) -> None:
        self.reason = reason
        self.joint = joint
        self.also: list[SafetyFault] = []
        who = f"joint {joint!r}: " if joint is not None else ""
        super().__init__(f"{self.kind} fault: {who}{reason}")


class SoftLimitFault(SafetyFault):
    """A measured joint position is outside [q_min_rad, q_max_rad]."""

    kind = "soft-limit"


class OverspeedFault(SafetyFault):
    """A measured joint speed is beyond qdot_max_rad_s times SafetyConfig.overspeed_tolerance
    (a drive's overspeed trip, as ODrive's vel_limit * vel_limit_tolerance)."""

    kind = "overspeed"


class LimitFault(SafetyFault):
    """A command is outside the joint limits and the bus is in strict mode
    (``SafetyConfig.strict_limits``); by default such values are clamped."""

    kind = "limit"


class WatchdogFault(SafetyFault):
    """A motor has not replied for ``SafetyConfig.watchdog_cycles`` cycles."""

    kind = "watchdog"


class MotorErrorFault(SafetyFault):
    """The motor driver reported an error code (``code``, ``name``)."""

    kind = "motor-error"

    def __init__(self, reason: str, joint: str | None = None,
                 code: int | None = None) -> None:
        self.code = code
        super().__init__(reason, joint)


class BusFault(SafetyFault):
    """CAN error frame, bus-off / error-passive state, failed send or receive,
    interface down.  ``channel`` names the bus."""

    kind = "bus"

    def __init__(self, reason: str, channel: str | None = None,
                 joint: str | None = None) -> None:
        self.channel = channel
        where = f"channel {channel!r}: " if channel is not None else ""
        super().__init__(where + reason, joint)
