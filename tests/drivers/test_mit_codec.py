"""MIT Mini Cheetah codec: hand-computed golden frames, round trips, edges.

Every vector below is computed by hand from the bit layout, with the AK80-9
firmware-v2 ranges (p +-12.5 rad, v +-50 rad/s, kp 0..500, kd 0..5,
t +-18 N*m):

    u = round((x - min) * (2**bits - 1) / (max - min))
    command: [p15:8][p7:0][v11:4][v3:0|kp11:8][kp7:0][kd11:4][kd3:0|t11:8][t7:0]
    reply:   [id][p15:8][p7:0][v11:4][v3:0|t11:8][t7:0][temp][err]

The vectors avoid exact .5 ties (x = 0 on a symmetric range is one: 32767.5),
where the result would depend on float rounding rather than on the layout.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from drivers_helpers import AK80_9
from drivers.errors import EncodeError, FrameError
from drivers.protocols import mit
from drivers.protocols.mit import MitCommand, MitRanges, MitReply, Special

# -- golden command frames -----------------------------------------------------
#
# A: p=-12.5 (min) -> 0x0000; v=+50 (max) -> 0xFFF; kp=0 -> 0x000; kd=5 (max)
#    -> 0xFFF; t=+18 (max) -> 0xFFF
#    bytes: 00 00 | FF | F<<4|0 = F0 | 00 | FF | F<<4|F = FF | FF
# B: p=+12.5 -> 0xFFFF; v=-50 -> 0x000; kp=500 -> 0xFFF; kd=0 -> 0x000;
#    t=-18 -> 0x000
#    bytes: FF FF | 00 | 0<<4|F = 0F | FF | 00 | 0<<4|0 = 00 | 00
# C: p=1.0:  13.5 * 65535/25 = 35388.9 -> 35389 = 0x8A3D
#    v=-3.0: 47 * 4095/100  = 1924.65 -> 1925  = 0x785
#    kp=20:  20 * 4095/500  = 163.8   -> 164   = 0x0A4
#    kd=0.5: 0.5 * 4095/5   = 409.5   -> 410   = 0x19A   (819 exact: no float tie)
#    t=2.0:  20 * 4095/36   = 2275.0  -> 2275  = 0x8E3
#    bytes: 8A 3D | 78 | 5<<4|0 = 50 | A4 | 19 | A<<4|8 = A8 | E3
# D: p=-2.0: 10.5 * 2621.4  = 27524.7 -> 27525 = 0x6B85
#    v=10.0: 60 * 40.95     = 2457.0  -> 2457  = 0x999
#    kp=100: 100 * 8.19     = 819.0   -> 819   = 0x333
#    kd=1.0: 1 * 819        = 819     -> 0x333
#    t=-5.0: 13 * 113.75    = 1478.75 -> 1479  = 0x5C7
#    bytes: 6B 85 | 99 | 9<<4|3 = 93 | 33 | 33 | 3<<4|5 = 35 | C7
GOLDEN_COMMANDS = [
    (MitCommand(-12.5, 50.0, 0.0, 5.0, 18.0), "0000fff000ffffff"),
    (MitCommand(12.5, -50.0, 500.0, 0.0, -18.0), "ffff000fff000000"),
    (MitCommand(1.0, -3.0, 20.0, 0.5, 2.0), "8a3d7850a419a8e3"),
    (MitCommand(-2.0, 10.0, 100.0, 1.0, -5.0), "6b85999333 3335c7".replace(" ", "")),
]


@pytest.mark.parametrize("cmd,hexdata", GOLDEN_COMMANDS)
def test_command_golden_bytes(cmd, hexdata):
    data, clamped = mit.encode_command(cmd, AK80_9)
    assert data.hex() == hexdata
    assert clamped == frozenset()


@pytest.mark.parametrize("cmd,hexdata", GOLDEN_COMMANDS)
def test_command_golden_decode(cmd, hexdata):
    back = mit.decode_command(bytes.fromhex(hexdata), AK80_9)
    for name, f in (("p_des_rad", "p_des"), ("v_des_rad_s", "v_des"), ("kp", "kp"),
                    ("kd", "kd"), ("t_ff_Nm", "t_ff")):
        assert abs(getattr(back, name) - getattr(cmd, name)) <= AK80_9.step(f) / 2 + 1e-12


# -- golden replies ------------------------------------------------------------
#
# id 1, p=1.0 -> 0x8A3D, v=-3.0 -> 0x785, t=2.0 -> 0x8E3 (as in C above)
#   [01][8A][3D][78][5<<4|8 = 58][E3] + temperature 35 = 0x23, error 0
# temperature is int8: 0xEC = 236 - 256 = -20 degC.  error 2 = over-current.
# Damiao: [status<<4 | id] = 1<<4|1 = 0x11 (enabled), T_MOS 40 = 0x28, T_rotor 0x23.

def test_reply_golden_8_bytes():
    r = MitReply(1, 1.0, -3.0, 2.0, 35.0, 0)
    assert mit.encode_reply(r, AK80_9, dlc=8).hex() == "018a3d7858e32300"
    d = mit.decode_reply(bytes.fromhex("018a3d7858e32300"), AK80_9)
    assert d.motor_id == 1 and d.temperature_C == 35.0 and d.error == 0
    assert d.p_rad == pytest.approx(0x8A3D * 25 / 65535 - 12.5, abs=1e-12)
    assert d.v_rad_s == pytest.approx(0x785 * 100 / 4095 - 50, abs=1e-12)
    assert d.t_Nm == pytest.approx(0x8E3 * 36 / 4095 - 18, abs=1e-12)


def test_reply_golden_6_bytes():
    r = MitReply(1, 1.0, -3.0, 2.0)
    assert mit.encode_reply(r, AK80_9, dlc=6).hex() == "018a3d7858e3"
    d = mit.decode_reply(bytes.fromhex("018a3d7858e3"), AK80_9)
    assert d.temperature_C is None and d.error is None


def test_reply_temperature_is_signed_and_error_named():
    d = mit.decode_reply(bytes.fromhex("018a3d7858e3ec02"), AK80_9)
    assert d.temperature_C == -20.0
    assert d.error == 2 and mit.error_name(d.error) == "over-current"
    assert mit.is_fault(2) and not mit.is_fault(0) and not mit.is_fault(None)
    assert mit.encode_reply(MitReply(1, 1.0, -3.0, 2.0, -20.0, 2), AK80_9).hex() == \
        "018a3d7858e3ec02"


def test_error_table_matches_cubemars_manual():
    assert mit.MIT_ERRORS == {0: "none", 1: "over-temperature", 2: "over-current",
                              3: "over-voltage", 4: "under-voltage", 5: "encoder fault",
                              6: "phase current unbalance (hardware may be damaged)"}
    assert "unknown" in mit.error_name(42)


def test_damiao_layout():
    data = bytes.fromhex("118a3d7858e32823")
    d = mit.decode_reply(data, AK80_9, layout="damiao")
    assert (d.motor_id, d.error, d.temperature_C, d.temperature_rotor_C) == (1, 1, 40.0, 35.0)
    assert not mit.is_fault(d.error, "damiao")  # 1 = enabled
    assert mit.is_fault(0xA, "damiao") and mit.error_name(0xA, "damiao") == "over-current"
    back = mit.encode_reply(MitReply(1, 1.0, -3.0, 2.0, 40.0, 1, 35.0), AK80_9, 8, "damiao")
    assert back == data
    with pytest.raises(FrameError, match="8 bytes"):
        mit.decode_reply(data[:6], AK80_9, layout="damiao")


# -- special frames -------------------------------------------------------------

def test_special_frames():
    assert Special.ENTER_MOTOR_MODE.frame == bytes.fromhex("fffffffffffffffc")
    assert Special.EXIT_MOTOR_MODE.frame == bytes.fromhex("fffffffffffffffd")
    assert Special.SET_ZERO.frame == bytes.fromhex("fffffffffffffffe")
    for s in Special:
        assert mit.decode_command(s.frame, AK80_9) is s
        assert mit.is_special(s.frame) is s
    assert mit.is_special(bytes(8)) is None


def test_command_never_collides_with_a_special_frame():
    # every field at max and t raw = 0xFFC would read FF x7 FC = enter motor mode
    t = -18 + 0xFFC * 36 / 4095
    data, clamped = mit.pack_command(12.5, 50.0, 500.0, 5.0, t, AK80_9)
    assert mit.is_special(data) is None
    assert data.hex() == "fffffffffffffffa" and "t_ff" in clamped
    # t at its max is FF x8, which is no special frame: left alone
    data, clamped = mit.pack_command(12.5, 50.0, 500.0, 5.0, 18.0, AK80_9)
    assert data == b"\xff" * 8 and clamped == frozenset()


# -- clamping and non-finite values ---------------------------------------------

FIELD_ARGS = ["p_des", "v_des", "kp", "kd", "t_ff"]


def _args(field, value):
    args = dict(p_des=0.1, v_des=0.1, kp=1.0, kd=0.1, t_ff=0.1)
    args[field] = value
    return [args[f] for f in FIELD_ARGS]


@pytest.mark.parametrize("field", FIELD_ARGS)
def test_clamping_reports_the_field(field):
    lo, hi = (getattr(AK80_9, a) for a in mit.FIELDS[field][:2])
    for value, expect in ((hi + 100.0, hi), (lo - 100.0, lo)):
        data, clamped = mit.pack_command(*_args(field, value), AK80_9)
        assert clamped == {field}
        back = mit.decode_command(data, AK80_9)
        got = [back.p_des_rad, back.v_des_rad_s, back.kp, back.kd, back.t_ff_Nm][
            FIELD_ARGS.index(field)]
        assert got == pytest.approx(expect, abs=1e-9)


@pytest.mark.parametrize("field", FIELD_ARGS)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, None, "1.0"])
def test_non_finite_is_an_error_never_a_frame(field, bad):
    with pytest.raises(EncodeError) as e:
        mit.pack_command(*_args(field, bad), AK80_9)
    assert isinstance(e.value, ValueError)


def test_non_finite_names_the_field():
    with pytest.raises(EncodeError, match="kd"):
        mit.encode_command(MitCommand(0.0, 0.0, 1.0, math.nan, 0.0), AK80_9)
    with pytest.raises(EncodeError, match="temperature_C"):
        mit.encode_reply(MitReply(1, 0.0, 0.0, 0.0, math.inf, 0), AK80_9)


# -- malformed frames -----------------------------------------------------------

@pytest.mark.parametrize("n", [0, 1, 5, 7])
def test_short_reply_rejected_with_reason(n):
    with pytest.raises(FrameError) as e:
        mit.decode_reply(bytes(n), AK80_9, arbitration_id=0)
    msg = str(e.value)
    assert f"DLC {n}" in msg and "6 or 8" in msg and "0x000" in msg


@pytest.mark.parametrize("n", [0, 6, 7])
def test_short_command_rejected(n):
    with pytest.raises(FrameError, match="needs 8 bytes"):
        mit.decode_command(bytes(n), AK80_9)


def test_unknown_layout_is_rejected():
    with pytest.raises(ValueError):
        mit.decode_reply(bytes(5), AK80_9, layout="cybergear")


# -- ranges -------------------------------------------------------------------

def test_ranges_validated():
    with pytest.raises(ValueError, match="p_min_rad"):
        MitRanges(1.0, 1.0, -50, 50, 0, 500, 0, 5, -18, 18)
    with pytest.raises(ValueError, match="finite"):
        MitRanges(-12.5, math.nan, -50, 50, 0, 500, 0, 5, -18, 18)
    assert AK80_9.step("p_des") == 25 / 65535


# -- round trips (property tests) -----------------------------------------------

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@st.composite
def ranges(draw):
    vals = []
    for _ in range(5):
        lo = draw(st.floats(-1e3, 1e3, allow_nan=False))
        span = draw(st.floats(1e-2, 2e3, allow_nan=False))
        vals += [lo, lo + span]
    return MitRanges(*vals)


def _within(x, field, r):
    lo, hi = (getattr(r, a) for a in mit.FIELDS[field][:2])
    return lo + (hi - lo) * x


@settings(max_examples=300, deadline=None)
@given(r=ranges(), u=st.lists(st.floats(0.0, 1.0), min_size=5, max_size=5))
def test_command_round_trip_within_half_step(r, u):
    x = [_within(ui, f, r) for ui, f in zip(u, FIELD_ARGS)]
    data, clamped = mit.pack_command(*x, r)
    assert len(data) == 8
    back = mit.decode_command(data, r)
    if isinstance(back, Special):  # only when every field sits at its maximum
        pytest.fail("a command packed into a special frame")
    got = [back.p_des_rad, back.v_des_rad_s, back.kp, back.kd, back.t_ff_Nm]
    for f, xi, gi in zip(FIELD_ARGS, x, got):
        tol = r.step(f) * (3 if f == "t_ff" and "t_ff" in clamped else 0.5) + 1e-9 * (
            1 + abs(xi))
        assert abs(gi - xi) <= tol, (f, xi, gi)


@settings(max_examples=300, deadline=None)
@given(r=ranges(), u=st.lists(st.floats(0.0, 1.0), min_size=3, max_size=3),
       motor_id=st.integers(0, 255), temp=st.integers(-128, 127), err=st.integers(0, 255),
       dlc=st.sampled_from([6, 8]))
def test_reply_round_trip_within_half_step(r, u, motor_id, temp, err, dlc):
    p, v, t = (_within(ui, f, r) for ui, f in zip(u, ("p_des", "v_des", "t_ff")))
    reply = MitReply(motor_id, p, v, t, float(temp), err)
    back = mit.decode_reply(mit.encode_reply(reply, r, dlc), r)
    assert back.motor_id == motor_id
    for f, xi, gi in (("p_des", p, back.p_rad), ("v_des", v, back.v_rad_s),
                      ("t_ff", t, back.t_Nm)):
        assert abs(gi - xi) <= r.step(f) / 2 + 1e-9 * (1 + abs(xi))
    if dlc == 8:
        assert (back.temperature_C, back.error) == (temp, err)


@settings(max_examples=200, deadline=None)
@given(data=st.binary(min_size=8, max_size=8))
def test_every_8_byte_frame_decodes_and_re_encodes_identically(data):
    # decode then encode is the identity on the raw integers
    back = mit.decode_command(data, AK80_9)
    if isinstance(back, Special):
        assert back.frame == data
        return
    again, _ = mit.encode_command(back, AK80_9)
    assume(mit.is_special(again) is None)
    assert again == data
