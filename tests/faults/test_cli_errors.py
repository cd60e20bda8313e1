"""`hil` given a bus that does not exist, an interface python-can does not know, or a config that
does not load: one line on stderr, a non-zero exit status, no traceback. Most run `hil.cli.main`
in-process (an exception escaping it is exactly the traceback a user would see); two go through
the installed `hil` entry point in a subprocess. A channel that is down needs a kernel bus:
tests/vcan/test_faults_vcan.py."""

from __future__ import annotations

import subprocess
import sys

import pytest

from hil.cli import main

BAD_TOML = "this is = not [valid toml\n"


@pytest.fixture
def bad_configs(tmp_path):
    (tmp_path / "invalid.toml").write_text(BAD_TOML)
    (tmp_path / "unknown_key.toml").write_text('[robot]\nurdf = "x.urdf"\nactuators = "a.toml"\nspeed = 3\n')
    return {"invalid": tmp_path / "invalid.toml", "unknown key": tmp_path / "unknown_key.toml",
            "missing": tmp_path / "nope.toml"}


def one_line_failure(capsys, argv, *expect):
    rc = main(argv)
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc != 0, (argv, out, err)
    assert len(lines) == 1, (argv, err)
    assert "Traceback" not in err
    assert lines[0].startswith(f"hil {argv[0]}: "), lines[0]
    for e in expect:
        assert e in lines[0], (e, lines[0])
    return lines[0]


@pytest.mark.parametrize("argv,expect", [
    (["hop", "-i", "socketcan", "-c", "nosuchcan0", "--yes"], ("nosuchcan0", "cannot open")),
    (["hop", "-i", "nosuchinterface", "--yes"], ("nosuchinterface",)),
    (["status", "-i", "nosuchinterface"], ("nosuchinterface",)),
    (["status", "-i", "socketcan", "-c", "nosuchcan0"], ("nosuchcan0",)),
    (["scan", "-i", "socketcan", "-c", "nosuchcan0"], ("nosuchcan0",)),
    (["monitor", "-i", "socketcan", "-c", "nosuchcan0", "--duration", "0.1"], ("nosuchcan0",)),
    (["emulate", "-i", "socketcan", "-c", "nosuchcan0", "--duration", "0.1"], ()),
    (["emulate", "-i", "nosuchinterface", "--duration", "0.1"], ("nosuchinterface",)),
    (["hop", "-i", "virtual", "--yes", "--reply-timeout", "-1"], ("--reply-timeout",)),
    (["faults", "--case", "nosuchcase"], ("nosuchcase",)),
])
def test_a_bus_that_does_not_exist(capsys, argv, expect):
    one_line_failure(capsys, argv, *expect)


@pytest.mark.parametrize("command", [["hop", "-i", "virtual", "--yes"], ["demo"], ["plan"], ["emulate"],
                                     ["status", "-i", "virtual"], ["faults"]])
@pytest.mark.parametrize("kind", ["invalid", "unknown key", "missing"])
def test_a_config_that_does_not_load(capsys, bad_configs, command, kind):
    path = bad_configs[kind]
    line = one_line_failure(capsys, command + ["--config", str(path)], path.name)
    assert {"invalid": "invalid TOML", "unknown key": "unknown key", "missing": "file not found"}[kind] in line


def test_demo_on_a_bus_that_does_not_exist(capsys):
    one_line_failure(capsys, ["demo", "-i", "socketcan", "-c", "nosuchcan0"], "nosuchcan0")


def test_the_entry_point_itself(tmp_path):
    """The same through the installed `hil` script: what a user runs."""
    (tmp_path / "bad.toml").write_text(BAD_TOML)
    for argv in (["hop", "-i", "socketcan", "-c", "nosuchcan0", "--yes"],
                 ["hop", "--yes", "--config", str(tmp_path / "bad.toml")]):
        p = subprocess.run([sys.executable, "-m", "hil.cli", *argv], capture_output=True, text=True, timeout=120)
        lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
        assert p.returncode != 0 and len(lines) == 1 and "Traceback" not in p.stderr, (argv, p.stderr)
        assert p.stdout == "", p.stdout     # no summary of a run that never started
