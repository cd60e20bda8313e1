"""drivers.rawio.big_receive_buffer: a listener's kernel receive buffer (the fault matrix's tap,
`hil record`) on the socket under a real python-can bus, so that falling behind for a while
loses no frame."""

from __future__ import annotations

import os
import socket

import can

from drivers.rawio import LISTENER_RCVBUF_BYTES, big_receive_buffer


def _default_rcvbuf() -> int:
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as s:
        return s.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)


def test_the_local_bus_socket_gets_the_buffer(tmp_path, monkeypatch):
    monkeypatch.setenv("HIL_LOCAL_CAN_DIR", str(tmp_path))
    with can.Bus(interface="local", channel="leg0") as bus:
        granted = big_receive_buffer(bus)
        # the bus's own socket, not a copy: what it reports now is what was granted
        with socket.socket(fileno=os.dup(bus.fileno())) as s:
            assert s.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) == granted
    if os.geteuid() == 0:           # SO_RCVBUFFORCE: past net.core.rmem_max (Linux reports twice)
        assert granted >= LISTENER_RCVBUF_BYTES
    else:
        assert granted > _default_rcvbuf()


def test_a_bus_without_a_socket_is_left_as_it_is():
    with can.Bus(interface="virtual", channel="rcvbuf-test") as bus:
        assert big_receive_buffer(bus) is None


def test_a_file_descriptor_that_is_no_socket_is_left_as_it_is(tmp_path):
    class FileBus:
        def __init__(self, f):
            self.f = f

        def fileno(self):
            return self.f.fileno()

    with open(tmp_path / "x", "w") as f:
        assert big_receive_buffer(FileBus(f)) is None
