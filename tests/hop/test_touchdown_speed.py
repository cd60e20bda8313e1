"""Touchdown from the foot's speed (hop.touchdown_foot_speed_m_s, hil.hop): the same hop with it
off and on, offline against the emulated leg as built (hil.sweep.run.simulate: the real loop,
the emulator through the codec, lockstep), judged by the emulator's truth: on, the landing
phase starts sooner after the truth's contact, never before it (the leg's swing in the air does
not count), and the hop still lands and stands. bench/bench_touchdown.py measures it over 40
plants."""

import pytest

from hil.config import ConfigError, load_config, with_values
from hil.evaluate import evaluate_run
from hil.sweep.run import run_config, simulate
from hil.telemetry import data_rows
from sim_backend.inprocess import InProcess


def switch_after_contact_s(speed: float) -> tuple[float, object]:
    """(the landing phase's first tick less the truth's touchdown (hil.evaluate's hop), on the
    truth's clock; the run's evaluation)."""
    cfg = run_config(load_config(), {"hop.touchdown_foot_speed_m_s": speed}, seed=1, emulator=InProcess)
    res, log, truth = simulate(cfg, hops=1, emulator=InProcess)
    assert res.error is None, res.error
    ev = evaluate_run(log, truth, cfg.joint_names)
    rows = data_rows(log)
    phase = [log["phase"][i] for i in rows]
    t_sw = float(log["t_s"][rows[phase.index("landing")]]) + ev.clock_offset_s
    return t_sw - ev.hops[0].touchdown_t, ev


@pytest.fixture(scope="module")
def runs():
    return {speed: switch_after_contact_s(speed) for speed in (0.0, 0.3)}


def test_the_foot_speed_sees_touchdown_sooner_and_never_in_the_air(runs):
    off, on = runs[0.0][0], runs[0.3][0]
    assert 0.0 <= on, f"the landing began {-on * 1e3:.1f} ms before the foot touched the ground"
    assert on <= off - 0.002, (off, on)


def test_the_hop_lands_and_stands_either_way(runs):
    for speed, (_, ev) in runs.items():
        (hop,) = ev.hops
        assert hop.landing_peak_grf is not None and not hop.bounced, speed
        assert abs(ev.stand_z_m - 0.68) < 0.02, (speed, ev.stand_z_m)


def test_a_negative_speed_is_refused_by_name():
    with pytest.raises(ConfigError, match=r"hop\.touchdown_foot_speed_m_s"):
        with_values(load_config(), {"hop.touchdown_foot_speed_m_s": -0.1})
