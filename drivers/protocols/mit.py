"""MIT Mini Cheetah protocol: pure codec (bytes <-> values, no I/O) + adapter.

Used by both sides: the host driver (``encode_command``, ``decode_reply``) and
the emulator (``decode_command``, ``encode_reply``).  Imports only the standard
library and ``drivers.protocols.base`` / ``drivers.errors`` (equally pure).
All values are MOTOR side, as packed on the wire (after the actuator's own
gearbox, before any external reduction to the joint).

Wire format (bgkatz motorcontrol; T-Motor / CubeMars AK "MIT mode"; Damiao)
---------------------------------------------------------------------------
11-bit ids.  Command to the motor's CAN id, DLC 8, big-endian bit packing::

    [p15:8][p7:0][v11:4][v3:0|kp11:8][kp7:0][kd11:4][kd3:0|t11:8][t7:0]

p 16 bit, v/kp/kd/t_ff 12 bit.  Each field scales linearly over its range::

    u = round_half_up((x - min) * (2**bits - 1) / (max - min))    (encode)
    x = u * (max - min) / (2**bits - 1) + min                     (decode)

so a decoded value is within half a step ``(max - min) / (2**bits - 1) / 2``
of the encoded one.  (bgkatz firmware truncates instead of rounding, so its
own packing can differ from ours by one LSB; the decode is identical.)

Reply to the master id (default 0), ``layout`` (``reply_layout`` in config):

* ``"ak"`` (bgkatz, T-Motor AK v1: DLC 6; CubeMars AK v2+: DLC 8)::

      [id][p15:8][p7:0][v11:4][v3:0|t11:8][t7:0]  +  [temperature][error]

  temperature: signed int8, degC (the CubeMars manual documents the same
  byte as int8 -20..127 degC; readers that take it unsigned agree on 0..127).
  error: ``MIT_ERRORS`` (CubeMars AK manual v1.0.8 section 5; 0 = no fault).
* ``"damiao"`` (Damiao DM-J series), always DLC 8::

      [ERR7:4|id3:0][p15:8][p7:0][v11:4][v3:0|t11:8][t7:0][T_MOS][T_rotor]

  ERR is a status nibble, ``DAMIAO_STATUS``: 0 disabled, 1 enabled, 8..14
  faults.  Only the low 4 bits of the motor id are echoed.  Both
  temperatures are unsigned degC; ``temperature_C`` is T_MOS,
  ``temperature_rotor_C`` the rotor.

Special frames (8 bytes, motor id): ``FF FF FF FF FF FF FF xx`` with xx = FC
enter motor mode, FD exit, FE set zero (not persistent on many firmwares),
FB clear error (Damiao only).  The driver replies to them like to a command.
A command whose packing would collide with one of them (p, v, kp, kd at
their maxima and t_ff raw 0xFFB..0xFFE) is sent with t_ff raw 0xFFA and
reported as clamped ("t_ff").

Hand-computed vectors (AK80-9 v2 ranges: p +-12.5, v +-50, kp 0..500,
kd 0..5, t +-18) are derived bit by bit in tests/drivers/test_mit_codec.py.

Public API::

    P_BITS, V_BITS, KP_BITS, KD_BITS, T_BITS = 16, 12, 12, 12, 12
    @dataclass(frozen) MitRanges(p_min_rad, p_max_rad, v_min_rad_s, v_max_rad_s,
                                 kp_min, kp_max, kd_min, kd_max, t_min_Nm, t_max_Nm)
        .step(field) -> float          one quantisation step of "p_des", "v_des",
                                       "kp", "kd", "t_ff" (the reply's p/v/t use
                                       the p_des/v_des/t_ff steps)
    @dataclass(frozen) MitCommand(p_des_rad, v_des_rad_s, kp, kd, t_ff_Nm)
    @dataclass(frozen) MitReply(motor_id, p_rad, v_rad_s, t_Nm,
                                temperature_C=None, error=None,
                                temperature_rotor_C=None)
    class Special(IntEnum): ENTER_MOTOR_MODE=0xFC, EXIT_MOTOR_MODE=0xFD,
                            SET_ZERO=0xFE, CLEAR_ERROR=0xFB   (.frame -> bytes)
    class ReplyLayout(str, Enum): AK="ak", DAMIAO="damiao"
    MIT_ERRORS: dict[int, str];  DAMIAO_STATUS: dict[int, str]
    is_fault(error, layout) -> bool;  error_name(error, layout) -> str
    encode_command(cmd, ranges) -> (bytes, frozenset[str])   8 bytes + clamped
    pack_command(p, v, kp, kd, t, ranges) -> (bytes, frozenset[str])  same, floats
    decode_command(data, ranges) -> MitCommand | Special      (server side)
    encode_reply(reply, ranges, dlc=8, layout="ak") -> bytes   (server side)
    decode_reply(data, ranges, layout="ak", arbitration_id=None) -> MitReply
    wire_command(p, v, kp, kd, t, ranges) -> (p, v, kp, kd, t)  decode(pack(...)), no bytes
    wire_reply(p, v, t, ranges) -> (p, v, t)        the decoded reply values, no bytes
    special_frame(kind) -> bytes;  is_special(data) -> Special | None
    NamedTuple MitOptions(ranges, reply_dlc, layout)   one motor's MIT options, checked
    make_options(ranges, reply_dlc=8, reply_layout="ak") -> dict   a MotorSpec's ``options``
    spec_options(spec) -> MitOptions   the options of a MotorSpec, checked (ValueError naming
                                       the joint and the key); spec_ranges(spec) -> MitRanges
    class MitProtocol(Protocol)    adapter, registered as "mit"

Per-motor options (``MotorSpec.options``, from ``MitProtocol.spec_fields``: the actuator
catalogue's MIT keys): ``ranges`` (a ``MitRanges``, required), ``reply_dlc`` (6 or 8, default
8; a Damiao reply is always 8) and ``reply_layout`` ("ak" default, or "damiao"). The motor's
own id and the id it answers to are the generic ``MotorSpec.motor_id`` / ``master_id``.

Clamping: out-of-range command values are clamped to the range and the field
names ("p_des", "v_des", "kp", "kd", "t_ff") are returned.  NaN, inf or a
non-number raises ``EncodeError`` naming the field; no bytes are produced.
Decoding rejects a wrong DLC with ``FrameError`` naming the DLC and the
expected one.
"""

from __future__ import annotations

import math
from math import floor, isfinite   # not math.x(): compiled, a module's attribute is a lookup a call
from dataclasses import dataclass, field
from enum import Enum, IntEnum
from typing import Any, Literal, Mapping, NamedTuple

from drivers.errors import EncodeError, FrameError
from drivers.protocols.base import NO_CLAMP, REQUIRED, Frame, MotorReading, Protocol, tuple_new

P_BITS, V_BITS, KP_BITS, KD_BITS, T_BITS = 16, 12, 12, 12, 12

# field -> (MitRanges attribute of min, of max, bits).  The one table that both
# pack and unpack read.
FIELDS: dict[str, tuple[str, str, int]] = {
    "p_des": ("p_min_rad", "p_max_rad", P_BITS),
    "v_des": ("v_min_rad_s", "v_max_rad_s", V_BITS),
    "kp": ("kp_min", "kp_max", KP_BITS),
    "kd": ("kd_min", "kd_max", KD_BITS),
    "t_ff": ("t_min_Nm", "t_max_Nm", T_BITS),
}

MIT_ERRORS: dict[int, str] = {
    0: "none",
    1: "over-temperature",
    2: "over-current",
    3: "over-voltage",
    4: "under-voltage",
    5: "encoder fault",
    6: "phase current unbalance (hardware may be damaged)",
}

DAMIAO_STATUS: dict[int, str] = {
    0x0: "disabled",
    0x1: "enabled",
    0x8: "over-voltage",
    0x9: "under-voltage",
    0xA: "over-current",
    0xB: "MOS over-temperature",
    0xC: "rotor over-temperature",
    0xD: "communication lost",
    0xE: "overload",
}


class ReplyLayout(str, Enum):
    AK = "ak"
    DAMIAO = "damiao"


_DAMIAO = ReplyLayout.DAMIAO   # for pack_reply, per tick: an Enum member off its class costs ~70 ns


class Special(IntEnum):
    """The last byte of the special frames ``FF x7 + value``."""

    CLEAR_ERROR = 0xFB  # Damiao only
    ENTER_MOTOR_MODE = 0xFC
    EXIT_MOTOR_MODE = 0xFD
    SET_ZERO = 0xFE

    @property
    def frame(self) -> bytes:
        return b"\xff" * 7 + bytes((self.value,))


def special_frame(kind: Special) -> bytes:
    return Special(kind).frame


def is_special(data: bytes | bytearray) -> Special | None:
    """The special frame ``data`` is, or None."""
    if len(data) == 8 and data[:7] == b"\xff" * 7 and 0xFB <= data[7] <= 0xFE:
        return Special(data[7])
    return None


def is_fault(error: int | None, layout: ReplyLayout | str = ReplyLayout.AK) -> bool:
    if error is None:
        return False
    if ReplyLayout(layout) is ReplyLayout.DAMIAO:
        return error not in (0x0, 0x1)
    return error != 0


def error_name(error: int | None, layout: ReplyLayout | str = ReplyLayout.AK) -> str:
    if error is None:
        return "none"
    table = DAMIAO_STATUS if ReplyLayout(layout) is ReplyLayout.DAMIAO else MIT_ERRORS
    return table.get(error, f"unknown error code {error}")


@dataclass(frozen=True)
class MitRanges:
    """Packing ranges of one actuator model and firmware version (motor side).

    They come from the actuator catalogue (config), never from code.
    """

    p_min_rad: float
    p_max_rad: float
    v_min_rad_s: float
    v_max_rad_s: float
    kp_min: float
    kp_max: float
    kd_min: float
    kd_max: float
    t_min_Nm: float
    t_max_Nm: float
    # per field: (min, max, (2**bits-1)/(max-min), (max-min)/(2**bits-1), 2**bits-1)
    _scale: dict = field(init=False, repr=False, compare=False, hash=False)
    _fields: tuple = field(init=False, repr=False, compare=False, hash=False)   # _scale's, in FIELDS order

    def __post_init__(self) -> None:
        scale = {}
        for name, (lo_attr, hi_attr, bits) in FIELDS.items():
            lo, hi = getattr(self, lo_attr), getattr(self, hi_attr)
            for attr, v in ((lo_attr, lo), (hi_attr, hi)):
                if isinstance(v, bool) or not isinstance(v, (int, float)) \
                        or not math.isfinite(v):
                    raise ValueError(f"MitRanges.{attr} must be a finite number, got {v!r}")
            if not lo < hi:
                raise ValueError(f"MitRanges: {lo_attr} ({lo}) must be < {hi_attr} ({hi})")
            umax = (1 << bits) - 1
            scale[name] = (float(lo), float(hi), umax / (hi - lo), (hi - lo) / umax, umax)
        object.__setattr__(self, "_scale", scale)
        object.__setattr__(self, "_fields", tuple(scale[n] for n in ("p_des", "v_des", "kp", "kd", "t_ff")))

    def step(self, field_name: str) -> float:
        """One quantisation step of a field ("p_des", "v_des", "kp", "kd", "t_ff")."""
        return self._scale[field_name][3]


@dataclass(frozen=True)
class MitCommand:
    """One MIT command, motor side (what the 8 command bytes mean)."""

    p_des_rad: float = 0.0
    v_des_rad_s: float = 0.0
    kp: float = 0.0
    kd: float = 0.0
    t_ff_Nm: float = 0.0


@dataclass(frozen=True)
class MitReply:
    """One MIT reply, motor side."""

    motor_id: int
    p_rad: float
    v_rad_s: float
    t_Nm: float
    temperature_C: float | None = None
    error: int | None = None
    temperature_rotor_C: float | None = None


def _require_finite(name: str, x) -> None:
    """NaN, inf or not a number at all: an EncodeError naming the field, never a frame."""
    try:
        finite = isfinite(x)
    except TypeError:
        raise EncodeError(name, x, "not a number") from None
    if not finite:
        raise EncodeError(name, x)


def _quantise(name: str, x: float, sc: tuple, clamped: list | None) -> int:
    lo, hi, k, _, umax = sc
    if not lo <= x <= hi:  # also true for NaN
        _require_finite(name, x)
        if clamped is not None:
            clamped.append(name)
        x = lo if x < lo else hi
    u = int((x - lo) * k + 0.5)
    return umax if u > umax else u


def _unquantise(u: int, sc: tuple) -> float:
    return u * sc[3] + sc[0]


def pack_command(p_des_rad: float, v_des_rad_s: float, kp: float, kd: float,
                 t_ff_Nm: float, ranges: MitRanges) -> tuple[bytes, frozenset[str]]:
    """``encode_command`` on plain floats (the per-tick path)."""
    sp, sv, skp, skd, st = ranges._fields
    clamped: list[str] = []
    try:
        p = _quantise("p_des", p_des_rad, sp, clamped)
        v = _quantise("v_des", v_des_rad_s, sv, clamped)
        kpu = _quantise("kp", kp, skp, clamped)
        kdu = _quantise("kd", kd, skd, clamped)
        t = _quantise("t_ff", t_ff_Nm, st, clamped)
    except TypeError as e:  # e.g. None: comparisons fail before isfinite
        raise EncodeError("command", (p_des_rad, v_des_rad_s, kp, kd, t_ff_Nm),
                          f"not a number ({e})") from None
    if p == 0xFFFF and v == 0xFFF and kpu == 0xFFF and kdu == 0xFFF and 0xFFB <= t <= 0xFFE:
        t = 0xFFA  # would read as a special frame (FF x7 + FB..FE)
        clamped.append("t_ff")
    # the frame is one 64-bit big-endian word: [p 16][v 12][kp 12][kd 12][t 12]
    data = ((p << 48) | (v << 36) | (kpu << 24) | (kdu << 12) | t).to_bytes(8, "big")
    return data, (frozenset(clamped) if clamped else NO_CLAMP)


def encode_command(cmd: MitCommand, ranges: MitRanges) -> tuple[bytes, frozenset[str]]:
    """8 command bytes and the names of the fields that were clamped."""
    return pack_command(cmd.p_des_rad, cmd.v_des_rad_s, cmd.kp, cmd.kd, cmd.t_ff_Nm, ranges)


def decode_command(data: bytes | bytearray, ranges: MitRanges,
                   arbitration_id: int | None = None) -> MitCommand | Special:
    """Server side: a command frame's values, or the special frame it is."""
    cmd = unpack_command(data, ranges, arbitration_id)
    return cmd if cmd.__class__ is Special else MitCommand(*cmd)


def unpack_command(data: bytes | bytearray, ranges: MitRanges, arbitration_id: int | None = None,
                   clear_error: bool = True) -> tuple[float, float, float, float, float] | Special:
    """``decode_command`` as plain floats (p_des, v_des, kp, kd, t_ff): the emulator's per-tick
    path. ``clear_error=False``: ``FF x7 FB`` is the command its bits say (bgkatz and AK firmware
    have no clear-error frame: there it is a command at nearly full scale), not Damiao's."""
    if len(data) != 8:
        raise FrameError(f"MIT command needs 8 bytes, got {len(data)}",
                         arbitration_id, len(data))
    if data[0] == 0xFF:
        special = is_special(data)
        if special is not None and (clear_error or special is not Special.CLEAR_ERROR):
            return special
    sp, sv, skp, skd, st = ranges._fields
    w = int.from_bytes(data, "big")     # as pack_command: [p 16][v 12][kp 12][kd 12][t 12]
    return ((w >> 48) * sp[3] + sp[0], ((w >> 36) & 0xFFF) * sv[3] + sv[0],
            ((w >> 24) & 0xFFF) * skp[3] + skp[0], ((w >> 12) & 0xFFF) * skd[3] + skd[0],
            (w & 0xFFF) * st[3] + st[0])


def wire_command(p_des_rad: float, v_des_rad_s: float, kp: float, kd: float, t_ff_Nm: float,
                 ranges: MitRanges) -> tuple[float, float, float, float, float]:
    """The values a driver decodes from ``pack_command(...)``, without the bytes (in-process
    emulation): each field clamped to its range and quantised to its step."""
    s = ranges._scale
    sp, sv, skp, skd, st = s["p_des"], s["v_des"], s["kp"], s["kd"], s["t_ff"]
    p = _quantise("p_des", p_des_rad, sp, None)
    v = _quantise("v_des", v_des_rad_s, sv, None)
    kpu = _quantise("kp", kp, skp, None)
    kdu = _quantise("kd", kd, skd, None)
    t = _quantise("t_ff", t_ff_Nm, st, None)
    if p == 0xFFFF and v == 0xFFF and kpu == 0xFFF and kdu == 0xFFF and 0xFFB <= t <= 0xFFE:
        t = 0xFFA  # as pack_command: never a special frame
    return (p * sp[3] + sp[0], v * sv[3] + sv[0], kpu * skp[3] + skp[0], kdu * skd[3] + skd[0],
            t * st[3] + st[0])


def wire_reply(p_rad: float, v_rad_s: float, t_Nm: float,
               ranges: MitRanges) -> tuple[float, float, float]:
    """The (p, v, t) a host decodes from ``encode_reply`` of these values, without the bytes."""
    s = ranges._scale
    sp, sv, st = s["p_des"], s["v_des"], s["t_ff"]
    return (_quantise("p", p_rad, sp, None) * sp[3] + sp[0],
            _quantise("v", v_rad_s, sv, None) * sv[3] + sv[0],
            _quantise("t", t_Nm, st, None) * st[3] + st[0])


def _byte(name: str, x: float | None, lo: int, hi: int) -> int:
    if x is None:
        return 0
    _require_finite(name, x)
    u = floor(x + 0.5)     # an int (x is finite)
    return lo if u < lo else hi if u > hi else u


def encode_reply(reply: MitReply, ranges: MitRanges, dlc: int = 8,
                 layout: ReplyLayout | str = ReplyLayout.AK) -> bytes:
    """Server side: the reply bytes (values clamped to the ranges)."""
    return pack_reply(reply.motor_id, reply.p_rad, reply.v_rad_s, reply.t_Nm, reply.temperature_C,
                      reply.error, ranges, dlc, ReplyLayout(layout), reply.temperature_rotor_C)


def pack_reply(motor_id: int, p_rad: float, v_rad_s: float, t_Nm: float,
               temperature_C: float | None, error: int | None, ranges: MitRanges, dlc: int,
               layout: ReplyLayout, temperature_rotor_C: float | None = None) -> bytes:
    """``encode_reply`` on plain values (the emulator's per-tick path)."""
    sp, sv, _, _, st = ranges._fields
    p = _quantise("p", p_rad, sp, None)
    v = _quantise("v", v_rad_s, sv, None)
    t = _quantise("t", t_Nm, st, None)
    # each layout's bytes in one go: [head][p15:8][p7:0][v11:4][v3:0|t11:8][t7:0] + its tail
    if layout is _DAMIAO:
        if dlc != 8:
            raise EncodeError("dlc", dlc, "Damiao replies are 8 bytes")
        status = _byte("error", error, 0, 0xF)
        return bytes(((status << 4) | (motor_id & 0xF), p >> 8, p & 0xFF, v >> 4,
                      ((v & 0xF) << 4) | (t >> 8), t & 0xFF,
                      _byte("temperature_C", temperature_C, 0, 255),
                      _byte("temperature_rotor_C", temperature_rotor_C, 0, 255)))
    if not 0 <= motor_id <= 0xFF:
        raise EncodeError("motor_id", motor_id, "must fit in one byte")
    if dlc == 6:
        return bytes((motor_id, p >> 8, p & 0xFF, v >> 4, ((v & 0xF) << 4) | (t >> 8), t & 0xFF))
    if dlc != 8:
        raise EncodeError("dlc", dlc, "MIT replies are 6 or 8 bytes")
    temp = _byte("temperature_C", temperature_C, -128, 127) & 0xFF
    return bytes((motor_id, p >> 8, p & 0xFF, v >> 4, ((v & 0xF) << 4) | (t >> 8), t & 0xFF,
                  temp, _byte("error", error, 0, 255)))


def decode_reply(data: bytes | bytearray, ranges: MitRanges,
                 layout: ReplyLayout | str = ReplyLayout.AK,
                 arbitration_id: int | None = None) -> MitReply:
    """Host side: a reply frame's values."""
    n = len(data)
    damiao = layout is ReplyLayout.DAMIAO or layout == "damiao"
    if damiao:
        if n != 8:
            raise FrameError(f"MIT reply (damiao layout) needs 8 bytes, got {n}",
                             arbitration_id, n)
    elif n != 6 and n != 8:
        if layout not in (ReplyLayout.AK, "ak"):
            ReplyLayout(layout)  # raises ValueError naming the bad layout
        raise FrameError(f"MIT reply needs 6 or 8 bytes, got {n}", arbitration_id, n)
    s = ranges._scale
    p, v, t = _reply_pvt(data, s["p_des"], s["v_des"], s["t_ff"])
    if damiao:
        return MitReply(data[0] & 0xF, p, v, t, float(data[6]), data[0] >> 4, float(data[7]))
    if n == 6:
        return MitReply(data[0], p, v, t)
    return MitReply(data[0], p, v, t, _int8(data[6]), data[7])


def _reply_pvt(data, sp: tuple, sv: tuple, st: tuple) -> tuple[float, float, float]:
    """p, v, t of a reply: [id][p15:8][p7:0][v11:4][v3:0|t11:8][t7:0]."""
    return (((data[1] << 8) | data[2]) * sp[3] + sp[0],
            ((data[3] << 4) | (data[4] >> 4)) * sv[3] + sv[0],
            (((data[4] & 0xF) << 8) | data[5]) * st[3] + st[0])


def _int8(b: int) -> float:
    return float(b - 256 if b > 127 else b)


# --- per-motor options (MotorSpec.options) ------------------------------------

OPTION_KEYS = ("ranges", "reply_dlc", "reply_layout")


class MitOptions(NamedTuple):
    """One MIT motor's options, checked: ``reply_dlc`` is the reply's length on the wire
    (8 for the Damiao layout whatever was given)."""

    ranges: MitRanges
    reply_dlc: int
    layout: ReplyLayout


def make_options(ranges: MitRanges, reply_dlc: int = 8,
                 reply_layout: ReplyLayout | str = "ak") -> dict[str, Any]:
    """A ``MotorSpec.options`` for an MIT motor (what ``MitProtocol.spec_fields`` gives from
    a catalogue entry)."""
    return {"ranges": ranges, "reply_dlc": reply_dlc, "reply_layout": reply_layout}


def spec_options(spec: Any) -> MitOptions:
    """The MIT options of a MotorSpec (``spec.options``), checked: a ValueError naming the
    joint and the missing or bad key."""
    joint = getattr(spec, "joint", "?")
    o = getattr(spec, "options", None)
    if o is None:
        o = {}
    if not isinstance(o, Mapping):
        raise ValueError(f"joint {joint!r}: protocol 'mit' options must be a mapping "
                         f"({', '.join(OPTION_KEYS)}), got {type(o).__name__}")
    unknown = sorted(str(k) for k in o if k not in OPTION_KEYS)
    if unknown:
        raise ValueError(f"joint {joint!r}: protocol 'mit' has no option {unknown[0]!r} "
                         f"(known: {', '.join(OPTION_KEYS)})")
    ranges = o.get("ranges")
    if not isinstance(ranges, MitRanges):
        what = "needs" if ranges is None else f"got {type(ranges).__name__} for"
        raise ValueError(f"joint {joint!r}: protocol 'mit' {what} option 'ranges' "
                         f"(a MitRanges: the actuator's packing ranges)")
    try:
        layout = ReplyLayout(o.get("reply_layout", ReplyLayout.AK))
    except ValueError:
        raise ValueError(f"joint {joint!r}: protocol 'mit' option 'reply_layout' must be "
                         f"'ak' or 'damiao', got {o.get('reply_layout')!r}") from None
    dlc = o.get("reply_dlc", 8)
    if isinstance(dlc, bool) or dlc not in (6, 8):
        raise ValueError(f"joint {joint!r}: protocol 'mit' option 'reply_dlc' must be 6 or 8, "
                         f"got {dlc!r}")
    return MitOptions(ranges, 8 if layout is ReplyLayout.DAMIAO else int(dlc), layout)


def spec_ranges(spec: Any) -> MitRanges:
    """The packing ranges of an MIT MotorSpec (``spec_options(spec).ranges``)."""
    return spec_options(spec).ranges


def _entry_ranges(entry: Mapping[str, Any]) -> MitRanges:
    """The packing ranges of a validated catalogue entry."""
    return MitRanges(*(entry[k] for lo, hi, _ in FIELDS.values() for k in (lo, hi)))


# --- adapter ----------------------------------------------------------------


class MitProtocol(Protocol):
    """One MIT-protocol motor: ``spec.motor_id``, ``spec.master_id`` (the id it
    answers to) and its options (``spec_options``: ``ranges``, ``reply_dlc`` 6 or 8,
    ``reply_layout`` "ak" default or "damiao"), checked when it is built.

    query_frames is a zero-gain, zero-torque command: the firmware answers it
    and, in rest mode, only stores it (bgkatz applies commands in motor mode
    only); in motor mode it makes the motor limp.  Sending it before
    ENTER_MOTOR_MODE also clears the firmware's stored command, which is what
    removes the "initial kick" on enable.
    """

    name = "mit"

    # the catalogue's MIT keys: the packing ranges (per model AND firmware version) and the reply
    actuator_keys = {"reply_dlc": (Literal[6, 8], 8),
                     "reply_layout": (Literal["ak", "damiao"], "ak"),   # where the 8-byte reply keeps id, error, temperature
                     **{f"{lo}": (float, REQUIRED) for lo, _, _ in FIELDS.values()},
                     **{f"{hi}": (float, REQUIRED) for _, hi, _ in FIELDS.values()}}

    @classmethod
    def check_actuator(cls, entry):
        for lo, hi, _ in FIELDS.values():
            if not entry[lo] < entry[hi]:
                raise ValueError(f"{lo} ({entry[lo]}) must be less than {hi} ({entry[hi]})")

    @classmethod
    def spec_fields(cls, entry):
        return {"options": make_options(_entry_ranges(entry), entry["reply_dlc"], entry["reply_layout"])}

    @classmethod
    def reply_data_length(cls, spec):
        return spec_options(spec).reply_dlc

    @classmethod
    def command_torque_max_Nm(cls, entry):
        return max(abs(entry["t_min_Nm"]), abs(entry["t_max_Nm"]))

    # -- scan: exit motor mode, which every MIT firmware answers with a reply, without moving ------
    @classmethod
    def scan_frames(cls, motor_id):
        return [Frame(int(motor_id), Special.EXIT_MOTOR_MODE.frame)]

    # -- capture decoding: commands to motor_id, replies on master_id with the motor in byte 0 ----
    @classmethod
    def describe_frame(cls, arbitration_id, data, is_remote, specs, forced=False, entry=None):
        specs = list(specs)
        by_cmd = {s.motor_id: s for s in specs}
        masters: dict[int, list] = {}
        for s in specs:
            masters.setdefault(s.master_id, []).append(s)
        if forced and not masters:
            masters[0] = []
        fallback = _entry_ranges(entry) if entry is not None else (
            spec_ranges(specs[0]) if forced and specs else None)
        if forced:
            reply = arbitration_id in masters and len(data) in (6, 8) and not is_remote
        elif is_remote:
            return None
        elif arbitration_id in by_cmd:
            reply = False
        elif arbitration_id in masters:
            reply = True
        else:
            return None
        if reply:
            return cls._describe_reply(data, masters.get(arbitration_id, []), fallback)
        return cls._describe_command(arbitration_id, data, by_cmd.get(arbitration_id), fallback)

    @classmethod
    def _describe_command(cls, arbitration_id, data, spec, fallback):
        out = {"direction": "to motor", "kind": "command", "motor_id": arbitration_id, "spec": spec,
               "values": {}, "motor": {}}
        special = is_special(data)
        if special is not None:
            out.update(kind="special", values={"special": special.name})
            return out
        ranges = spec_ranges(spec) if spec is not None else fallback
        if ranges is None:
            out["error"] = "no ranges for this ID (not in the joint map; --actuator)"
            return out
        try:
            c = decode_command(data, ranges, arbitration_id)
        except (FrameError, EncodeError) as e:
            out["error"] = str(e)
            return out
        out["values"] = out["motor"] = {"p_des_rad": c.p_des_rad, "v_des_rad_s": c.v_des_rad_s, "kp": c.kp,
                                        "kd": c.kd, "t_ff_Nm": c.t_ff_Nm}
        return out

    @classmethod
    def _describe_reply(cls, data, specs, fallback):
        out = {"direction": "from motor", "kind": "reply", "motor_id": None, "spec": None,
               "values": {}, "motor": {}}
        if len(data) not in (6, 8):
            out["error"] = f"MIT reply needs 6 or 8 bytes, got {len(data)}"
            return out
        spec = next((s for s in specs if s.motor_id == data[0]), None)
        if spec is None:  # Damiao echoes the low nibble only
            spec = next((s for s in specs if spec_options(s).layout is ReplyLayout.DAMIAO
                         and (s.motor_id & 0xF) == (data[0] & 0xF)), None)
        opts = spec_options(spec) if spec is not None else None
        layout = opts.layout.value if opts is not None else "ak"
        ranges = opts.ranges if opts is not None else fallback
        out.update(motor_id=spec.motor_id if spec is not None else data[0], spec=spec)
        if ranges is None:
            out["error"] = "no ranges for this motor (not in the joint map; --actuator)"
            return out
        try:
            r = decode_reply(data, ranges, layout)
        except FrameError as e:
            out["error"] = str(e)
            return out
        out["values"] = {"p_rad": r.p_rad, "v_rad_s": r.v_rad_s, "t_Nm": r.t_Nm,
                         "temperature_C": r.temperature_C, "error": r.error,
                         "error_text": None if r.error is None else
                         error_name(r.error, layout) if is_fault(r.error, layout) else "none"}
        if layout == "damiao" and r.error is not None and not is_fault(r.error, layout):
            out["values"]["status"] = error_name(r.error, layout)   # disabled / enabled
        out["motor"] = {"p_rad": r.p_rad, "v_rad_s": r.v_rad_s, "t_Nm": r.t_Nm}
        return out

    @classmethod
    def scan_reply(cls, arbitration_id, data, asked, specs, reply_ids=None):
        masters = set(reply_ids) if reply_ids else ({s.master_id for s in specs} or {0})
        if arbitration_id not in masters or len(data) not in (6, 8) or is_special(data):
            return None
        mid = data[0]
        if asked is not None and mid != asked and (mid & 0x0F) == (asked & 0x0F):
            mid = asked  # Damiao: byte 0 is status << 4 | the ID's low nibble
        return mid

    @classmethod
    def scan_decode(cls, arbitration_id, data, spec, entry):
        opts = spec_options(spec) if spec is not None else None
        layout = opts.layout.value if opts is not None else "ak"
        ranges = opts.ranges if opts is not None else (
            _entry_ranges(entry) if entry is not None else None)
        if ranges is None:     # no ranges: what the bytes say without them
            out = {"raw": True}
            if len(data) == 8 and layout == "ak":
                out.update(temperature_C=float(_int8(data[6])), error=data[7],
                           error_text=error_name(data[7], layout))
            return out
        try:
            r = decode_reply(data, ranges, layout)
        except FrameError as e:
            return {"raw": True, "notes": [str(e)]}
        out = {"p_rad": r.p_rad, "v_rad_s": r.v_rad_s, "t_Nm": r.t_Nm, "temperature_C": r.temperature_C,
               "error": r.error, "notes": []}
        if opts is not None and len(data) != opts.reply_dlc:
            out["notes"].append(f"reply DLC {len(data)}, joint map says {opts.reply_dlc}")
        if r.error is not None:
            out["error_text"] = error_name(r.error, layout) if is_fault(r.error, layout) else "none"
        if layout == "damiao" and r.error is not None:
            out["state"] = {0: "disabled", 1: "enabled"}.get(r.error, "fault")
        else:
            out["state"] = "fault" if is_fault(r.error, layout) else "answers"
        return out

    def __init__(self, spec) -> None:
        super().__init__(spec)
        ranges, self.reply_dlc, self.layout = spec_options(spec)   # ValueError naming the key
        self.ranges = ranges
        self.motor_id = int(spec.motor_id)
        self.master_id = int(getattr(spec, "master_id", 0))
        if not 0 <= self.motor_id <= 0x7FF or not 0 <= self.master_id <= 0x7FF:
            raise ValueError(f"joint {spec.joint!r}: MIT ids must be 11-bit")
        self.demux_mask = 0x0F if self.layout is ReplyLayout.DAMIAO else 0xFF
        self._damiao = self.layout is ReplyLayout.DAMIAO
        sc = ranges._scale
        self._scale = (sc["p_des"], sc["v_des"], sc["t_ff"])
        mid = self.motor_id
        self._enter = [Frame(mid, Special.ENTER_MOTOR_MODE.frame)]
        self._exit = [Frame(mid, Special.EXIT_MOTOR_MODE.frame)]
        self._zero = [Frame(mid, Special.SET_ZERO.frame)]
        self._query = [Frame(mid, pack_command(0.0, 0.0, 0.0, 0.0, 0.0, ranges)[0])]


    def driver_mode(self, reading: MotorReading | None) -> str | None:
        """Damiao replies carry the status nibble (0 disabled, 1 enabled, else a fault code)."""
        if not self._damiao or reading is None or reading.error is None:
            return None
        return {0: "disabled", 1: "enabled"}.get(reading.error, "fault")

    def confirms(self, kind, arbitration_id, reading):
        """The driver answers every frame, special frames too: a reply after ours confirms it.
        An AK reply carries no mode (a reply to an earlier frame still in flight reads the
        same); a Damiao reply says it: a disable is confirmed only by a status other than
        enabled."""
        if reading is None:
            return False
        return not (kind == "disable" and self._damiao and reading.error == 1)

    def reply_ids(self) -> tuple[int, ...]:
        return (self.master_id,)

    def demux_key(self) -> int:
        return self.motor_id & self.demux_mask

    def command_frames(self, p_des_rad, v_des_rad_s, kp, kd, t_ff_Nm):
        data, clamped = pack_command(p_des_rad, v_des_rad_s, kp, kd, t_ff_Nm, self.ranges)
        # Frame(self.motor_id, data): a standard data frame, not remote, no dlc, not FD
        return [tuple_new(Frame, (self.motor_id, data, False, None, False))], clamped

    def enable_frames(self):
        return self._enter

    def disable_frames(self):
        return self._exit

    def zero_frames(self):
        return self._zero

    def query_frames(self):
        return self._query

    def parse(self, arbitration_id, data):
        n = len(data)
        if n != self.reply_dlc:
            raise FrameError(f"MIT reply from motor {self.motor_id} needs "
                             f"{self.reply_dlc} bytes (reply_dlc in config), got {n}",
                             arbitration_id, n)
        sp, sv, st = self._scale
        p, v, t = _reply_pvt(data, sp, sv, st)
        if n == 6:
            return MotorReading(p, v, t)
        if self._damiao:
            err = data[0] >> 4      # status 0, 1 (disabled, enabled): no fault
            return tuple_new(MotorReading, (p, v, t, float(data[6]), err, err > 1))
        err = data[7]
        return tuple_new(MotorReading, (p, v, t, _int8(data[6]), err, err != 0))

    def error_name(self, code):
        return error_name(code, self.layout)

    def is_fault(self, code):
        return is_fault(code, self.layout)     # Damiao: status 0 disabled / 1 enabled are none
