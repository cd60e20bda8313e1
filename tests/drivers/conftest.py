"""Fixtures for the drivers tests: unique virtual channels and motor peers."""

from __future__ import annotations

import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(__file__))

from drivers_helpers import unique_channel  # noqa: E402
from drivers_peer import MotorPeer  # noqa: E402


@pytest.fixture
def channel() -> str:
    return unique_channel()


@pytest.fixture
def peers():
    """Factory: peers(channel) makes a MotorPeer (start it yourself); all are stopped after."""
    made: list[MotorPeer] = []

    def make(channel: str, **kw) -> MotorPeer:
        p = MotorPeer(channel, **kw)
        made.append(p)
        return p

    yield make
    for p in made:
        try:
            p.stop()
        except Exception:
            pass
