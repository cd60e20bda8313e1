"""The transport's own round trip, for the same frames as a closed-loop case.

    python -m hil.benchmark.echo serve -i IFACE -c CH [-c CH ...]        answer every frame at once
    python -m hil.benchmark.echo probe -i IFACE -c CH ... --frames N --rate HZ --duration S

`serve` answers each frame it hears with one frame of the same length, on the same bus, at once:
a driver with no work to do. `probe` does what the control loop's exchange does, nothing more:
every period, N frames to every bus, then waits for N answers from each (python-can, as
drivers.bus does). It prints one JSON line: the round trip's p50 / p99 / max, answers lost.
Beside the loop's bus phase it says how much of that phase is the transport, not the stack.
"""

from __future__ import annotations

import argparse
import json
import sys
import time


def serve(interface: str, channels: list[str]) -> int:
    import selectors

    import can

    buses = [can.Bus(interface=interface, channel=ch, receive_own_messages=False) for ch in channels]
    sel = selectors.SelectSelector()
    for b in buses:
        sel.register(b.fileno(), selectors.EVENT_READ, b)
    print(json.dumps({"ready": True}), flush=True)
    try:
        while True:
            for key, _ in sel.select(1.0):
                b = key.data
                while (m := b.recv(0.0)) is not None:
                    b.send(can.Message(arbitration_id=m.arbitration_id + 1, data=m.data, is_extended_id=False))
    except KeyboardInterrupt:
        pass
    finally:
        for b in buses:
            b.shutdown()
    return 0


def probe(interface: str, channels: list[str], frames: int, rate_Hz: float, duration_s: float,
          timeout_s: float) -> dict:
    import can

    from hil.loop import Clock, percentiles

    buses = [can.Bus(interface=interface, channel=ch, receive_own_messages=False) for ch in channels]
    msgs = [can.Message(arbitration_id=0x10 + 2 * i, data=bytes(8), is_extended_id=False) for i in range(frames)]
    clock = Clock(1.0 / rate_Hz)
    rtt, lost = [], 0
    try:
        time.sleep(0.2)                    # the echo's socket is seen (local: a peer scan)
        for _ in range(int(duration_s * rate_Hz)):
            clock.wait()
            t0 = time.perf_counter()
            for b in buses:
                for m in msgs:
                    b.send(m)
            deadline = time.monotonic() + timeout_s
            for b in buses:
                got = 0
                while got < frames:
                    m = b.recv(max(0.0, deadline - time.monotonic()))
                    if m is None:
                        break
                    got += 1
                lost += frames - got
            rtt.append((time.perf_counter() - t0) * 1e6)
    finally:
        for b in buses:
            b.shutdown()
    return {"round_trip_us": percentiles(rtt, (50, 99)), "lost": lost, "cycles": len(rtt),
            "frames_per_bus": frames, "buses": len(buses)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mode", choices=("serve", "probe"))
    ap.add_argument("-i", "--interface", required=True)
    ap.add_argument("-c", "--channel", action="append", required=True)
    ap.add_argument("--frames", type=int, default=2, help="frames per bus per cycle")
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--timeout", type=float, default=0.0008)
    ap.add_argument("--cpu", type=int, default=None)
    ap.add_argument("--fifo", action="store_true")
    args = ap.parse_args(argv)
    if args.fifo:
        from hil.loop import realtime_setup
        realtime_setup(cpu=args.cpu)
    elif args.cpu is not None:
        import os
        os.sched_setaffinity(0, {args.cpu})
    if args.mode == "serve":
        return serve(args.interface, args.channel)
    print(json.dumps(probe(args.interface, args.channel, args.frames, args.rate, args.duration, args.timeout)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
