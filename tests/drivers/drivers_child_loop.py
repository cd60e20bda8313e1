"""Child process for the exit-path tests: a control loop on a virtual bus with an
in-process peer that writes every frame it receives to a file (one line each:
"ID D|R HEXDATA").  Usage: python drivers_child_loop.py RECORD_FILE [raise|forever|hold]
Prints READY once enabled and cycling; exits however the parent makes it.  "hold": like
"forever" with a HOLD_S damping hold, and the stop report printed as JSON at the end.
"""

from __future__ import annotations

import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from drivers_helpers import AK80_9, mit_spec, unique_channel  # noqa: E402
from drivers_peer import MotorPeer  # noqa: E402
from drivers.bus import MotorBus  # noqa: E402
from drivers.motor import JointCommand  # noqa: E402
from drivers.safety import SafetyConfig  # noqa: E402

HOLD_S = 60.0   # "hold": far longer than the test waits


def main() -> None:
    record, mode = sys.argv[1], (sys.argv[2] if len(sys.argv) > 2 else "forever")
    channel = unique_channel("child")
    peer = MotorPeer(channel, record_path=record)
    for mid in (1, 2):
        peer.add_mit(mid, AK80_9)
    peer.start()
    specs = [mit_spec(f"j{mid}", channel, mid) for mid in (1, 2)]
    bus = None
    try:
        with MotorBus(specs, interface="virtual", reply_timeout_s=0.05,
                      safety=SafetyConfig(damp_hold_s=HOLD_S if mode == "hold" else 0.02)) as bus:
            bus.enable()
            n = 0
            while True:
                bus.cycle([JointCommand(0.0, 0.0, 50.0, 0.5, 0.0)] * 2)
                n += 1
                if n == 20:
                    print("READY", flush=True)
                    if mode == "raise":
                        raise RuntimeError("controller bug")
                time.sleep(0.001)
    finally:
        peer.stop()
        if mode == "hold" and bus is not None and bus.stop_report is not None:
            print(json.dumps(bus.stop_report.as_dict()), flush=True)


if __name__ == "__main__":
    main()
