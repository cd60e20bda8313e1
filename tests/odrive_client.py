"""Another CANSimple client than ours: the odrive-can package's ODriveCAN, which builds its frames
from ODrive's own DBC (Set_Axis_State in 8 bytes). ``close_the_loop(bus, node)`` takes an axis to
closed loop, moves it by position, reads the encoder back and idles it, as a user of that package
would (tests/sim_backend/test_sim_odrive_client.py on python-can's virtual bus,
tests/vcan/test_emulator_vcan.py on vcan0 against `hil emulate`).

The position comes from the ODrive's cyclic encoder estimates (its feedback callback), not from
its RTR request: ODriveCAN hands a request the next frame with the requested id through a
one-slot queue, so a cyclic estimate and the reply arriving together block its message handler
(odrive-can 2.1), its heartbeats stop, and the next set_axis_state times out. A real ODrive
sends the same cyclic estimates (encoder_msg_rate_ms): the same would happen there."""

from __future__ import annotations

import asyncio

from odrive_can.odrive import ODriveCAN


async def _close_the_loop(bus, node: int, target_rev: float) -> dict:
    drv = ODriveCAN(axis_id=node, can_bus=bus)
    await drv.start()                                       # waits for its first heartbeat
    states = [drv.axis_state]
    drv.set_controller_mode("POSITION_CONTROL", "PASSTHROUGH")
    await drv.set_axis_state("CLOSED_LOOP_CONTROL")         # waits (1 s at most) for the heartbeat
    states.append(drv.axis_state)
    seen: list[float] = []                                 # the ODrive's cyclic encoder estimates
    drv.feedback_callback = lambda msg, _drv: seen.append(msg.data["Pos_Estimate"])
    drv.set_input_pos(target_rev)
    pos = None
    for _ in range(40):                                     # up to 2 s
        await asyncio.sleep(0.05)
        pos = seen[-1] if seen else None
        if pos is not None and abs(pos - target_rev) < 0.01:
            break
    await drv.set_axis_state("IDLE")
    states.append(drv.axis_state)
    # its reader thread ends at its next receive timeout (1 s): wait for it while the loop still
    # runs, or a frame it reads meanwhile goes to a closed loop ("coroutine 'Queue.put' was never
    # awaited"). Not drv.stop(): that joins the thread inside the loop and sends IDLE again.
    drv._running = False
    await asyncio.to_thread(drv._recieve_thread.join, 3.0)
    return {"pos": pos, "states": states}


def close_the_loop(bus, node: int, target_rev: float = 0.5) -> dict:
    """{"pos": the last Pos_Estimate (rev), "states": the axis states it saw: before, closed, idle}."""
    return asyncio.run(_close_the_loop(bus, node, target_rev))
