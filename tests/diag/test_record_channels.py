"""hil record's writer (hil.diag.capture.Numbered): formats that store a channel number get the
bus's index, not python-can's reading of the name's trailing digits (which overflows BLF's 16 bits
for a name like "diag-12-081283", in a Notifier thread that swallows the error and leaves an
empty file); a write error is kept, for record() to report."""

import can
import pytest

from hil.diag.capture import Numbered

NAME = "diag-12020-42-081283"      # the trailing digits read as channel 81283


def frame():
    return can.Message(arbitration_id=1, data=bytes(8), is_extended_id=False, channel=NAME)


def test_plain_python_can_cannot_write_this_channel_to_blf(tmp_path):
    w = can.Logger(str(tmp_path / "raw.blf"))
    with pytest.raises(Exception):
        w.on_message_received(frame())
    w.stop()


@pytest.mark.parametrize("ext", ["blf", "asc"])
def test_numbered_channels_write_and_read_back(tmp_path, ext):
    path = tmp_path / f"capture.{ext}"
    w = Numbered(can.Logger(str(path)), [NAME], numbered=True)
    for _ in range(3):
        w(frame())
    w.stop()
    assert w.error is None
    back = list(can.LogReader(str(path)))
    assert len(back) == 3 and all(m.arbitration_id == 1 for m in back)


def test_a_write_error_is_kept_not_lost(tmp_path):
    class Broken(can.Listener):
        def on_message_received(self, msg):
            raise OSError("disk full")

    w = Numbered(Broken(), [NAME], numbered=False)
    w(frame())
    assert isinstance(w.error, OSError)
