"""SocketCAN-level checks on a real vcan0: what the drivers and the emulator rely on from the kernel.

Processes talk over vcan0 only (never udp_multicast). Run as a script, this file is also the
helper process the tests start: ``python test_socketcan.py echo|sender ...`` (see ``main``).
"""
from __future__ import annotations

import errno
import socket
import struct
import subprocess
import sys
import time

import can
import pytest

from conftest import require_tool  # tests/vcan/conftest.py (pytest puts tests/vcan on sys.path)

pytestmark = pytest.mark.vcan

CAN_RAW_ERR_FILTER = 2        # linux/can/raw.h
CAN_ERR_FLAG = 0x20000000     # linux/can.h
CAN_ERR_BUSOFF = 0x00000040   # linux/can/error.h
CAN_ERR_MASK = 0x1FFFFFFF
ARPHRD_CAN = 280
CAN_FRAME = struct.Struct("=IB3x8s")  # struct can_frame: can_id, len, pad, data
STOP_ID = 0x7FF


def msg(arbitration_id: int, data: bytes = b"", extended: bool = False) -> can.Message:
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=extended)


def helper(python: str, *args: object) -> list[str]:
    return [python, "-u", __file__, *map(str, args)]


def drain_raw(sock: socket.socket, quiet_s: float = 0.3) -> list[int]:
    """can_ids of every frame the kernel queued on a raw socket, until `quiet_s` passes without one."""
    ids = []
    sock.settimeout(quiet_s)
    try:
        while True:
            can_id, _dlc, _data = CAN_FRAME.unpack(sock.recv(CAN_FRAME.size))
            ids.append(can_id)
    except socket.timeout:
        return ids


def recv_all(bus: can.BusABC, quiet_s: float = 0.3) -> list[can.Message]:
    out = []
    while (m := bus.recv(quiet_s)) is not None:
        out.append(m)
    return out


# ---- the interface itself -------------------------------------------------------------------

def send_until_exit(dump, send, tries: int = 50) -> None:
    """candump has no "ready" signal: send until it has logged its frames and exited (status 0)."""
    for _ in range(tries):
        send()
        try:
            dump.proc.wait(timeout=0.2)
            break
        except subprocess.TimeoutExpired:
            continue
    assert dump.proc.wait(timeout=10) == 0


def test_vcan0_is_a_socketcan_interface(vcan_channel):
    assert int(open(f"/sys/class/net/{vcan_channel}/type").read()) == ARPHRD_CAN
    assert {"interface": "socketcan", "channel": vcan_channel} in can.detect_available_configs("socketcan")


# ---- two processes ----------------------------------------------------------------------------

def test_ping_pong_between_two_processes(can_bus, spawn, python, vcan_channel):
    echo = spawn(helper(python, "echo", vcan_channel, 0x123, 0x124))
    echo.expect("READY")
    bus = can_bus(can_filters=[{"can_id": 0x124, "can_mask": 0x7FF, "extended": False}])
    n = 500
    rtts = []
    for i in range(n):
        payload = struct.pack("<Q", i * 0x0101010101)
        t0 = time.perf_counter()
        bus.send(msg(0x123, payload))
        reply = bus.recv(5.0)
        rtts.append(time.perf_counter() - t0)
        assert reply is not None, f"no echo for ping {i}"
        assert reply.arbitration_id == 0x124 and not reply.is_extended_id
        assert bytes(reply.data) == payload
    bus.send(msg(STOP_ID))
    assert echo.proc.wait(timeout=10) == 0
    rtts.sort()
    mean_us = sum(rtts) / n * 1e6
    print(f"vcan ping-pong, {n} round trips between two processes: mean {mean_us:.0f} us, "
          f"median {rtts[n // 2] * 1e6:.0f} us, max {rtts[-1] * 1e6:.0f} us")
    assert mean_us < 20_000


# ---- kernel receive filters -----------------------------------------------------------------

def test_kernel_filter_drops_other_ids(can_bus):
    rx = can_bus(can_filters=[{"can_id": 0x100, "can_mask": 0x7FF, "extended": False}])
    assert rx._is_filtered, "python-can fell back to software filtering: CAN_RAW_FILTER was refused"
    tx = can_bus()
    for arbitration_id in (0x200, 0x101, 0x100, 0x300, 0x100):
        tx.send(msg(arbitration_id, bytes([arbitration_id & 0xFF])))
    # Read the socket itself, below python-can's software filter: the kernel queued only 0x100.
    assert drain_raw(rx.socket) == [0x100, 0x100]


def test_mask_filter_passes_a_range_and_standard_filter_rejects_extended(can_bus):
    rx = can_bus(can_filters=[{"can_id": 0x120, "can_mask": 0x7F0, "extended": False}])
    tx = can_bus()
    for arbitration_id in (0x11F, 0x120, 0x12F, 0x130):
        tx.send(msg(arbitration_id))
    tx.send(msg(0x125, extended=True))  # same low bits, 29-bit id: not for a standard filter
    got = [(m.arbitration_id, m.is_extended_id) for m in recv_all(rx)]
    assert got == [(0x120, False), (0x12F, False)]


def test_set_filters_none_receives_everything(can_bus):
    rx = can_bus(can_filters=[{"can_id": 0x100, "can_mask": 0x7FF, "extended": False}])
    rx.set_filters(None)
    tx = can_bus()
    for arbitration_id in (0x100, 0x200):
        tx.send(msg(arbitration_id))
    assert [m.arbitration_id for m in recv_all(rx)] == [0x100, 0x200]


# ---- own messages, error frames ---------------------------------------------------------------

def test_receive_own_messages(can_bus):
    own = can_bus(receive_own_messages=True)
    plain = can_bus()
    other = can_bus()
    own.send(msg(0x0A1, b"\x01"))
    plain.send(msg(0x0A2, b"\x02"))
    # (on vcan every frame is local, so python-can's is_rx is False for all of them)
    assert [m.arbitration_id for m in recv_all(own)] == [0x0A1, 0x0A2]
    assert [m.arbitration_id for m in recv_all(plain)] == [0x0A1]   # not its own 0x0A2
    assert [m.arbitration_id for m in recv_all(other)] == [0x0A1, 0x0A2]


def test_error_frames_reach_an_error_enabled_socket_only(can_bus, vcan_channel):
    errs = can_bus()                              # python-can enables all error classes by default
    quiet = can_bus(ignore_rx_error_frames=True)
    assert errs.socket.getsockopt(socket.SOL_CAN_RAW, CAN_RAW_ERR_FILTER) == CAN_ERR_MASK
    assert quiet.socket.getsockopt(socket.SOL_CAN_RAW, CAN_RAW_ERR_FILTER) == 0
    # vcan has no controller to raise error frames: inject a bus-off one from a raw socket.
    with socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW) as raw:
        raw.bind((vcan_channel,))
        raw.send(CAN_FRAME.pack(CAN_ERR_FLAG | CAN_ERR_BUSOFF, 8, bytes(8)))
    frame = errs.recv(2.0)
    assert frame is not None and frame.is_error_frame
    assert frame.arbitration_id & CAN_ERR_BUSOFF
    assert quiet.recv(0.3) is None


# ---- can-utils interoperation ----------------------------------------------------------------

def test_cansend_frame_answered_as_candump_shows(can_bus, spawn, python, vcan_channel):
    cansend, candump = require_tool("cansend"), require_tool("candump")
    echo = spawn(helper(python, "echo", vcan_channel, 0x001, 0x002, "invert"))
    echo.expect("READY")
    listener = can_bus(can_filters=[{"can_id": 0x001, "can_mask": 0x7FF, "extended": False}])
    dump = spawn([candump, "-L", "-n", "2", f"{vcan_channel},001:7FF,002:7FF"])
    # candump has no "ready" signal: resend until it has logged two frames (request and answer).
    send_until_exit(dump, lambda: subprocess.run([cansend, vcan_channel, "001#FFFFFFFFFFFFFFFC"],
                                                 check=True, timeout=10))
    dump.stop()
    logged = {line.split(None, 1)[1] for line in dump.lines if line.strip()}
    assert logged == {f"{vcan_channel} 001#FFFFFFFFFFFFFFFC", f"{vcan_channel} 002#0000000000000003"}, dump.lines
    seen = listener.recv(2.0)
    assert seen is not None and seen.arbitration_id == 0x001 and not seen.is_extended_id
    assert bytes(seen.data) == bytes.fromhex("FFFFFFFFFFFFFFFC")


def test_python_can_frame_shown_by_candump(can_bus, spawn, vcan_channel):
    candump = require_tool("candump")
    dump = spawn([candump, "-n", "1", f"{vcan_channel},321:7FF"])
    tx = can_bus()
    send_until_exit(dump, lambda: tx.send(msg(0x321, bytes.fromhex("DEADBEEF"))))
    dump.stop()
    assert dump.lines and dump.lines[0].split() == [vcan_channel, "321", "[4]", "DE", "AD", "BE", "EF"]


# ---- the interface going down -----------------------------------------------------------------

def test_send_on_a_downed_interface_raises_and_recovers(can_bus, vcan_link):
    tx = can_bus()
    rx = can_bus()
    tx.send(msg(0x310))
    assert rx.recv(2.0) is not None
    vcan_link.down()
    with pytest.raises(can.CanOperationError) as info:
        tx.send(msg(0x310))
    assert info.value.error_code == errno.ENETDOWN
    with pytest.raises(can.CanOperationError):   # a receiver learns it once (socket error ENETDOWN)
        rx.recv(1.0)
    vcan_link.up()
    tx.send(msg(0x311))                           # the same sockets work again after the link is up
    got = rx.recv(2.0)
    assert got is not None and got.arbitration_id == 0x311


def test_interface_down_mid_run_makes_the_sending_process_fail(can_bus, spawn, python, vcan_link,
                                                               vcan_channel):
    listener = can_bus(can_filters=[{"can_id": 0x300, "can_mask": 0x7FF, "extended": False}])
    sender = spawn(helper(python, "sender", vcan_channel, 0x300))
    sender.expect("SENDING")
    assert listener.recv(5.0) is not None           # it is running
    vcan_link.down()
    line = sender.expect("ERROR", timeout=10)
    assert f"errno={errno.ENETDOWN}" in line and "CanOperationError" in line, line
    vcan_link.up()
    sender.expect("RECOVERED", timeout=10)


# ---- helper processes (this file run as a script) -------------------------------------------

def main(argv: list[str]) -> int:
    """echo CHANNEL REQ_ID REPLY_ID [invert]: answer each REQ_ID frame with REPLY_ID (data as is,
    or inverted), until a STOP_ID frame or 60 s idle.
    sender CHANNEL ID: send ID every 5 ms; print ERROR once on the first failure, RECOVERED on
    the first success after it; until terminated or 120 s."""
    mode, channel = argv[0], argv[1]
    if mode == "echo":
        req_id, reply_id = int(argv[2]), int(argv[3])
        invert = argv[4:] == ["invert"]
        filters = [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in (req_id, STOP_ID)]
        with can.Bus(interface="socketcan", channel=channel, can_filters=filters) as bus:
            print("READY", flush=True)
            while (m := bus.recv(60.0)) is not None and m.arbitration_id != STOP_ID:
                data = bytes(0xFF - b for b in m.data) if invert else bytes(m.data)
                bus.send(msg(reply_id, data))
        return 0
    if mode == "sender":
        arbitration_id = int(argv[2])
        failed = False
        with can.Bus(interface="socketcan", channel=channel) as bus:
            print("SENDING", flush=True)
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                try:
                    bus.send(msg(arbitration_id, b"\x00"))
                except can.CanOperationError as exc:
                    if not failed:
                        print(f"ERROR {type(exc).__name__} errno={exc.error_code}: {exc}", flush=True)
                    failed = True
                else:
                    if failed:
                        print("RECOVERED", flush=True)
                        failed = False
                time.sleep(0.005)
        return 0
    print(f"unknown mode {mode}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
