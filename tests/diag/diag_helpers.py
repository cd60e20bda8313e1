"""Constants and small helpers of the diagnostics' tests, imported by this module's name (a
``from conftest import`` would clash with the other test folders' conftest modules)."""

from __future__ import annotations

import itertools
import os
import time
import uuid
from pathlib import Path

CONFIG = Path(__file__).resolve().parents[2] / "config"
STANDS = {name: CONFIG / f"stand_{name}.toml" for name in ("ak80-9", "ak10-9", "dm8009", "odrive")}

# gains for the AK80-9 stand (flywheel 0.01 kg m^2): about 7 Hz, well damped
KP, KD = "20", "0.6"

_count = itertools.count()


def unique_channel() -> str:
    """A virtual channel no other test uses (python-can's registry is process-global)."""
    return f"diag-{os.getpid()}-{next(_count)}-{uuid.uuid4().hex[:6]}"


def wait_until(pred, timeout_s: float = 5.0, dt: float = 0.01) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(dt)
    return pred()
