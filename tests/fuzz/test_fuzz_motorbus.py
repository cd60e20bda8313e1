"""Fuzz the drivers' receive path: a MotorBus on a python-can bus whose other end is the emulated
leg (or stand), with random and mutated frames mixed into the replies (wrong DLC, unknown ids,
extended ids, error frames, remote frames, CAN FD lengths).

Nothing but a one-line ``DriverError`` may leave the bus (error frames are BusFaults, a reply
outside the soft limits is a SoftLimitFault, ...); after a fault the joints are re-enabled and the
run goes on; closing never raises. The peer (``FuzzPeerBus``) answers every frame through the
emulator synchronously, like sim_backend's SimBus, and slips 0-4 fuzz frames in after each."""

from __future__ import annotations

import collections
import random

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fuzz_frames import FRAMES, batch_sizes, bulk, count, examples, frames, one_line
from drivers.bus import MotorBus
from drivers.errors import DriverError
from drivers.motor import JointCommand
from drivers.safety import SafetyConfig
from hil.config import DEFAULT_CONFIG, load_config
from sim_backend.server import Emulator

CONFIGS = ("leg.toml", "stand_odrive.toml", "stand_dm8009.toml", "stand_ak80-9.toml")


class FuzzPeerBus(can.BusABC):
    """The other end of the MotorBus: the emulator's replies, and fuzz frames among them."""

    def __init__(self, channel, emulator: Emulator, pending: collections.deque, rnd: random.Random, **kw):
        self.channel = channel
        self.channel_info = f"fuzz peer {channel}"
        self.emulator, self.pending, self.rnd = emulator, pending, rnd
        self.rx: collections.deque = collections.deque()
        super().__init__(channel=channel)

    def send(self, msg, timeout=None):
        for out in self.emulator.handle(msg.arbitration_id, bytes(msg.data), channel=self.channel,
                                        is_remote=msg.is_remote_frame):
            self.rx.append(can.Message(arbitration_id=out.arbitration_id, data=out.data, is_extended_id=False))
        for _ in range(self.rnd.randint(0, 4)):
            if self.pending:
                self.rx.insert(self.rnd.randint(0, len(self.rx)), self.pending.popleft().message())

    def _recv_internal(self, timeout):
        return (self.rx.popleft(), False) if self.rx else (None, False)


_CFG = {}


def config(name: str):
    if name not in _CFG:
        _CFG[name] = load_config(DEFAULT_CONFIG.parent / name)
    return _CFG[name]


def run_bus(name: str, fs, seed: int) -> dict:
    cfg = config(name)
    emu = Emulator(cfg, lockstep=True)
    pending = collections.deque(fs)
    rnd = random.Random(seed)
    specs = cfg.motor_specs()
    mb = MotorBus(specs, interface="fuzz", handle_signals=False, reply_timeout_s=0.0,
                  safety=SafetyConfig(damp_hold_s=0.0),
                  bus_factory=lambda channel, **kw: FuzzPeerBus(channel, emu, pending, rnd))
    hold = [JointCommand((j.q_min_rad + j.q_max_rad) / 2, 0.0, 0.1 * j.kp_max_Nm_per_rad,
                         0.1 * j.kd_max_Nm_s_per_rad, 0.0) for j in cfg.joints]
    faults = collections.Counter()
    calls = 0
    with mb:
        while pending and calls < 20 * len(fs) + 100:
            calls += 1
            try:
                if any(m != "enabled" for m in mb.modes.values()):
                    mb.enable()
                mb.cycle(hold)
            except DriverError as e:
                assert one_line(e), repr(str(e))
                faults[type(e).__name__] += 1
    assert not pending, "the bus stopped taking frames"
    assert mb.closed and all(m == "disabled" for m in mb.modes.values())
    for st_ in mb.stats.values():
        assert min(st_.replies, st_.missing, st_.late, st_.malformed) >= 0
    return faults


@pytest.mark.parametrize("name", CONFIGS)
def test_motorbus_structured_frames(name):
    @settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
    @given(st.lists(frames(), min_size=1, max_size=24), st.integers(0, 2**32))
    def check(fs, seed):
        run_bus(name, fs, seed)
        count("motorbus", len(fs))
    check()


@settings(max_examples=examples(FRAMES), deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(st.sampled_from(CONFIGS), st.integers(0, 2**63), batch_sizes())
def test_motorbus_bulk_frames(name, seed, n):
    fs = bulk(seed, n)
    run_bus(name, fs, seed)
    count("motorbus", len(fs))


def test_error_frames_and_strangers_are_counted_not_fatal_unless_error():
    """The routing counts what it cannot use; only error frames stop the bus."""
    from fuzz_frames import Fz

    cfg = config("leg.toml")
    strangers = [Fz(0x7FF, b"\x01" * 8), Fz(0x001, b"\x00" * 8, is_extended=True), Fz(0x000, b"", is_remote=True, dlc=8),
                 Fz(0x000, b"\x01\x02"), Fz(0x000, b"\x07" + b"\x00" * 7)]
    faults = run_bus("leg.toml", strangers, 1)
    assert not faults, faults
    faults = run_bus("leg.toml", [Fz(0x040, bytes(8), is_error=True)], 1)
    assert faults == {"BusFault": 1}
    assert cfg.joint_names == ("hip_pitch", "knee")
