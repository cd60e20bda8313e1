"""Fixtures for every test layer: config files that differ from the default leg in a few keys,
for tests that run `hil` or the emulator as processes (in-process tests change the loaded Config
instead: dataclasses.replace / model_copy)."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Callable

import pytest

LEG = Path(__file__).resolve().parents[1] / "config" / "leg.toml"
SHORT_HOLD_S = 0.05   # a safe-stop hold for tests of the hop, not of the hold (bench/bench_safe_stop.py)
# Real-time runs against the emulator as a process: the emulated drives share this machine's two
# CPUs with the controller and whatever else runs, and go without CPU for 10-15 ms at times
# (measured: its own loop that late, `hil demo --realtime` prints it); a real drive is its own
# MCU and never does. These tests are of the run's path, not of the watchdog (the fault matrix
# measures that, in lockstep and on the bus), so they give the drives 40 ms, not 10, and let a
# window of the link monitor lose a quarter of its replies, not a tenth: one such stall of 21 ms
# is 42 of a 200-cycle window's 400 (a fresh-clone CI run stopped on it, the emulator's replies
# 29 ms late), one of 40 ms is 80.
RT_WATCHDOG_CYCLES = 40
RT_MAX_REPLY_LOSS = 0.25


def write_realtime_variant(directory: Path, **values: str) -> Path:
    """write_leg_variant with the real-time runs' watchdog and reply-loss limit (see above)."""
    return write_leg_variant(directory, watchdog_cycles=str(RT_WATCHDOG_CYCLES),
                             max_reply_loss_fraction=str(RT_MAX_REPLY_LOSS), **values)


def write_leg_variant(directory: Path, **values: str) -> Path:
    """config/leg.toml with each `key = value` line given here replaced (keys unique in the file),
    its URDF and catalogue referred to by absolute path; the file's path."""
    text = LEG.read_text()
    for key, value in values.items():
        text, n = re.subn(rf"(?m)^{key}\s*=.*$", f"{key} = {value}", text)
        assert n == 1, f"{LEG}: {n} lines set {key}"
    text = re.sub(r'(?m)^(urdf|actuators)(\s*=\s*)"([^"]+)"',
                  lambda m: f'{m[1]}{m[2]}"{(LEG.parent / m[3]).as_posix()}"', text)
    path = directory / "leg.toml"
    path.write_text(text)
    return path


@pytest.fixture
def leg_variant(tmp_path: Path) -> Callable[..., Path]:
    """Factory: ``leg_variant(key="value", ...)`` -> a variant of config/leg.toml (see above)."""
    return lambda **values: write_leg_variant(tmp_path, **values)


@pytest.fixture(scope="session")
def short_hold_leg(tmp_path_factory) -> Path:
    """config/leg.toml with control.safe_stop_damp_s = SHORT_HOLD_S."""
    return write_leg_variant(tmp_path_factory.mktemp("leg"), safe_stop_damp_s=str(SHORT_HOLD_S))


@pytest.fixture(scope="session")
def realtime_leg(tmp_path_factory) -> Path:
    """config/leg.toml with the real-time runs' control.watchdog_cycles and
    control.max_reply_loss_fraction (see above)."""
    return write_realtime_variant(tmp_path_factory.mktemp("leg-rt"))


@pytest.fixture(scope="session")
def realtime_short_hold_leg(tmp_path_factory) -> Path:
    """realtime_leg with the short safe-stop hold."""
    return write_realtime_variant(tmp_path_factory.mktemp("leg-rt-hold"), safe_stop_damp_s=str(SHORT_HOLD_S))
