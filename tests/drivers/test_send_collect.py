"""MotorBus.send / collect: the control cycle in two halves (hil.run sends a tick's command as
soon as it is computed and reads the replies at the next tick), and the raw-frame path
(drivers.rawio) on the local bus, against a peer thread on a real python-can bus."""

from __future__ import annotations

import time

import pytest

from drivers.bus import MotorBus
from drivers.motor import JointCommand
from drivers.protocols import mit
from drivers.rawio import frame_io
from drivers_helpers import AK80_9, mit_spec
from test_motorbus import FAST, TIMEOUT, assert_safe_stop, decoded, make


def hold(q):
    return JointCommand(q, 0.0, 20.0, 0.5, 0.0)


def test_send_then_collect_gives_what_cycle_gives(peers, channel):
    peer, mb = make(peers, channel)
    with mb:
        mb.enable()
        before = [st.replies for st in mb.stats.values()]
        mb.send([hold(0.1), hold(-0.1)])
        time.sleep(0.01)                     # the replies come in while the loop "computes"
        states = mb.collect()
        assert all(s.fresh for s in states)
        assert [st.replies for st in mb.stats.values()] == [n + 1 for n in before]
        again = mb.cycle([hold(0.2), hold(-0.2)])
        assert all(s.fresh for s in again)
    sent = [c for c in decoded(peer, 1) if isinstance(c, mit.MitCommand) and c.kp > 0]
    assert [round(c.p_des_rad, 2) for c in sent[:2]] == [0.1, 0.2]      # gear ratio 1
    assert_safe_stop(peer, 1)


def test_collect_without_a_send_is_refused(peers, channel):
    _, mb = make(peers, channel)
    with mb:
        mb.enable()
        with pytest.raises(RuntimeError, match="collect\\(\\) without a send"):
            mb.collect()


def test_a_send_not_collected_is_collected_by_the_next(peers, channel):
    _, mb = make(peers, channel)
    with mb:
        mb.enable()
        mb.send([hold(0.0), hold(0.0)])
        mb.send([hold(0.0), hold(0.0)])      # the first one's replies are read first
        mb.collect()
        stats = list(mb.stats.values())
        assert [s.missing for s in stats] == [0, 0]
        assert [s.late for s in stats] == [0, 0]


def test_close_after_a_send_stops_safely(peers, channel):
    peer, mb = make(peers, channel)
    with mb:
        mb.enable()
        mb.send([hold(0.0), hold(0.0)])      # the loop ends right after sending
    assert mb.stop_report.ok, mb.stop_report.message()
    assert_safe_stop(peer, 1)
    assert_safe_stop(peer, 2)


def test_local_bus_cycles_on_raw_frames(peers, tmp_path, monkeypatch):
    monkeypatch.setenv("HIL_LOCAL_CAN_DIR", str(tmp_path))
    peer = peers("leg0", interface="local")
    peer.add_mit(1, AK80_9)
    peer.start()
    mb = MotorBus([mit_spec("j0", "leg0", 1)], interface="local", reply_timeout_s=TIMEOUT, safety=FAST)
    with mb:
        assert mb._buses[0].io.kind == "local-raw"
        mb.enable()
        for k in range(20):
            states = mb.cycle([hold(0.01 * k)])
            assert states[0].fresh
        assert mb.stats["j0"].missing == 0
    sent = [c for c in decoded(peer, 1) if isinstance(c, mit.MitCommand) and c.kp > 0]
    assert len(sent) == 20 and abs(sent[-1].p_des_rad - 0.19) < 0.01     # gear ratio 1
    assert_safe_stop(peer, 1)


def test_frame_io_falls_back_to_python_can():
    import can

    bus = can.Bus(interface="virtual", channel="rawio-fallback")
    try:
        assert frame_io(bus).kind == "python-can"
    finally:
        bus.shutdown()
