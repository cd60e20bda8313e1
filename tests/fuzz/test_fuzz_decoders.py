"""Fuzz the drivers' decoders (pure codecs and protocol adapters) with random and mutated frames:
each frame is decoded, or rejected with a FrameError whose one-line message names the DLC;
nothing else may happen. Both the MIT and the ODrive CANSimple side, host and emulator codecs."""

from __future__ import annotations

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fuzz_frames import AK, FRAMES, Fz, batch_sizes, bulk, count, each, examples, frames, one_line
from drivers.bus import describe_error_frame
from drivers.errors import FrameError
from drivers.motor import JointLimits, MotorSpec
from drivers.protocols import mit, odrive

LIMITS = JointLimits(-2.0, 2.0, 20.0, 100.0, 400.0, 4.0)


def spec(protocol: str, motor_id: int = 1, **kw) -> MotorSpec:
    d = dict(joint=f"j{motor_id}", channel="fuzz", protocol=protocol, motor_id=motor_id, limits=LIMITS,
             damping_kd_Nm_s_per_rad=1.0)
    if protocol == "mit":
        d.update(mit_ranges=AK)
    d.update(kw)
    return MotorSpec(**d)


ADAPTERS = [mit.MitProtocol(spec("mit", reply_dlc=8)), mit.MitProtocol(spec("mit", 2, reply_dlc=6)),
            mit.MitProtocol(spec("mit", 3, reply_layout="damiao")),
            odrive.ODriveProtocol(spec("odrive", 1)),
            odrive.ODriveProtocol(spec("odrive", 3, options={"torque_source": "iq", "kt_Nm_per_A": 0.1}))]

ODRIVE_DECODERS = [odrive.decode_heartbeat, odrive.decode_estop, odrive.decode_set_axis_state,
                   odrive.decode_set_controller_mode, odrive.decode_set_input_pos, odrive.decode_set_input_vel,
                   odrive.decode_set_input_torque, odrive.decode_encoder_estimates, odrive.decode_iq,
                   odrive.decode_torques, odrive.decode_clear_errors]


def rejected(e: FrameError, f: Fz) -> None:
    assert one_line(e), repr(str(e))
    assert "DLC" in str(e) or "bytes" in str(e) or "non-finite" in str(e), str(e)


def finite(*xs) -> bool:
    return all(x is None or math.isfinite(x) for x in xs)


def decode_all(f: Fz) -> None:
    data, aid = f.data, f.arbitration_id
    if f.is_error:
        text = describe_error_frame(f.message())
        assert one_line(Exception(text)) and text.startswith("error frame")
    # MIT, emulator side
    try:
        cmd = mit.decode_command(data, AK, aid)
        if isinstance(cmd, mit.MitCommand):
            assert finite(cmd.p_des_rad, cmd.v_des_rad_s, cmd.kp, cmd.kd, cmd.t_ff_Nm), cmd
            assert AK.p_min_rad <= cmd.p_des_rad <= AK.p_max_rad and AK.kp_min <= cmd.kp <= AK.kp_max
        else:
            assert isinstance(cmd, mit.Special)
    except FrameError as e:
        rejected(e, f)
        assert len(data) != 8
    # MIT, host side (both layouts)
    for layout in ("ak", "damiao"):
        try:
            r = mit.decode_reply(data, AK, layout, aid)
            assert finite(r.p_rad, r.v_rad_s, r.t_Nm, r.temperature_C, r.temperature_rotor_C), r
        except FrameError as e:
            rejected(e, f)
    # ODrive codecs: a value or a FrameError (f32 fields may carry NaN / inf: the bus decides)
    for dec in ODRIVE_DECODERS:
        try:
            dec(data)
        except FrameError as e:
            rejected(e, f)
    # adapters: what MotorBus calls for every routed reply
    for a in ADAPTERS:
        a.begin_exchange()
        try:
            reading = a.parse(aid, data)
        except FrameError as e:
            rejected(e, f)
            continue
        if reading is not None and a.name == "mit":
            assert finite(reading.p_rad, reading.v_rad_s, reading.t_Nm, reading.temperature_C), reading
            assert isinstance(a.error_name(reading.error), str)


@settings(max_examples=400, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.lists(frames(), min_size=1, max_size=16))
def test_decoders_structured_frames(fs):
    each(fs, decode_all)
    count("decoders", len(fs))


@settings(max_examples=examples(FRAMES), deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(st.integers(0, 2**63), batch_sizes())
def test_decoders_bulk_frames(seed, n):
    fs = bulk(seed, n)
    each(fs, decode_all)
    count("decoders", len(fs))


def test_rejection_names_the_dlc_and_what_was_expected():
    """The one-line reasons themselves (what an operator reads)."""
    try:
        mit.decode_reply(b"\x01\x02\x03", AK)
    except FrameError as e:
        assert str(e) == "frame DLC 3: MIT reply needs 6 or 8 bytes, got 3"
    try:
        ADAPTERS[0].parse(0, b"\x01" * 6)
    except FrameError as e:
        assert "needs 8 bytes (reply_dlc in config), got 6" in str(e) and "id 0x000" in str(e)
    try:
        ADAPTERS[3].parse(odrive.arbitration_id(1, odrive.CmdId.GET_ENCODER_ESTIMATES), b"\x00" * 5)
    except FrameError as e:
        assert "Get_Encoder_Estimates needs 8 bytes, got 5" in str(e) and "DLC 5" in str(e)
