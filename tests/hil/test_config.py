"""Config loading: every bad file is a one-line error naming the file and the key."""

import re
import shutil
from pathlib import Path

import pytest

from hil.config import DEFAULT_CONFIG, ConfigError, load_config

CONFIG_DIR = DEFAULT_CONFIG.parent


@pytest.fixture
def cfg_dir(tmp_path):
    for name in ("leg.toml", "leg.urdf", "actuators.toml"):
        shutil.copy(CONFIG_DIR / name, tmp_path / name)
    return tmp_path


def edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, old
    path.write_text(text.replace(old, new, 1))


def expect_error(path: Path, *patterns: str, file: str | None = None) -> str:
    with pytest.raises(ConfigError) as e:
        load_config(path)
    msg = str(e.value)
    assert "\n" not in msg and (file or path.name) in msg
    for p in patterns:
        assert re.search(p, msg), f"{p!r} not in {msg!r}"
    return msg


def test_default_config_loads():
    cfg = load_config()
    assert cfg.joint_names == ("hip_pitch", "knee")
    assert cfg.hop.h0_m == 0.68 and cfg.hop.h2_m == 0.9
    assert cfg.actuator(cfg.joints[1]).t_max_Nm == 150.0


def test_missing_file(tmp_path):
    expect_error(tmp_path / "nope.toml", "file not found")


def test_unknown_key(cfg_dir):
    edit(cfg_dir / "leg.toml", "h0_m = 0.68", "h0_m = 0.68\nh0_metres = 0.7")
    expect_error(cfg_dir / "leg.toml", r"hop\.h0_metres", "unknown key")


def test_wrong_type(cfg_dir):
    edit(cfg_dir / "leg.toml", "h1_m = 0.46", 'h1_m = "low"')
    expect_error(cfg_dir / "leg.toml", r"hop\.h1_m", "number|float", "'low'")


def test_reply_loss_limit_is_a_share(cfg_dir):
    assert load_config().control.max_reply_loss_fraction == 0.10     # hil.run.MAX_LOSS_FRACTION's source
    edit(cfg_dir / "leg.toml", "max_reply_loss_fraction = 0.10", "max_reply_loss_fraction = 0.8")
    expect_error(cfg_dir / "leg.toml", r"control\.max_reply_loss_fraction", r"0\.5")


def test_overspeed_tolerance_below_one_is_refused(cfg_dir):
    assert load_config().control.overspeed_tolerance == 1.2
    edit(cfg_dir / "leg.toml", "overspeed_tolerance = 1.2", "overspeed_tolerance = 0.9")
    expect_error(cfg_dir / "leg.toml", r"control", r"overspeed_tolerance \(0\.9\) must be 0 \(off\) or >= 1")


def test_h1_not_below_h0(cfg_dir):
    edit(cfg_dir / "leg.toml", "h1_m = 0.46", "h1_m = 0.70")
    expect_error(cfg_dir / "leg.toml", r"hop", r"h1_m \(0\.7\) must be below h0_m")


def test_h2_beyond_reach(cfg_dir):
    edit(cfg_dir / "leg.toml", "h2_m = 0.90", "h2_m = 1.05")
    expect_error(cfg_dir / "leg.toml", r"hop\.h2_m", "beyond the leg's reach")


def test_range_min_not_below_max(cfg_dir):
    edit(cfg_dir / "actuators.toml", "t_min_Nm = -150.0", "t_min_Nm = 150.0")
    expect_error(cfg_dir / "leg.toml", r'\["hil-ref-150/v1"\]: t_min_Nm \(150\.0\) must be less than t_max_Nm',
                 file="actuators.toml")


def test_soft_limits_inverted(cfg_dir):
    edit(cfg_dir / "leg.toml", "q_min_rad = 0.15", "q_min_rad = 2.7")
    expect_error(cfg_dir / "leg.toml", r"joints\[1\]", "q_min_rad")


def test_unknown_actuator_and_duplicate_id(cfg_dir):
    edit(cfg_dir / "leg.toml", 'actuator = "hil-ref-150/v1"', 'actuator = "ak99-1/v9"')
    expect_error(cfg_dir / "leg.toml", r"joints\[0\]\.actuator", "ak99-1/v9", "ak80-9/v1")
    shutil.copy(CONFIG_DIR / "leg.toml", cfg_dir / "leg.toml")
    edit(cfg_dir / "leg.toml", "motor_id = 2", "motor_id = 1")
    expect_error(cfg_dir / "leg.toml", r"joints\[1\]\.motor_id", "already used")


def test_missing_urdf_and_bad_toml(cfg_dir):
    (cfg_dir / "leg.urdf").unlink()
    expect_error(cfg_dir / "leg.toml", r"robot\.urdf", "file not found")
    (cfg_dir / "leg.toml").write_text("[hop\nh0_m = 1")
    expect_error(cfg_dir / "leg.toml", "invalid TOML")


def test_joint_not_in_urdf(cfg_dir):
    edit(cfg_dir / "leg.toml", 'name = "knee"', 'name = "elbow"')
    expect_error(cfg_dir / "leg.toml", r"joints\[1\]\.name", "elbow")


def test_gain_count_must_match_joints(cfg_dir):
    edit(cfg_dir / "leg.toml", "k_pq_Nm_per_rad = [80.0, 80.0]", "k_pq_Nm_per_rad = [80.0]")
    expect_error(cfg_dir / "leg.toml", r"joint_control\.k_pq_Nm_per_rad", "expected 2 values")


def test_torque_limit_beyond_actuator(cfg_dir):
    edit(cfg_dir / "leg.toml", "tau_max_Nm = 850.0", "tau_max_Nm = 2000.0")
    expect_error(cfg_dir / "leg.toml", r"joints\[0\]\.tau_max_Nm", "exceeds")


def test_the_cli_prints_one_line_and_fails(cfg_dir, capsys):
    from hil.cli import main

    edit(cfg_dir / "leg.toml", "h1_m = 0.46", "h1_m = 0.70")
    assert main(["plan", "--config", str(cfg_dir / "leg.toml")]) != 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "h1_m" in err and "Traceback" not in err


def test_the_configs_are_the_trees_else_the_copy_a_wheel_installs(tmp_path):
    """A source tree's config/ (the editable install, a checkout); in a wheel installed without
    the tree, hil/_config (CMakeLists.txt installs config/ there): `hil demo` runs from either."""
    from hil.config import config_dir

    pkg = tmp_path / "site-packages" / "hil"
    pkg.mkdir(parents=True)
    assert config_dir(pkg) == pkg / "_config"
    (tmp_path / "site-packages" / "config").mkdir()
    (tmp_path / "site-packages" / "config" / "leg.toml").write_text("")
    assert config_dir(pkg) == tmp_path / "site-packages" / "config"
