"""The vcan suite: tests that need a real SocketCAN ``vcan0``.

Everything collected under ``tests/vcan/`` is marked ``vcan`` (by the hook below, whether or not
the module sets ``pytestmark``), so ``pytest -m "not vcan"`` leaves it out and ``pytest -m vcan``
runs exactly it. ``bash tools/test.sh`` runs it on the host's vcan0 when the kernel has CAN,
otherwise inside user-mode Linux (tools/vcan/uml-run), where the tests are root on a
uniprocessor guest: never assume two CPUs, and leave generous timeouts.

Adding a test here: put it in ``tests/vcan/test_*.py``, take the ``vcan_channel`` fixture (it
returns the interface name, and fails -- with HIL_REQUIRE_VCAN=1, as in CI -- or skips, with the
reason, when there is no vcan0), open buses with the ``can_bus`` factory so they are closed, start
other processes (an emulator, a ``hil`` command) with ``spawn`` so they are killed at the end, and
use ``vcan_link`` to take the interface down: it brings it back up afterwards. Never use
python-can's udp_multicast interface: it routes off the machine.
"""
from __future__ import annotations

import errno
import os
import queue
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Callable, Iterator

import can
import pytest

HERE = Path(__file__).resolve().parent
VCAN_CHANNEL = os.environ.get("HIL_VCAN_CHANNEL", "vcan0")
IFF_UP = 0x1


def vcan_required() -> bool:
    """HIL_REQUIRE_VCAN=1: a vcan test that cannot run is a failure, not a skip."""
    return os.environ.get("HIL_REQUIRE_VCAN", "0") not in ("", "0", "false", "no")


def unavailable(reason: str) -> None:
    """Fail (HIL_REQUIRE_VCAN=1) or skip with the reason; never returns."""
    if vcan_required():
        pytest.fail(f"HIL_REQUIRE_VCAN=1 and {reason}", pytrace=False)
    pytest.skip(f"{reason} (run `bash tools/test.sh`, which uses user-mode Linux where the kernel has no CAN)")


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    # tryfirst: the mark must be there before `-m` deselects.
    for item in items:
        if HERE in Path(str(item.fspath)).resolve().parents:
            item.add_marker(pytest.mark.vcan)


def link_is_up(channel: str) -> bool:
    try:
        flags = int(Path(f"/sys/class/net/{channel}/flags").read_text(), 16)
    except (OSError, ValueError):
        return False
    return bool(flags & IFF_UP)


def vcan_problem(channel: str) -> str | None:
    """Why `channel` cannot be used as a SocketCAN interface, or None when it can."""
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no socket.AF_CAN"
    try:
        sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as exc:
        if exc.errno == errno.EAFNOSUPPORT:
            return f"this kernel has no SocketCAN (socket(AF_CAN) errno {exc.errno}: CONFIG_CAN not set)"
        return f"socket(AF_CAN) failed: {exc}"
    with sock:
        try:
            sock.bind((channel,))
        except OSError as exc:
            return f"no SocketCAN interface {channel} ({exc.strerror}); create it with tools/vcan/setup-vcan.sh"
    if not link_is_up(channel):
        return f"{channel} exists but is down (ip link set up {channel})"
    return None


@pytest.fixture(scope="session")
def vcan_channel() -> str:
    """The name of an up SocketCAN vcan interface ("vcan0"); fails or skips (see module doc) if none."""
    problem = vcan_problem(VCAN_CHANNEL)
    if problem:
        unavailable(problem)
    return VCAN_CHANNEL


@pytest.fixture
def can_bus(vcan_channel: str) -> Iterator[Callable[..., can.BusABC]]:
    """Factory: ``can_bus(**kwargs)`` opens a socketcan bus on vcan0; all are shut down afterwards."""
    buses: list[can.BusABC] = []

    def open_bus(**kwargs) -> can.BusABC:
        kwargs.setdefault("channel", vcan_channel)
        bus = can.Bus(interface="socketcan", **kwargs)
        buses.append(bus)
        return bus

    yield open_bus
    for bus in buses:
        bus.shutdown()


class Child:
    """A process started by ``spawn``: a thread collects its stdout lines (``lines``: all of them so
    far) so a test can wait for one with a timeout (``expect``) without blocking forever."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.proc = proc
        self.lines: list[str] = []
        self._queue: queue.Queue[str | None] = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))
            self._queue.put(self.lines[-1])
        self._queue.put(None)

    def expect(self, text: str, timeout: float = 20.0) -> str:
        """The next stdout line containing `text`; AssertionError (with what it printed) on timeout
        or exit."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            try:
                line = self._queue.get(timeout=max(left, 0.0))
            except queue.Empty:
                raise AssertionError(f"no line with {text!r} from {self.proc.args} within {timeout} s; "
                                     f"it printed {self.lines}") from None
            if line is None:
                self._queue.put(None)
                raise AssertionError(f"{self.proc.args} exited ({self.proc.wait()}) before printing "
                                     f"{text!r}; it printed {self.lines}")
            if text in line:
                return line

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._reader.join(timeout=5)
        for stream in (self.proc.stdout, self.proc.stdin):
            if stream is not None:
                stream.close()


@pytest.fixture
def spawn() -> Iterator[Callable[..., Child]]:
    """Factory: ``spawn(argv, **popen_kwargs)`` starts a process (text mode, stdout read line by line,
    stderr inherited so it shows in pytest's report) as a ``Child``; stopped at teardown."""
    children: list[Child] = []

    def start(argv: list[str], **kwargs) -> Child:
        kwargs.setdefault("stdin", subprocess.DEVNULL)
        child = Child(subprocess.Popen(argv, stdout=subprocess.PIPE, text=True, bufsize=1, **kwargs))
        children.append(child)
        return child

    yield start
    for child in children:
        child.stop()


def require_tool(name: str) -> str:
    """Path of a command-line tool (cansend, candump, ip), or fail/skip naming its package."""
    path = shutil.which(name)
    if path is None:
        package = {"cansend": "can-utils", "candump": "can-utils", "ip": "iproute2"}.get(name, name)
        unavailable(f"`{name}` is not installed (Debian package {package}; tools/vcan/install-deps.sh)")
    return path


class VcanLink:
    """Takes the vcan interface down and up (``ip link set``); needs root / CAP_NET_ADMIN."""

    def __init__(self, channel: str) -> None:
        self.channel = channel
        self.ip = require_tool("ip")

    def set(self, state: str) -> None:
        res = subprocess.run([self.ip, "link", "set", self.channel, state], capture_output=True,
                             text=True, timeout=30)
        if res.returncode != 0:
            raise RuntimeError(f"ip link set {self.channel} {state}: {res.stderr.strip()}")
        want = state == "up"
        deadline = time.monotonic() + 10
        while link_is_up(self.channel) != want:
            if time.monotonic() > deadline:
                raise RuntimeError(f"{self.channel} did not go {state}")
            time.sleep(0.01)

    def down(self) -> None:
        self.set("down")

    def up(self) -> None:
        self.set("up")


@pytest.fixture
def vcan_link(vcan_channel: str) -> Iterator[VcanLink]:
    """Control of vcan0's link state, restored to up at teardown whatever the test did."""
    if os.geteuid() != 0:
        unavailable(f"taking {vcan_channel} down needs root (CAP_NET_ADMIN)")
    link = VcanLink(vcan_channel)
    try:
        yield link
    finally:
        link.up()


@pytest.fixture
def python() -> str:
    """The interpreter running the tests, for child processes (the same virtual environment)."""
    return sys.executable
