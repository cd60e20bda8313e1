"""``hil record``, ``hil replay`` and ``hil decode``: bus captures in python-can's log formats,
chosen by file extension (``.blf``, ``.asc``, ``.log`` = candump -L, ``.csv``, ``.trc``,
``.mf4`` ...) through ``can.Logger`` / ``can.LogReader``; ``.mcap`` is ours (hil.streams: one
channel of raw frames per bus, /can/<channel>), read back by decode and replay alike.

``decode`` prints each frame as our protocols' values (each protocol decodes its own frames:
``Protocol.describe_frame``; MIT: commands to ``motor_id``, replies on ``master_id`` with the
motor in byte 0; ODrive: ``node_id << 5 | cmd``): which protocol an ID speaks comes from the
config's joint map, or from ``--protocol`` for every ID. Commands and replies of known joints are also shown joint side
(through the joint map's conversion, ``drivers.motor.JointMap``).

``replay`` sends the host's frames of a capture (commands, special frames, ODrive requests;
the motors' replies too with ``--all``) with their original timing. It moves motors, so it asks
first, and it holds a ``MotorBus`` for the config's joints on that bus for the whole replay:
however it ends, those motors are damped and disabled.
"""

from __future__ import annotations

import time
from pathlib import Path
from dataclasses import dataclass

from hil.diag.common import EXIT_FAIL, EXIT_REFUSED, DiagError


# -- record ----------------------------------------------------------------------------------

NUMBERED_FORMATS = (".blf", ".asc", ".trc")   # they store a channel number, not a name


class Numbered:
    """python-can's writer, with each bus's channel given as its index where the format stores a
    number (python-can reads one off the name's trailing digits: "diag-12-081283" is 81283, and
    BLF fails above 65535), and its first error kept (a Notifier thread would swallow it and
    leave an empty file)."""

    def __init__(self, writer, channels, numbered: bool) -> None:
        self.writer = writer
        self.index = {c: i for i, c in enumerate(channels)} if numbered else None
        self.error: Exception | None = None

    def __call__(self, msg) -> None:
        self.on_message_received(msg)

    def on_message_received(self, msg) -> None:
        if self.error is not None:
            return
        if self.index is not None:
            msg.channel = self.index.get(msg.channel, 0)
        try:
            self.writer.on_message_received(msg)
        except Exception as e:  # noqa: BLE001 - reported by record() when it ends
            self.error = e

    def on_error(self, exc: Exception) -> None:
        self.error = self.error or exc

    def stop(self) -> None:
        self.writer.stop()


def _fd(specs) -> bool:
    """Whether a protocol of the joint map speaks CAN-FD (``Protocol.fd``): open for FD frames."""
    from drivers.protocols import get_protocol

    return any(getattr(get_protocol(n), "fd", False) for n in {s.protocol for s in specs})


def record(st, channels, path: str, duration_s: float | None, on_start=None) -> dict:
    import can

    from drivers.rawio import big_receive_buffer
    from hil.diag.scan import _open_raw

    counts: dict[int, int] = {}

    class Count(can.Listener):
        def on_message_received(self, msg):
            counts[msg.arbitration_id] = counts.get(msg.arbitration_id, 0) + 1

    try:
        if Path(path).suffix.lower() == ".mcap":
            from hil.streams import CanStreams, Streams

            streams = Streams()
            streams.open_mcap(path)
            writer = Numbered(CanStreams(streams), channels, False)
        else:
            writer = Numbered(can.Logger(path), channels, Path(path).suffix.lower() in NUMBERED_FORMATS)
    except ValueError as e:  # unknown extension
        raise DiagError(f"{path}: {e}", EXIT_REFUSED) from None
    buses = []
    notifier = None
    interrupted = False
    t0 = time.monotonic()
    try:
        fd = _fd(st.specs)
        for ch in channels:
            buses.append(_open_raw(st.interface, ch, st.bitrate, fd=fd))
            # a recorder that falls behind for a while (a loaded computer) must not lose frames:
            # the kernel holds them meanwhile
            big_receive_buffer(buses[-1])
        notifier = can.Notifier(buses, [writer, Count()], timeout=0.05)
        if on_start is not None:
            on_start()
        try:
            if duration_s is None:
                while True:
                    time.sleep(0.1)
            else:
                end = t0 + duration_s
                while (left := end - time.monotonic()) > 0:
                    time.sleep(min(left, 0.1))
        except KeyboardInterrupt:
            interrupted = True
    finally:
        if notifier is not None:
            notifier.stop()   # stops its listeners too: the writer flushes and closes
        else:
            writer.stop()
        for b in buses:
            b.shutdown()
    if writer.error is not None:
        raise DiagError(f"{path}: the frames could not be written: {writer.error}", EXIT_FAIL)
    return {"command": "record", "file": str(path), "channels": list(channels),
            "duration_s": time.monotonic() - t0, "frames": sum(counts.values()),
            "frames_by_id": {f"0x{k:03X}": v for k, v in sorted(counts.items())},
            "interrupted": interrupted}


# -- decode ----------------------------------------------------------------------------------

@dataclass
class Decoded:
    t_s: float
    channel: object
    arbitration_id: int
    dlc: int
    data: bytes
    is_remote: bool
    protocol: str | None
    direction: str          # "to motor", "from motor" or "?"
    kind: str               # command, special, reply, heartbeat, request, ..., unknown
    joint: str | None
    motor_id: int | None
    values: dict
    joint_values: dict
    error: str | None = None

    def as_dict(self) -> dict:
        return {"t_s": self.t_s, "channel": self.channel,
                "arbitration_id": self.arbitration_id, "id_hex": f"0x{self.arbitration_id:03X}",
                "dlc": self.dlc, "data": self.data.hex(), "remote": self.is_remote,
                "protocol": self.protocol, "direction": self.direction, "kind": self.kind,
                "joint": self.joint, "motor_id": self.motor_id, "values": self.values,
                "joint_values": self.joint_values, "error": self.error}


class Decoder:
    """Frame -> our protocols' values, from the joint map (or one protocol for every ID): each
    protocol decodes its own frames (``Protocol.describe_frame``, drivers.protocols); the
    joint-side view goes through the joint map's conversion (``drivers.motor.JointMap``)."""

    # the motor-side names describe_frame gives -> the joint-side ones shown
    JOINT = {"p_des_rad": "q_d_rad", "v_des_rad_s": "qdot_d_rad_s", "kp": "kp_Nm_per_rad",
             "kd": "kd_Nm_s_per_rad", "t_ff_Nm": "tau_ff_Nm", "p_rad": "q_rad", "v_rad_s": "qdot_rad_s",
             "t_Nm": "tau_Nm"}

    def __init__(self, specs, protocol: str | None = None, entry: dict | None = None) -> None:
        from drivers.protocols import get_protocol

        self.protocol = protocol
        self.entry = entry
        names = [protocol] if protocol is not None else list(dict.fromkeys(s.protocol for s in specs))
        self.protocols = [(get_protocol(n), [s for s in specs if s.protocol == n]) for n in names]

    def decode(self, msg, t0: float = 0.0) -> Decoded:
        d = Decoded(t_s=msg.timestamp - t0, channel=msg.channel, arbitration_id=msg.arbitration_id,
                    dlc=msg.dlc, data=bytes(msg.data), is_remote=msg.is_remote_frame,
                    protocol=None, direction="?", kind="unknown", joint=None, motor_id=None,
                    values={}, joint_values={})
        if msg.is_error_frame:
            from drivers.bus import describe_error_frame
            d.kind, d.error = "error frame", describe_error_frame(msg)
            return d
        forced = self.protocol is not None
        for proto, specs in self.protocols:
            entry = self.entry if self.entry is not None and self.entry.get("protocol") == proto.name else None
            try:
                out = proto.describe_frame(d.arbitration_id, d.data, d.is_remote, specs, forced, entry)
            except Exception as e:  # noqa: BLE001 - a frame its codec refuses: keep it, say why
                d.protocol, d.error = proto.name, str(e)
                return d
            if out is None:
                continue
            spec = out.get("spec")
            d.protocol, d.direction, d.kind = proto.name, out["direction"], out["kind"]
            d.motor_id, d.joint = out.get("motor_id"), spec.joint if spec is not None else None
            d.values, d.error = out.get("values", {}), out.get("error")
            if spec is not None and out.get("motor"):
                d.joint_values = self.joint_side(spec, out["motor"])
            return d
        if msg.is_extended_id:
            d.error = "extended (29-bit) id: none of these protocols' frames"
        return d

    @classmethod
    def joint_side(cls, spec, motor: dict) -> dict:
        from drivers.motor import JointMap

        jm = JointMap(spec)
        k = jm.kd_to_motor(1.0)               # motor gain per joint gain (1 / N^2)
        out = {}
        for name, x in motor.items():
            if name in ("p_rad", "p_des_rad"):
                y = jm.to_joint(x, 0.0, 0.0)[0]
            elif name in ("v_rad_s", "v_des_rad_s"):
                y = jm.to_joint(0.0, x, 0.0)[1]
            elif name in ("t_Nm", "t_ff_Nm"):
                y = jm.to_joint(0.0, 0.0, x)[2]
            else:                             # kp, kd
                y = x / k
            out[cls.JOINT[name]] = y
        return out


def read_capture(path: str):
    import can

    if Path(path).suffix.lower() == ".mcap":
        return read_mcap_capture(path)
    try:
        return list(can.LogReader(path))
    except ValueError as e:  # unknown extension
        raise DiagError(f"{path}: {e}", EXIT_REFUSED) from None


def read_mcap_capture(path: str) -> list:
    """The frames of a ``hil record`` MCAP (its /can/<channel> channels) as python-can Messages."""
    import can

    from hil.streams import read_messages

    try:
        msgs = [can.Message(timestamp=m["t_s"], arbitration_id=m["id"], is_extended_id=m["extended"],
                            is_remote_frame=m["remote"], is_error_frame=m["error"], dlc=m["dlc"],
                            data=bytes.fromhex(m["data"]), channel=m["channel"])
                for topic, _, _, m in read_messages(path) if topic.startswith("/can/")]
    except (KeyError, ValueError, TypeError) as e:
        raise DiagError(f"{path}: not a hil record MCAP capture ({type(e).__name__}: {e})", EXIT_REFUSED) from None
    except Exception as e:  # noqa: BLE001 - the mcap reader's own errors (not an MCAP file, cut short)
        raise DiagError(f"{path}: cannot read the MCAP file: {e}", EXIT_REFUSED) from None
    return sorted(msgs, key=lambda m: m.timestamp)


def decode_file(path: str, decoder: Decoder) -> list[Decoded]:
    msgs = read_capture(path)
    t0 = msgs[0].timestamp if msgs else 0.0
    return [decoder.decode(m, t0) for m in msgs]


def _fmt_values(v: dict) -> str:
    parts = []
    for k, x in v.items():
        if isinstance(x, float):
            parts.append(f"{k}={x:.4g}")
        elif x is not None:
            parts.append(f"{k}={x}")
    return " ".join(parts)


def decoded_line(d: Decoded) -> str:
    data = "R" if d.is_remote else d.data.hex(" ")
    what = d.kind
    vals = d.joint_values or d.values
    if d.kind == "special":
        what = d.values["special"]
        vals = {}
    side = " (joint side)" if d.joint_values else ""
    text = f"{d.t_s:10.6f}  {str(d.channel):>6}  {d.arbitration_id:03X}  [{d.dlc}] {data:<23}  " \
           f"{d.protocol or '?':<6} {d.joint or '-':<10} {what:<9} {_fmt_values(vals)}{side}"
    if d.error:
        text += f"  !! {d.error}"
    return text.rstrip()


# -- replay ----------------------------------------------------------------------------------

def replay(st, specs, path: str, decoder: Decoder, send_all: bool, args) -> dict:
    import can

    from hil.diag.common import confirm, note, open_bus
    from hil.diag.motion import require_confirmable
    from hil.diag.scan import _open_raw

    msgs = read_capture(path)
    frames = []
    for m in msgs:
        if m.is_error_frame:
            continue
        d = decoder.decode(m)
        if send_all or d.direction == "to motor":
            frames.append((m, d))
    if not frames:
        raise DiagError(f"{path}: nothing to replay ({len(msgs)} frames, none sent by a host; "
                        "--all replays every frame)", EXIT_REFUSED)
    channels = st.channels
    if len(channels) != 1:
        raise DiagError(f"replay needs one bus, the joint map has {len(channels)}: "
                        "pass -c CHANNEL", EXIT_REFUSED)
    channel = channels[0]
    span = frames[-1][0].timestamp - frames[0][0].timestamp
    joints = sorted({d.joint for _, d in frames if d.joint})
    specials = sorted({d.values.get("special") for _, d in frames if d.kind == "special"})
    require_confirmable(args)
    confirm(args, f"hil replay: will send {len(frames)} frames of {path} over {span:.2f} s on "
                  f"{channel} (to joints: {', '.join(joints) or 'none of the joint map'}; "
                  f"special frames: {', '.join(specials) or 'none'}). They can move motors. "
                  "When it ends, however it ends, the joint map's motors on this bus are damped "
                  "and disabled.")
    sent = 0
    t_start = time.monotonic()
    interrupted = False
    guard_specs = [s for s in specs if s.channel == channel]
    raw = _open_raw(st.interface, channel, st.bitrate, fd=_fd(specs) or any(m.is_fd for m, _ in frames))
    try:
        with open_bus(st, guard_specs) if guard_specs else _nothing():
            t_first = frames[0][0].timestamp
            try:
                for m, _ in frames:
                    wait = (m.timestamp - t_first) - (time.monotonic() - t_start)
                    if wait > 0:
                        time.sleep(wait)
                    out = can.Message(arbitration_id=m.arbitration_id, data=m.data,
                                      is_extended_id=m.is_extended_id, is_fd=m.is_fd,
                                      bitrate_switch=m.bitrate_switch,
                                      is_remote_frame=m.is_remote_frame, dlc=m.dlc)
                    raw.send(out, timeout=0.05)
                    sent += 1
            except KeyboardInterrupt:
                interrupted = True
                note("hil replay: interrupted: damping and disabling")
    finally:
        raw.shutdown()
    if interrupted:
        raise KeyboardInterrupt
    return {"command": "replay", "file": str(path), "channel": channel, "sent": sent,
            "frames_in_file": len(msgs), "duration_s": time.monotonic() - t_start,
            "joints": joints}


class _nothing:
    def __enter__(self):
        return None

    def __exit__(self, *a):
        return False
