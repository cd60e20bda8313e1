"""drivers.logfile.LogFile: what the caller writes reaches the file, in order, without the
caller doing the write; a log that could not be written says so at close(). RowColumns: rows
read as columns."""

import threading

import pytest

from drivers.logfile import LogFile, RowColumns


def test_lines_arrive_in_order_written_by_another_thread(tmp_path, monkeypatch):
    path = tmp_path / "log.csv"
    log = LogFile(path)
    writers = []
    real_write = log._f.write
    monkeypatch.setattr(log._f, "write", lambda s: (writers.append(threading.current_thread()), real_write(s))[1])
    for i in range(1000):
        log.write(f"{i}\n")
        if i % 20 == 19:
            log.flush()
    log.close()
    assert path.read_text().split() == [str(i) for i in range(1000)]
    assert writers and threading.main_thread() not in writers      # the caller never wrote


def test_a_log_that_cannot_be_written_is_an_error_at_close():
    log = LogFile("/dev/full")              # every write fails with ENOSPC
    log.write("x" * 100_000)
    log.flush()
    with pytest.raises(OSError, match="could not be written"):
        log.close()


def test_binary_writes_arrive_in_order_and_a_failed_one_is_an_error_at_close(tmp_path):
    path = tmp_path / "log.bin"
    log = LogFile(path, binary=True)        # the MCAP writer's file (hil.streams.BackgroundFile)
    for i in range(1000):
        assert log.write(memoryview(i.to_bytes(2, "little"))) == 2
    log.close()
    data = path.read_bytes()
    assert [int.from_bytes(data[k:k + 2], "little") for k in range(0, len(data), 2)] == list(range(1000))
    full = LogFile("/dev/full", binary=True)
    full.write(b"x" * 100_000)
    with pytest.raises(OSError, match="could not be written"):
        full.close()


def test_row_columns_are_the_rows_transposed_built_when_read():
    rows = [[0.0, 1, "a", float("nan")], [0.001, 2, "", -0.0], [0.002, 3, "b", 1.5]]
    cols = RowColumns(["t_s", "cycle", "event", "x"], rows)
    assert list(cols) == ["t_s", "cycle", "event", "x"] and len(cols) == 4
    assert "x" in cols and "y" not in cols
    assert cols._built == {}                       # `in` and the names built nothing
    assert cols["cycle"] == [1, 2, 3] and cols["event"] == ["a", "", "b"]
    assert list(cols._built) == ["cycle", "event"]
    assert cols["cycle"] is cols["cycle"]          # built once
    rows.append([0.003, 4, "", 2.0])               # a row after the view is not the log's
    assert cols["t_s"] == [0.0, 0.001, 0.002]
    with pytest.raises(KeyError, match="'y'"):
        cols["y"]
    full = {c: list(v) for c, v in zip(["t_s", "cycle", "event", "x"], zip(*rows[:3]))}
    assert dict(cols).keys() == full.keys() and repr(dict(cols)) == repr(full)   # NaN, -0.0 as they were
    assert RowColumns(["t_s"], [])["t_s"] == []
