"""Fixtures for the diagnostics' fast tests: the emulator's in-process server on a python-can
``virtual`` channel (one unique channel per test), a sniffer on that channel, and ``hil`` run
in-process (``hil.cli.main`` with an argv list) with its stdout / stderr captured."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import sys
import threading
from pathlib import Path

import can
import pytest

from hil.config import load_config

sys.path.insert(0, os.path.dirname(__file__))
from diag_helpers import STANDS, unique_channel  # noqa: E402

@dataclasses.dataclass
class Result:
    rc: int
    out: str
    err: str

    @property
    def doc(self):
        """stdout as ONE JSON document (fails the test if it is anything else)."""
        return json.loads(self.out)


class Stand:
    """An emulated test stand on its own virtual channel (or a silent channel: ``emu`` None)."""

    def __init__(self, name: str, channel: str, emu=None, cfg_path: Path | None = None) -> None:
        self.name, self.channel, self.emu = name, channel, emu
        self.config = str(cfg_path or STANDS[name])

    def bus_args(self) -> list[str]:
        return ["-i", "virtual", "-c", self.channel, "--config", self.config]


@pytest.fixture
def run_hil(capsys):
    from hil.cli import main

    def run(*argv, stand: Stand | None = None) -> Result:
        args = [str(a) for a in argv] + (stand.bus_args() if stand is not None else [])
        capsys.readouterr()
        rc = main(args)
        cap = capsys.readouterr()
        return Result(rc, cap.out, cap.err)

    return run


@pytest.fixture
def make_stand():
    """``make_stand("ak80-9")`` starts the emulated stand (real time) on a fresh virtual
    channel; ``make_stand("ak80-9", silent=True)`` gives a channel nobody answers on."""
    from sim_backend.server import EmulatorThread

    started = []

    def make(name: str = "ak80-9", silent: bool = False, cfg=None, cfg_path=None) -> Stand:
        ch = unique_channel()
        if silent:
            return Stand(name, ch, None, cfg_path)
        cfg = cfg if cfg is not None else load_config(cfg_path or STANDS[name])
        emu = EmulatorThread(cfg, interface="virtual", channel_map={"can0": ch}, lockstep=False)
        emu.start()
        started.append(emu)
        return Stand(name, ch, emu, cfg_path)

    yield make
    for emu in started:
        emu.stop()


class Sniffer:
    """Every frame on a virtual channel, from a second bus on it (what the wire carried)."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.frames: list[can.Message] = []

    def drain(self) -> list[can.Message]:
        while (m := self.bus.recv(0.0)) is not None:
            self.frames.append(m)
        return self.frames

    def to(self, arbitration_id: int) -> list[can.Message]:
        return [m for m in self.drain() if m.arbitration_id == arbitration_id]

    def close(self) -> None:
        self.bus.shutdown()


@pytest.fixture
def sniffer():
    made = []

    def make(channel: str) -> Sniffer:
        s = Sniffer(channel)
        made.append(s)
        return s

    yield make
    for s in made:
        s.close()


@pytest.fixture
def interrupt_after():
    """``interrupt_after(s)``: SIGINT to this process after s seconds (as Ctrl-C would),
    unless ``cancel()``ed first; the test then runs a command that must still be running."""
    timers = []

    def arm(delay_s: float):
        t = threading.Timer(delay_s, lambda: os.kill(os.getpid(), signal.SIGINT))
        t.daemon = True
        t.start()
        timers.append(t)
        return t

    yield arm
    for t in timers:
        t.cancel()
