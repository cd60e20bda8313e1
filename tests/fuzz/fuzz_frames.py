"""Random and mutated CAN frames for the fuzz tests, and the frame counter.

Two sources, both driven by hypothesis:

* ``frames()``: a hypothesis strategy of structured frames (shrinks to a minimal failing frame);
* ``bulk(seed, n)``: n frames from a seeded generator (``random.Random(seed)``), about 100 times
  faster, for the frame budget. Frame i depends only on the seed and i's predecessors, so
  hypothesis shrinking the count gives the shortest failing prefix; the seed reproduces it.

Both mix: valid frames of every kind our drivers and emulator speak (MIT commands, special
frames, AK and Damiao replies, ODrive CANSimple messages and RTR requests), the same frames
mutated (bit flips, byte changes, truncated, extended, id changed, flags flipped), and random
frames: any 11- or 29-bit id, DLC 0-8, CAN FD lengths up to 64, remote and error frames.

``Fz`` is a frame as plain data; ``Fz.message()`` makes the python-can ``Message`` (with
``check=False``: python-can lets a bus deliver nonsense, so do we).
"""

from __future__ import annotations

import os
import random
import struct
from typing import NamedTuple

import can
from hypothesis import strategies as st

from drivers.protocols import mit, odrive

# HIL_FUZZ_FRAMES: frames tried per fuzz target (decoders, bus receive path, emulator) by the bulk
# tests; CI's default keeps the whole fuzz layer near 30 s. More: HIL_FUZZ_FRAMES=1000000.
FRAMES = int(os.environ.get("HIL_FUZZ_FRAMES", "100000"))
BATCH = 500

TRIED: dict[str, int] = {}          # target -> frames tried this session (conftest prints it)
CONFIGS_TRIED: dict[str, int] = {}


def count(target: str, n: int) -> None:
    TRIED[target] = TRIED.get(target, 0) + n


def examples(frames_per_target: int = FRAMES, batch: int = BATCH) -> int:
    """max_examples for a bulk test whose batches hold batch // 2 .. batch frames: enough
    for the frame budget."""
    return max(1, -(-frames_per_target // (batch // 2)))


def batch_sizes(batch: int = BATCH):
    """The batch size a bulk test draws (hypothesis shrinks it towards the shortest prefix)."""
    return st.integers(batch // 2, batch)


def each(fs, check) -> None:
    """check(f) for every frame; a failure names the frame (hypothesis prints the note)."""
    from hypothesis import note

    for i, f in enumerate(fs):
        try:
            check(f)
        except BaseException:
            note(f"failing frame #{i}: {f}")
            raise


class Fz(NamedTuple):
    arbitration_id: int
    data: bytes = b""
    is_extended: bool = False
    is_remote: bool = False
    is_error: bool = False
    is_fd: bool = False
    dlc: int | None = None

    def message(self) -> can.Message:
        return can.Message(arbitration_id=self.arbitration_id, data=self.data,
                           is_extended_id=self.is_extended, is_remote_frame=self.is_remote,
                           is_error_frame=self.is_error, is_fd=self.is_fd,
                           dlc=self.dlc if self.dlc is not None else len(self.data), check=False)


# --- valid frames: what the two sides really send -----------------------------------------

AK = mit.MitRanges(-12.5, 12.5, -50.0, 50.0, 0.0, 500.0, 0.0, 5.0, -150.0, 150.0)
MIT_IDS = (1, 2, 3)
ODRIVE_NODES = (1, 3)


def _valid(rnd: random.Random) -> Fz:
    k = rnd.randrange(8)
    u = rnd.uniform
    if k == 0:   # MIT command
        data, _ = mit.pack_command(u(-15, 15), u(-60, 60), u(-10, 600), u(-1, 6), u(-200, 200), AK)
        return Fz(rnd.choice(MIT_IDS), data)
    if k == 1:   # special frames
        return Fz(rnd.choice(MIT_IDS), bytes([0xFF] * 7 + [rnd.choice((0xFB, 0xFC, 0xFD, 0xFE))]))
    if k == 2:   # AK reply (DLC 6 or 8)
        r = mit.MitReply(rnd.choice(MIT_IDS), u(-12.5, 12.5), u(-50, 50), u(-150, 150),
                         rnd.randint(-40, 127), rnd.randint(0, 8))
        return Fz(0, mit.encode_reply(r, AK, rnd.choice((6, 8))))
    if k == 3:   # Damiao reply
        r = mit.MitReply(rnd.choice(MIT_IDS), u(-12.5, 12.5), u(-50, 50), u(-150, 150),
                         rnd.randint(0, 255), rnd.randint(0, 15), rnd.randint(0, 255))
        return Fz(0, mit.encode_reply(r, AK, 8, "damiao"))
    node = rnd.choice(ODRIVE_NODES)
    if k == 4:   # ODrive commands
        cmd = rnd.choice((odrive.CmdId.SET_INPUT_POS, odrive.CmdId.SET_INPUT_VEL, odrive.CmdId.SET_INPUT_TORQUE,
                          odrive.CmdId.SET_AXIS_STATE, odrive.CmdId.SET_CONTROLLER_MODE,
                          odrive.CmdId.ESTOP, odrive.CmdId.CLEAR_ERRORS))
        data = {
            odrive.CmdId.SET_INPUT_POS: lambda: odrive.encode_set_input_pos(u(-10, 10), u(-40, 40), u(-40, 40))[0],
            odrive.CmdId.SET_INPUT_VEL: lambda: odrive.encode_set_input_vel(u(-50, 50), u(-5, 5)),
            odrive.CmdId.SET_INPUT_TORQUE: lambda: odrive.encode_set_input_torque(u(-20, 20)),
            odrive.CmdId.SET_AXIS_STATE: lambda: odrive.encode_set_axis_state(rnd.choice((1, 8, rnd.randrange(2**32)))),
            odrive.CmdId.SET_CONTROLLER_MODE: lambda: odrive.encode_set_controller_mode(rnd.randrange(5), rnd.randrange(8)),
            odrive.CmdId.ESTOP: lambda: b"",
            odrive.CmdId.CLEAR_ERRORS: lambda: b"",
        }[cmd]()
        return Fz(odrive.arbitration_id(node, cmd), data)
    if k == 5:   # ODrive RTR requests
        cmd = rnd.choice((odrive.CmdId.GET_ENCODER_ESTIMATES, odrive.CmdId.GET_TORQUES, odrive.CmdId.GET_IQ,
                          odrive.CmdId.HEARTBEAT, rnd.randrange(32)))
        return Fz(odrive.arbitration_id(node, cmd), b"", is_remote=True, dlc=8)
    if k == 6:   # ODrive replies
        cmd = rnd.choice((odrive.CmdId.GET_ENCODER_ESTIMATES, odrive.CmdId.GET_TORQUES, odrive.CmdId.GET_IQ,
                          odrive.CmdId.HEARTBEAT))
        data = {
            odrive.CmdId.GET_ENCODER_ESTIMATES: lambda: odrive.encode_encoder_estimates(u(-10, 10), u(-50, 50)),
            odrive.CmdId.GET_TORQUES: lambda: odrive.encode_torques(u(-20, 20), u(-20, 20)),
            odrive.CmdId.GET_IQ: lambda: odrive.encode_iq(u(-50, 50), u(-50, 50)),
            odrive.CmdId.HEARTBEAT: lambda: odrive.encode_heartbeat(rnd.choice((0, rnd.randrange(2**32))), rnd.randrange(16)),
        }[cmd]()
        return Fz(odrive.arbitration_id(node, cmd), data)
    # raw floats that are not numbers: NaN / inf / huge in an f32 field
    bad = rnd.choice((float("nan"), float("inf"), -float("inf"), 3.4e38, -1e30))
    cmd = rnd.choice((odrive.CmdId.SET_INPUT_POS, odrive.CmdId.SET_INPUT_VEL, odrive.CmdId.SET_INPUT_TORQUE,
                      odrive.CmdId.GET_ENCODER_ESTIMATES, odrive.CmdId.GET_TORQUES))
    data = struct.pack("<ff", bad, rnd.uniform(-1, 1)) if cmd != odrive.CmdId.SET_INPUT_TORQUE else struct.pack("<f", bad)
    return Fz(odrive.arbitration_id(node, cmd), data)


def _mutate(rnd: random.Random, f: Fz) -> Fz:
    data = bytearray(f.data)
    for _ in range(rnd.randint(1, 3)):
        k = rnd.randrange(9)
        if k == 0 and data:                        # bit flip
            i = rnd.randrange(len(data))
            data[i] ^= 1 << rnd.randrange(8)
        elif k == 1 and data:                      # byte replaced
            data[rnd.randrange(len(data))] = rnd.randrange(256)
        elif k == 2 and data:                      # truncated: wrong DLC
            del data[rnd.randrange(len(data)):]
        elif k == 3:                               # extended: wrong DLC, or FD length
            data += rnd.randbytes(rnd.randint(1, 4 if rnd.random() < 0.8 else 56))
        elif k == 4:                               # id nudged
            f = f._replace(arbitration_id=(f.arbitration_id + rnd.choice((-1, 1, 32, -32, 0x100))) & 0x7FF)
        elif k == 5:                               # extended id, same number
            f = f._replace(is_extended=not f.is_extended)
        elif k == 6:                               # remote / not remote
            f = f._replace(is_remote=not f.is_remote, dlc=rnd.randint(0, 15))
        elif k == 7:                               # error frame
            f = f._replace(is_error=True, arbitration_id=rnd.randrange(0x200))
        else:                                      # all-ones / all-zeros payload
            data = bytearray([rnd.choice((0, 0xFF))] * len(data))
    return f._replace(data=bytes(data), is_fd=len(data) > 8 or f.is_fd)


def _random(rnd: random.Random) -> Fz:
    k = rnd.randrange(6)
    if k == 0:     # extended id, anything
        return Fz(rnd.getrandbits(29), rnd.randbytes(rnd.randint(0, 8)), is_extended=True)
    if k == 1:     # remote frame, any DLC claim
        return Fz(rnd.getrandbits(11), b"", is_remote=True, dlc=rnd.randint(0, 15))
    if k == 2:     # error frame (SocketCAN error classes in the id, details in the data)
        return Fz(rnd.getrandbits(9), rnd.randbytes(8), is_error=True)
    if k == 3:     # CAN FD sizes
        return Fz(rnd.getrandbits(11), rnd.randbytes(rnd.choice((12, 16, 20, 24, 32, 48, 64))), is_fd=True)
    # any standard id, DLC 0..8, the ids the devices own more often
    aid = rnd.choice((rnd.getrandbits(11), rnd.choice(MIT_IDS), 0, odrive.arbitration_id(rnd.choice(ODRIVE_NODES),
                                                                                         rnd.randrange(32))))
    return Fz(aid, rnd.randbytes(rnd.randint(0, 8)))


def bulk(seed: int, n: int) -> list[Fz]:
    """n frames: a third valid, a third mutated, a third random (seeded, prefix-stable)."""
    rnd = random.Random(seed)
    out = []
    for _ in range(n):
        r = rnd.random()
        if r < 0.3:
            out.append(_valid(rnd))
        elif r < 0.7:
            out.append(_mutate(rnd, _valid(rnd)))
        else:
            out.append(_random(rnd))
    return out


# --- the hypothesis strategy -----------------------------------------------------------------

@st.composite
def frames(draw) -> Fz:
    """One frame, structured so hypothesis can shrink it."""
    kind = draw(st.sampled_from(("std", "ext", "remote", "error", "fd", "valid", "mutated")))
    if kind in ("valid", "mutated"):
        seed = draw(st.integers(0, 2**32))
        rnd = random.Random(seed)
        f = _valid(rnd)
        return _mutate(rnd, f) if kind == "mutated" else f
    if kind == "std":
        aid = draw(st.one_of(st.sampled_from((0, *MIT_IDS, *(odrive.arbitration_id(n, c) for n in ODRIVE_NODES
                                                                for c in (1, 9, 0x0C, 0x0E, 0x14, 0x1C)))),
                             st.integers(0, 0x7FF)))
        return Fz(aid, draw(st.binary(max_size=8)))
    if kind == "ext":
        return Fz(draw(st.integers(0, 0x1FFFFFFF)), draw(st.binary(max_size=8)), is_extended=True)
    if kind == "remote":
        return Fz(draw(st.integers(0, 0x7FF)), b"", is_remote=True, dlc=draw(st.integers(0, 15)))
    if kind == "error":
        return Fz(draw(st.integers(0, 0x1FF)), draw(st.binary(max_size=8)), is_error=True)
    return Fz(draw(st.integers(0, 0x7FF)), draw(st.binary(min_size=9, max_size=64)), is_fd=True)


def one_line(e: BaseException) -> bool:
    text = str(e)
    return bool(text.strip()) and "\n" not in text
