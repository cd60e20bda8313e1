"""The sweep spec: checked whole before any run (one-line errors naming the key), every run
decided up front from the seed. No run here: these take no emulator time."""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.cli import main
from hil.config import ConfigError
from hil.sweep.engine import Job, work
from hil.sweep.spec import load_spec, resolve
from sim_backend.config import emulator_config
from sim_backend.inprocess import InProcess

LEG = Path(__file__).resolve().parents[2] / "config" / "leg.toml"
SPECS = Path(__file__).resolve().parents[2] / "config" / "sweeps"


def write(tmp_path: Path, body: str, head: str | None = None) -> Path:
    head = head if head is not None else f'[sweep]\nconfig = "{LEG.as_posix()}"\nhops = 1\nseed = 1\n'
    p = tmp_path / "spec.toml"
    p.write_text(head + body)
    return p


@pytest.mark.parametrize("body, words", [
    ('[sweep.grid]\n"hop.v1_m_z" = [1.9]\n', ["sweep.grid.hop.v1_m_z", "unknown key"]),
    ('[sweep.grid]\n"hopp.v1_m_s" = [1.9]\n', ["sweep.grid.hopp.v1_m_s", "unknown table"]),
    ('[sweep.grid]\n"hop.v1_m_s" = [1.9, -2.0]\n', ["sweep.grid.hop.v1_m_s = -2.0", "greater than 0"]),
    ('[sweep.grid]\n"hop.v1_m_s" = []\n', ["sweep.grid.hop.v1_m_s", "non-empty list"]),
    ('runs = 3\n[sweep.random]\n"emulator.plant.links.body.mass_scale" = [1.1, 0.9]\n',
     ["sweep.random.emulator.plant.links.body.mass_scale", "low 1.1 must not exceed high 0.9"]),
    ('runs = 3\n[sweep.random]\n"emulator.plant.links.body.mass_scale" = [0.9]\n', ["[low, high]"]),
    ('[sweep.random]\n"emulator.plant.links.body.mass_scale" = [0.9, 1.1]\n', ["sweep.runs", "missing"]),
    ('runs = 0\n', ["sweep.runs", "integer >= 1"]),
    ('engine = "ray"\n', ["sweep.engine", "unknown key"]),
    ('[sweep.success]\nliftoff_speed_tolerance = -1\n', ["sweep.success.liftoff_speed_tolerance", "positive"]),
    ('[sweep.success]\nbounce = true\n', ["sweep.success.bounce", "unknown key"]),
    ('[sweep.grid]\n"impedance.K_p_N_per_m[2]" = [1000.0]\n', ["index 2 out of range"]),
    ('[sweep.grid]\n"hop.v1_m_s[0]" = [1.0]\n', ["not an array"]),
])
def test_a_bad_spec_is_one_line_naming_the_key(tmp_path, body, words):
    spec = write(tmp_path, body)
    with pytest.raises(ConfigError) as e:
        load_spec(spec, InProcess)
    msg = str(e.value)
    assert "\n" not in msg and str(spec) in msg
    for w in words:
        assert w in msg


def test_missing_config_and_missing_spec(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    spec = write(tmp_path, "", head='[sweep]\nconfig = "nowhere/leg.toml"\nseed = 1\n')
    with pytest.raises(ConfigError, match="sweep.config: file not found: nowhere/leg.toml"):
        load_spec(spec, InProcess)
    with pytest.raises(ConfigError, match="spec file not found"):
        load_spec(tmp_path / "absent.toml", InProcess)


def test_cli_spec_error_is_one_line_exit_2_and_starts_no_run(tmp_path, capsys):
    spec = write(tmp_path, '[sweep.grid]\n"hop.v1_m_s" = [2.0]\n"impedance.K_p_N_per_m" = [[2000.0, 1.5e4, 3.0]]\n')
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("hil sweep: ") and "sweep.grid.impedance.K_p_N_per_m" in err[0]
    assert not out.exists()      # nothing written: no run started


def test_config_is_found_beside_the_spec_then_in_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(LEG.parents[1])
    sub = tmp_path / "elsewhere"
    sub.mkdir()
    spec = write(sub, "", head='[sweep]\nconfig = "config/leg.toml"\nseed = 1\n')   # cwd-relative
    assert load_spec(spec, InProcess).config_path.resolve() == LEG
    spec = SPECS / "gains.toml"     # ../leg.toml: beside the spec
    assert load_spec(spec, InProcess).config_path.resolve() == LEG


def test_runs_are_decided_up_front_grid_times_draws(tmp_path):
    spec = load_spec(write(tmp_path, 'runs = 3\n[sweep.grid]\n"hop.v1_m_s" = [1.9, 2.0]\n"impedance.K_d_N_s_per_m[1]" = [800, 1000]\n'
                                     '[sweep.random]\n"emulator.plant.links.body.mass_scale" = [0.9, 1.1]\n'), InProcess)
    tasks = spec.tasks()
    assert len(tasks) == 2 * 2 * 3 and [t.run for t in tasks] == list(range(12))
    assert spec.keys == ["hop.v1_m_s", "impedance.K_d_N_s_per_m[1]", "emulator.plant.links.body.mass_scale"]
    # draw k is the same plant and noise seed at every grid point; the draws differ
    for k in range(3):
        same = [t for t in tasks if t.draw == k]
        assert len({t.seed for t in same}) == 1
        assert len({t.values["emulator.plant.links.body.mass_scale"] for t in same}) == 1
    assert len({t.seed for t in tasks}) == 3
    assert all(0.9 <= t.values["emulator.plant.links.body.mass_scale"] <= 1.1 for t in tasks)
    # the last grid key varies fastest; a second load gives the same runs; another seed others
    assert [(t.values["hop.v1_m_s"], t.values["impedance.K_d_N_s_per_m[1]"]) for t in tasks[::3]] == \
        [(1.9, 800), (1.9, 1000), (2.0, 800), (2.0, 1000)]
    assert load_spec(spec.path, InProcess).tasks() == tasks
    other = load_spec(write(tmp_path, 'runs = 3\n[sweep.random]\n"emulator.plant.links.body.mass_scale" = [0.9, 1.1]\n',
                            head=f'[sweep]\nconfig = "{LEG.as_posix()}"\nseed = 2\n'), InProcess)
    assert {t.seed for t in other.tasks()}.isdisjoint({t.seed for t in tasks})


def test_an_element_key_sets_one_element_of_the_array(tmp_path):
    spec = load_spec(write(tmp_path, '[sweep.grid]\n"impedance.K_p_N_per_m[1]" = [12000]\n'), InProcess)
    assert resolve(spec.base, {"impedance.K_p_N_per_m[1]": 12000, "impedance.K_d_N_s_per_m[0]": 150.0}, InProcess) == \
        {"impedance.K_p_N_per_m": [spec.base.impedance.K_p_N_per_m[0], 12000],
         "impedance.K_d_N_s_per_m": [150.0, spec.base.impedance.K_d_N_s_per_m[1]]}


def test_randomize_takes_the_configs_ranges_and_the_spec_has_the_last_word(tmp_path):
    spec = load_spec(write(tmp_path, 'runs = 2\nrandomize = true\n[sweep.random]\n'
                                     '"emulator.plant.links.body.mass_scale" = [1.0, 1.0]\n'), InProcess)
    assert len(spec.random) == len(emulator_config(spec.base).randomize)
    assert spec.random["emulator.plant.ground_stiffness_N_per_m"] == \
        tuple(emulator_config(spec.base).randomize["ground_stiffness_N_per_m"])
    assert spec.random["emulator.torque_noise_Nm"] == tuple(emulator_config(spec.base).randomize["emulator.torque_noise_Nm"])
    assert {t.values["emulator.plant.links.body.mass_scale"] for t in spec.tasks()} == {1.0}


def test_the_repos_specs_load(tmp_path):
    sizes = {p.stem: len(load_spec(p, InProcess).tasks()) for p in sorted(SPECS.glob("*.toml"))}
    assert sizes == {"ensemble": 200, "gains": 9, "touchdown": 80, "wide_mass": 12}


def test_values_invalid_only_together_are_a_config_row_not_a_crash(tmp_path):
    # each is valid alone on the base (the spec check passes); together h1 is above h0
    spec = load_spec(write(tmp_path, '[sweep.grid]\n"hop.h0_m" = [0.60]\n"hop.h1_m" = [0.62]\n'), InProcess)
    t = spec.tasks()[0]
    row = work(Job(run=t.run, seed=t.seed, values=t.values, config_path=str(spec.config_path), hops=1,
                   mode="compliant", success={}, emulator=InProcess))
    assert row["run"] == 0 and row["ok"] is False
    assert row["reason"].startswith("config: ") and "h1_m" in row["reason"]
