"""The control cycle's frames without python-can's Message objects, where the bus allows it.

python-can stays the interface to every bus (opening, filters, error frames, the safe stop's
sends); only MotorBus's per-cycle send and receive go through here. For a SocketCAN bus they
read and write ``struct can_frame`` on the bus's own socket (filters and options as python-can
set them), for the ``local`` bus its raw frame calls; any other bus gets python-can's
send/recv. Frames with an id above 0x7FF go out extended, ``Frame.fd`` ones as CAN-FD frames
(``struct canfd_frame``, bit-rate switch on). Building and reading a ``can.Message`` costs about 3 us a frame each way (measured:
drivers.bus at 12 motors, 1 kHz): 70 us of a 1 ms cycle at 12 motors.

``FrameIO.recv`` returns anything with ``arbitration_id, data, is_error_frame,
is_extended_id, is_remote_frame`` (a ``RawFrame``, or a ``can.Message``).
"""

from __future__ import annotations

import errno
import os
import select
import socket
import struct
from typing import NamedTuple

import can

from drivers.localbus import BRS, CAN_EFF_FLAG, CAN_ERR_FLAG, CAN_RTR_FLAG, FD, LocalBus
from drivers.protocols.base import Frame, tuple_new

CAN_EFF_MASK = 0x1FFFFFFF
_CAN_FRAME = struct.Struct("=IB3x8s")          # linux/can.h struct can_frame (16 bytes)
_CANFD_FRAME = struct.Struct("=IBB2x64s")      # struct canfd_frame (72 bytes: CANFD_MTU)
CANFD_BRS, CANFD_FDF = 0x01, 0x04              # canfd_frame.flags: bit-rate switch, FD frame
_HEAD = struct.Struct("=IB")


class RawFrame(NamedTuple):
    arbitration_id: int
    data: bytes
    is_error_frame: bool
    is_extended_id: bool
    is_remote_frame: bool


def to_message(f: Frame) -> can.Message:
    ext = f.arbitration_id > 0x7FF          # an id beyond 11 bits goes out as an extended frame
    if f.is_remote:
        return can.Message(arbitration_id=f.arbitration_id, is_extended_id=ext,
                           is_remote_frame=True, dlc=f.dlc or 0)
    if f.fd:
        return can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=ext,
                           is_fd=True, bitrate_switch=True)
    return can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=ext)


def _from_can_id(can_id: int, data: bytes) -> RawFrame:
    # RawFrame(...) from its full field tuple (tuple_new: one per received frame)
    return tuple_new(RawFrame, (can_id & CAN_EFF_MASK, data, (can_id & CAN_ERR_FLAG) != 0,
                                (can_id & CAN_EFF_FLAG) != 0, (can_id & CAN_RTR_FLAG) != 0))


class FrameIO:
    """python-can's own send and recv (any interface)."""

    kind = "python-can"

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus

    def send(self, f: Frame, timeout: float | None) -> None:
        self.bus.send(to_message(f), timeout)

    def recv(self, timeout: float):
        return self.bus.recv(timeout)


class SocketcanIO(FrameIO):
    """``struct can_frame`` on a python-can SocketcanBus's socket."""

    kind = "socketcan-raw"

    def __init__(self, bus: can.BusABC) -> None:
        super().__init__(bus)
        self.sock: socket.socket = bus.socket

    def send(self, f: Frame, timeout: float | None) -> None:
        can_id = f.arbitration_id | CAN_EFF_FLAG if f.arbitration_id > 0x7FF else f.arbitration_id
        if f.is_remote:
            raw = _CAN_FRAME.pack(can_id | CAN_RTR_FLAG, f.dlc or 0, b"")
        elif f.fd:   # the socket has CAN_RAW_FD_FRAMES on (python-can's fd=True)
            raw = _CANFD_FRAME.pack(can_id, len(f.data), CANFD_BRS | CANFD_FDF, f.data)
        else:
            raw = _CAN_FRAME.pack(can_id, len(f.data), f.data)
        try:
            self.sock.send(raw, socket.MSG_DONTWAIT)
        except BlockingIOError:
            super().send(f, timeout)               # the queue is full: python-can waits for it
        except OSError as e:
            if e.errno == errno.ENOBUFS:
                super().send(f, timeout)
            else:
                raise can.CanOperationError(f"Failed to transmit: {e.strerror}", e.errno) from e

    def recv(self, timeout: float):
        sock = self.sock
        try:
            raw = sock.recv(72, socket.MSG_DONTWAIT)
        except BlockingIOError:
            if timeout <= 0.0 or not select.select([sock], [], [], timeout)[0]:
                return None
            try:
                raw = sock.recv(72, socket.MSG_DONTWAIT)
            except BlockingIOError:
                return None
            except OSError as e:
                raise can.CanOperationError(f"Failed to receive: {e.strerror}", e.errno) from e
        except OSError as e:
            raise can.CanOperationError(f"Failed to receive: {e.strerror}", e.errno) from e
        can_id, length = _HEAD.unpack_from(raw)
        return _from_can_id(can_id, raw[8:8 + length])


class LocalIO(FrameIO):
    """drivers.localbus's raw frame calls."""

    kind = "local-raw"

    def send(self, f: Frame, timeout: float | None) -> None:
        can_id = f.arbitration_id | CAN_EFF_FLAG if f.arbitration_id > 0x7FF else f.arbitration_id
        if f.is_remote:
            self.bus.send_raw(can_id | CAN_RTR_FLAG, f.dlc or 0, b"")
        elif f.fd:
            self.bus.send_raw(can_id, len(f.data), f.data, FD | BRS)
        else:
            self.bus.send_raw(can_id, len(f.data), f.data)

    def recv(self, timeout: float):
        r = self.bus.recv_raw(timeout)
        return None if r is None else _from_can_id(r[0], r[1])


# Python's socket module has no SO_RCVBUFFORCE: Linux's value (asm-generic/socket.h, the value on
# x86 and ARM). Without it a receiver falls back to SO_RCVBUF, which the kernel caps at twice
# net.core.rmem_max (416 KiB by default): a fresh-clone CI run's tap stalled 185 ms in the guest
# and lost 93 cycles of frames, and the signal case's onset came out 93 cycles early.
SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)
LISTENER_RCVBUF_BYTES = 8 << 20     # about 60 s of a 1 kHz two-motor bus


def big_receive_buffer(bus: can.BusABC, nbytes: int = LISTENER_RCVBUF_BYTES) -> int | None:
    """A receive buffer of ``nbytes`` on the kernel socket under ``bus`` (any bus whose
    ``fileno()`` is a socket: SocketCAN, udp_multicast, ``local``), for a listener that must not
    lose frames when it falls behind for a while (a recorder, a tap): past net.core.rmem_max as
    root (SO_RCVBUFFORCE), else as far as the kernel allows. The bytes granted (Linux reports
    twice the size asked), or None: no socket under the bus. A ``local`` bus's UNIX datagram
    queue is also capped at net.unix.max_dgram_qlen datagrams (10 by default), which this does
    not raise."""
    try:
        fd = bus.fileno()
    except (AttributeError, NotImplementedError, OSError):
        return None
    if not isinstance(fd, int) or fd < 0:
        return None
    try:
        sock = socket.socket(fileno=os.dup(fd))     # the same socket: its options are the bus's
    except OSError:                                 # not a socket
        return None
    with sock:
        try:
            sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE if os.geteuid() == 0 else socket.SO_RCVBUF, nbytes)
        except OSError:     # not root after all, or refused: as far as it allows
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, nbytes)
        return sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)


def frame_io(bus: can.BusABC) -> FrameIO:
    """The fastest FrameIO this bus allows: a bus that offers its own (``bus.frame_io()``, e.g.
    the emulator's in-process SimBus) gives that."""
    own = getattr(bus, "frame_io", None)
    if own is not None:
        return own()
    try:
        from can.interfaces.socketcan import SocketcanBus
    except ImportError:  # pragma: no cover - python-can always ships it
        SocketcanBus = ()
    if isinstance(bus, SocketcanBus) and isinstance(getattr(bus, "socket", None), socket.socket):
        return SocketcanIO(bus)
    if isinstance(bus, LocalBus):
        return LocalIO(bus)
    return FrameIO(bus)
