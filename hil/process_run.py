"""A real run as a leg is run: the emulated leg and `hil hop` as separate processes, in real
time, from an idle leg; optionally an action mid-run (SIGTERM to the controller, the emulator
killed). For the tests of both layers and for measuring the whole sequence.

    run = run_realtime("udp-netns", hops=3, idle_s=3.0, workdir=tmp)          # the acceptance run
    run = run_realtime("udp-netns", action="sigterm", act_in="push", ...)     # SIGTERM mid-hop

What runs, each its own process on the bus:
  hil emulate   real time (its physics follows the wall clock from its start), truth log; the
                motors are off while it idles: the leg falls onto the rig as a real one lies;
                replies leave as the config's wire delivers them (``wire=False``: at once)
  hil record    a passive third node: every frame with the kernel's timestamp (candump -L);
                on SocketCAN can-utils' candump itself
  hil hop       the controller: bring-up, hops, lowering, safe stop; telemetry, JSON summary
After the controller exits the emulator goes on for `settle_s`, so the truth log shows what the
leg did after the last frame. `pinned`: emulator and controller each on a CPU of its own at
SCHED_FIFO, as a control computer is set up (`pinning()`; `hil bench` does the same).

Transports (hil.benchmark.closed_loop.transport):
  udp-netns  python-can udp_multicast in a private network namespace with only loopback (root)
  vcan       SocketCAN vcan0 (a kernel with CAN; the test bench's user-mode Linux guest)
  local      drivers.localbus (UNIX datagram sockets: no root, no kernel CAN)
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from hil.faults import BusTrace, CaseResult, Seen, _safe_stop, tap_losses

ACTIONS = (None, "sigterm", "sigint", "kill-emulator")

# The test bench's user-mode Linux guest has one CPU for the emulator, the controller and the
# recorder, and every system call is slow there: measured with bench/bench_run.py --transport
# vcan, at 500 Hz the exchange alone takes 1.5 ms (p50) and the cycles start up to 4 ms late
# (p99, 67 overruns in 1250 cycles), at 250 Hz 0.4-1.7 ms (p99, 1-14 overruns in 3900 cycles,
# five runs): the guest holds 250 Hz. Two things of the leg are tuned for
# 1 kHz and are scaled for it: the eq. 11 damping (K_d,z = 1000 N*s/m: with the foot on the
# stiff ground the small mass it moves makes that term unstable below about 500 Hz, K_d dt /
# m_foot near 2: 250 N*s/m here), and the take-off speed (at 2 m/s the landing's knee speed
# reference is 10.1 rad/s at 1 kHz and 10.4 at 250 Hz, against the joint's 10.5 rad/s limit;
# 1.6 m/s here leaves the margin a touchdown seen 4 ms late needs).
GUEST_RATE_HZ = 250.0
# The lowering's own damping (config/leg.toml [lowering]) likewise: 300 N*s/m let the folded leg
# swing past the knee's soft limit (2.62 of 2.6 rad) at 250 Hz on the leg as built.
# The wire's timing (the drive's reply delay, arbitration, wire time: emulator.bus_timing) is the
# config's, as on the host. It was off here while the enable had one window: a reply waiting out
# its 100-400 us behind the one CPU's other processes missed the enable's 2 ms (CI: "no reply to
# the first command after enable", 2 of 3 runs). The enable retries now (safety.enable_retries).
GUEST_OVERRIDES = {"impedance": {"K_d_N_s_per_m": [100.0, 250.0]}, "hop": {"v1_m_s": 1.6},
                   "lowering": {"K_d_N_s_per_m": [100.0, 150.0]}}


def guest_config(out_dir: Path) -> Path:
    """The default leg as the one-CPU guest runs it in real time (see GUEST_RATE_HZ)."""
    from hil.benchmark.closed_loop import case_config
    from hil.config import DEFAULT_CONFIG

    return case_config(DEFAULT_CONFIG, GUEST_RATE_HZ, Path(out_dir), GUEST_OVERRIDES)


@dataclass
class RealtimeRun:
    """What a run left behind: the controller's exit, its one stderr line, its summary, the
    telemetry, the truth, every frame on the bus, and when the action (if any) happened."""

    transport: str
    returncode: int | None
    stderr: list[str]
    summary: dict | None
    log: Path
    truth: Path
    frames: list[Seen]
    specs: list
    action: str | None = None
    t_action: float | None = None          # time.time() when the test acted
    t_exit: float | None = None            # time.time() when the controller had exited
    emulator: dict | None = None           # the emulator's end report (hil emulate --json), if it printed one

    def stop_check(self) -> CaseResult:
        """The safe stop as the bus shows it (hil.faults): per motor, damping first after its
        last command, nothing but damping until the disable, the disable last; `damped_after`:
        rounds from the last command round to the one by which every motor had damping. A
        recording that lacks replies the controller received is a problem too (the rounds it
        cuts are short: hil.faults.tap_losses)."""
        res = CaseResult("realtime", self.action or "end", self.transport, "stop")
        trace = BusTrace(self.frames, self.specs)
        if trace.first_command is None:
            res.problems.append("no command frame on the bus")
            return res
        if self.summary is not None:
            res.problems.extend(tap_losses(trace, self.summary))
        return _safe_stop(trace, None, res)


@contextlib.contextmanager
def _transport(kind: str, n_buses: int):
    from hil.benchmark.closed_loop import transport

    with transport(kind, n_buses) as t:
        yield t


def _ready(proc: subprocess.Popen, what: str) -> None:
    line = proc.stdout.readline()
    if '"ready"' not in line and not line.startswith("ready"):
        proc.kill()
        raise RuntimeError(f"{what} did not start: {line.strip() or proc.stderr.read().strip()[-500:]}")


def _wait_phase(log: Path, phase: str, proc: subprocess.Popen, timeout_s: float) -> None:
    """Until the telemetry (flushed every 20 rows) shows a row of `phase`."""
    deadline = time.monotonic() + timeout_s
    needle = f",{phase},"
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            why = (proc.stderr.read() if proc.stderr else "").strip().splitlines()
            raise RuntimeError(f"hil hop exited ({proc.returncode}) before the {phase!r} phase"
                               + (f": {why[-1]}" if why else ""))
        with contextlib.suppress(FileNotFoundError):
            if needle in log.read_text():
                return
        time.sleep(0.005)
    raise RuntimeError(f"no {phase!r} phase within {timeout_s:g} s")


def _recorder(interface: str, chans, cargs, cfg_args, capture: Path, python: str) -> list[str]:
    """candump on SocketCAN (C: next to nothing on a one-CPU guest), else `hil record`; both
    write candump -L lines with the kernel's timestamps."""
    import shutil

    from drivers.rawio import LISTENER_RCVBUF_BYTES

    if interface == "socketcan" and len(chans) == 1 and shutil.which("candump"):
        # root: the buffer `hil record` asks for (drivers.rawio.big_receive_buffer), by SO_RCVBUFFORCE
        rcvbuf = ["-r", str(LISTENER_RCVBUF_BYTES)] if os.geteuid() == 0 else []
        return ["sh", "-c", f'exec candump {" ".join(rcvbuf)} -L {chans[0]} > "{capture}"']
    return [python, "-m", "hil.cli", "record", "-i", interface, *cargs, *cfg_args, "--json", str(capture)]


def _frames(path: Path, channels: list[str]) -> list[Seen]:
    """The recorder's frames. A one-bus run: every frame is that bus's (python-can's log writers
    name a frame's channel only where the interface says it: udp_multicast does not)."""
    import can

    out = []
    with contextlib.suppress(FileNotFoundError):
        for m in can.LogReader(str(path)):
            ch = channels[0] if len(channels) == 1 else str(m.channel)
            out.append(Seen(m.timestamp, ch, m.arbitration_id, bytes(m.data), m.is_error_frame,
                            m.is_remote_frame, m.is_extended_id, ts=m.timestamp))
    return out


def pinning() -> tuple[list[str], list[str]]:
    """hil.loop.process_pinning as ``hil hop`` arguments (``--realtime --cpu``): (emulator command
    prefix, hop arguments); the recorder and everything else float."""
    from hil.loop import process_pinning

    emu, cpu = process_pinning()
    return emu, ([] if cpu is None else ["--realtime", "--cpu", str(cpu)])


def run_realtime(transport: str, *, cfg_path: str | Path | None = None, workdir: str | Path,
                 hops: int = 3, idle_s: float = 3.0, settle_s: float = 1.0, action: str | None = None,
                 act_in: str = "push", hop_args: tuple[str, ...] = (), pinned: bool = True,
                 wire: bool = True, timeout_s: float = 300.0, python: str = sys.executable) -> RealtimeRun:
    from hil.config import load_config

    if action not in ACTIONS:
        raise ValueError(f"action {action!r}: one of {ACTIONS}")
    cfg = load_config(cfg_path)
    work = Path(workdir)
    work.mkdir(parents=True, exist_ok=True)
    log, truth, capture = work / "telemetry.csv", work / "truth.csv", work / "frames.log"
    cfg_args = ["--config", str(cfg_path)] if cfg_path else []
    buses = list(cfg.channels)
    emu_pin, hop_pin = pinning() if pinned else ([], [])
    with _transport(transport, len(buses)) as (prefix, interface, chans):
        cmap = dict(zip(buses, chans))
        cargs = [a for b, c in cmap.items() for a in ("-c", f"{b}={c}")]
        procs: list[subprocess.Popen] = []
        result = None
        try:
            rec = subprocess.Popen(prefix + _recorder(interface, chans, cargs, cfg_args, capture, python),
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            procs.append(rec)
            time.sleep(0.5)           # `hil record` prints nothing until the end: let it open its buses
            if rec.poll() is not None:
                raise RuntimeError(f"hil record did not start: {rec.stderr.read().strip()[-500:]}")
            # The wire as the config models it (the drive delay and arbitration: sim_backend.wire).
            # wire=False answers at once.
            emu = subprocess.Popen(prefix + emu_pin + [python, "-m", "sim_backend", "-i", interface, *cargs, *cfg_args,
                                             *([] if wire else ["--plant", "emulator.bus_timing=false"]),
                                             "--truth-log", str(truth), "--json"],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            procs.append(emu)
            _ready(emu, "hil emulate")
            time.sleep(idle_s)        # the motors are off: the leg lies as it falls
            ctl = subprocess.Popen(prefix + [python, "-m", "hil.cli", "hop", "-i", interface, *cargs, *cfg_args,
                                             "--hops", str(hops), "--log", str(log), "--json", "--yes", *hop_pin, *hop_args],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            procs.append(ctl)
            t_action = None
            if action is not None:
                _wait_phase(log, act_in, ctl, timeout_s)
                t_action = time.time()
                if action == "kill-emulator":
                    emu.kill()
                else:
                    ctl.send_signal(signal.SIGTERM if action == "sigterm" else signal.SIGINT)
            out, err = ctl.communicate(timeout=timeout_s)
            t_exit = time.time()
            time.sleep(settle_s)      # the leg goes on after the controller: the truth shows it
            try:
                summary = json.loads(out)
            except ValueError:
                summary = None
            result = RealtimeRun(transport, ctl.returncode, [ln for ln in err.splitlines() if ln.strip()],
                                 summary, log, truth, [], cfg.motor_specs(cmap), action, t_action, t_exit)
        finally:
            for p in reversed(procs):     # the emulator ends with its report, the recorder with its file
                if p.poll() is None:
                    p.send_signal(signal.SIGINT)
                    try:
                        p.wait(10)
                    except subprocess.TimeoutExpired:
                        p.kill()
                        p.wait()
    result.frames = _frames(capture, list(chans))
    result.emulator = end_report(emu.stdout.read())
    return result


def end_report(out: str) -> dict | None:
    """The run report an emulator process printed as it ended (``hil emulate --json``)."""
    for line in reversed(out.splitlines()):
        if line.startswith('{"event": "end"'):
            return json.loads(line)
    return None
