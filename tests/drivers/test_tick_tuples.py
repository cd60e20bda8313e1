"""The per-tick path builds its NamedTuples (Frame, MotorReading, JointState, rawio's RawFrame)
from their full field tuples, past the generated ``__new__``: each must still be the whole
tuple, equal to the one its constructor builds."""

from __future__ import annotations

from drivers.motor import JointState
from drivers.protocols import mit
from drivers.protocols.base import Frame, MotorReading
from drivers_helpers import AK80_9, mit_spec
from test_motorbus import make
from test_send_collect import hold


def test_command_frames_are_whole_frames():
    a = mit.MitProtocol(mit_spec("j", "c", 3))
    (f,), clamped = a.command_frames(0.5, -1.0, 20.0, 0.5, 2.0)
    assert f == Frame(3, mit.pack_command(0.5, -1.0, 20.0, 0.5, 2.0, AK80_9)[0])
    assert len(f) == len(Frame._fields) and (f.is_remote, f.dlc, f.fd) == (False, None, False)
    assert clamped == mit.NO_CLAMP


def test_parse_gives_whole_readings():
    for layout, error, whole in (("ak", 2, True), ("damiao", 1, True), ("ak", 0, False)):
        dlc = 8 if whole else 6
        a = mit.MitProtocol(mit_spec("j", "c", 3, reply_dlc=dlc, reply_layout=layout))
        data = mit.encode_reply(mit.MitReply(3, 1.0, -2.0, 3.0, 40.0, error, 35.0), AK80_9, dlc,
                                layout)
        r = a.parse(0, data)
        want = mit.decode_reply(data, AK80_9, layout)
        expect = (MotorReading(want.p_rad, want.v_rad_s, want.t_Nm, want.temperature_C,
                               want.error, a.is_fault(want.error)) if whole
                  else MotorReading(want.p_rad, want.v_rad_s, want.t_Nm))
        assert r == expect and len(r) == len(MotorReading._fields)


def test_collected_states_are_whole_joint_states(peers, channel):
    _, mb = make(peers, channel)
    with mb:
        mb.enable()
        states = mb.cycle([hold(0.1), hold(-0.1)])
    for s in states:
        assert type(s) is JointState and len(s) == len(JointState._fields)
        assert s == JointState(*s) and s.fresh is True


def test_received_raw_frames_are_whole():
    from drivers.localbus import CAN_EFF_FLAG, CAN_ERR_FLAG, CAN_RTR_FLAG
    from drivers.rawio import RawFrame, _from_can_id
    for can_id, flags in ((0x001, (False, False, False)),
                          (0x1234 | CAN_EFF_FLAG, (False, True, False)),
                          (0x004 | CAN_ERR_FLAG, (True, False, False)),
                          (0x7FF | CAN_RTR_FLAG, (False, False, True))):
        f = _from_can_id(can_id, b"\x01\x02")
        assert f == RawFrame(can_id & 0x1FFFFFFF, b"\x01\x02", *flags)
        assert len(f) == len(RawFrame._fields) and all(type(x) is bool for x in f[2:])
