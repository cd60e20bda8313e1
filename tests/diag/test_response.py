"""hil.diag.response on synthetic signals with known answers (first- and second-order systems)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from hil.diag import response as rs


def second_order(wn, zeta):
    return signal.lti([wn * wn], [1.0, 2 * zeta * wn, wn * wn])


def bw_second_order(wn, zeta):
    """Closed-form -3 dB bandwidth (Hz) of wn^2 / (s^2 + 2 zeta wn s + wn^2)."""
    z2 = zeta * zeta
    return wn * math.sqrt(1 - 2 * z2 + math.sqrt(4 * z2 * z2 - 4 * z2 + 2)) / (2 * math.pi)


def step_record(sys, t_step=0.2, T=2.0, fs=1000.0, size=0.5, y0=1.0, jitter=0.0, seed=0):
    rng = np.random.default_rng(seed)
    tu = np.arange(0.0, T, 1.0 / (4 * fs))
    _, yr, _ = signal.lsim(sys, np.where(tu >= t_step, size, 0.0), tu)
    t = np.arange(0.0, T - 1.0 / fs, 1.0 / fs)
    if jitter:  # a control loop's sample times
        t = t + rng.uniform(-jitter, jitter, t.size) / fs
        t[0] = 0.0
    r = np.where(t >= t_step, y0 + size, y0)
    return t, r, np.interp(t, tu, yr) + y0


def test_first_order_rise_time_and_bandwidth():
    tau = 0.02
    t, r, y = step_record(signal.lti([1.0], [tau, 1.0]))
    m = rs.step_metrics(t, r, y, 0.2)
    assert m.rise_time_s == pytest.approx(tau * math.log(9), rel=0.02)
    assert m.overshoot_pct == pytest.approx(0.0, abs=0.05)
    assert m.y_ss == pytest.approx(1.5, abs=1e-3)
    assert m.steady_state_error == pytest.approx(0.0, abs=1e-3)
    assert m.settling_time_s == pytest.approx(tau * math.log(50), rel=0.05)
    bw = rs.bandwidth_3db(rs.step_response_spectrum(t, r, y))
    assert bw == pytest.approx(1 / (2 * math.pi * tau), rel=0.05)


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7])
def test_second_order_overshoot_and_bandwidth_from_step(zeta):
    wn = 2 * math.pi * 8.0
    t, r, y = step_record(second_order(wn, zeta), T=3.0)
    m = rs.step_metrics(t, r, y, 0.2)
    expected = 100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta * zeta))
    assert m.overshoot_pct == pytest.approx(expected, rel=0.03, abs=0.1)
    bw = rs.bandwidth_3db(rs.step_response_spectrum(t, r, y))
    assert bw == pytest.approx(bw_second_order(wn, zeta), rel=0.05)


def test_negative_step_and_jittered_samples():
    t, r, y = step_record(second_order(2 * math.pi * 5, 0.5), size=-0.3, jitter=0.3)
    m = rs.step_metrics(t, r, y, 0.2)
    assert m.step == pytest.approx(-0.3)
    assert m.overshoot_pct == pytest.approx(16.3, rel=0.05)
    assert m.rise_time_s is not None and m.rise_time_s > 0


def test_response_that_never_rises():
    t = np.linspace(0, 1, 200)
    r = np.where(t > 0.2, 1.0, 0.0)
    y = np.zeros_like(t)
    m = rs.step_metrics(t, r, y, 0.2)
    assert m.rise_time_s is None and m.overshoot_pct == 0.0
    assert m.steady_state_error == pytest.approx(1.0)
    assert m.tracking_max == pytest.approx(1.0)


@pytest.mark.parametrize("zeta,f_n", [(0.7, 6.0), (0.3, 10.0), (1.0, 4.0)])
def test_chirp_bandwidth_matches_closed_form(zeta, f_n):
    wn = 2 * math.pi * f_n
    fs, T, f0, f1 = 1000.0, 20.0, 0.5, 60.0
    t = np.arange(0.0, T, 1.0 / fs)
    phase, _ = rs.log_chirp(t, f0, f1, T)
    r = 0.1 * rs.taper(t, T, 0.5) * np.sin(phase)
    _, y, _ = signal.lsim(second_order(wn, zeta), r, t)
    y = y + np.random.default_rng(1).normal(0, 1e-4, y.size)
    fr = rs.chirp_response(t, r, y, f0, f1)
    assert np.median(fr.coherence) > 0.9
    bw = rs.bandwidth_3db(fr, min_coherence=0.5)
    assert bw == pytest.approx(bw_second_order(wn, zeta), rel=0.06)
    # phase at the natural frequency is -90 degrees
    i = int(np.argmin(np.abs(fr.f_Hz - f_n)))
    assert fr.phase_deg[i] == pytest.approx(-90, abs=8)


def test_bandwidth_beyond_the_range_is_none():
    f = np.linspace(1, 10, 50)
    fr = rs.FrequencyResponse(f, np.ones_like(f, dtype=complex), np.ones_like(f))
    assert rs.bandwidth_3db(fr) is None


def test_tracking_error_and_taper():
    assert rs.tracking_error([1, 1, 1], [1, 0, 1]) == pytest.approx((math.sqrt(1 / 3), 1.0))
    t = np.linspace(0, 2, 201)
    w = rs.taper(t, 2.0, 0.5)
    assert w[0] == pytest.approx(0) and w[-1] == pytest.approx(0) and w[100] == 1.0


def test_bad_input():
    with pytest.raises(ValueError):
        rs.step_metrics([0, 1], [0, 1], [0, 1], 0.5)
    with pytest.raises(ValueError):
        rs.log_chirp([0.0], 10.0, 1.0, 1.0)
    with pytest.raises(ValueError):
        rs.uniform([0, 1, 1, 2], [0, 0, 0, 0])


@pytest.mark.parametrize("T,fs", [(10.0, 500.0), (7.3, 400.0), (3.0, 500.0)])
def test_chirp_estimate_uses_the_whole_record(T, fs):
    """The sweep's highest frequencies are at its end: they must be estimated too."""
    wn, zeta, f0, f1 = 2 * math.pi * 6.0, 0.7, 0.5, 30.0
    t = np.arange(0.0, T, 1.0 / fs)
    phase, _ = rs.log_chirp(t, f0, f1, T)
    r = 0.05 * rs.taper(t, T, 0.3) * np.sin(phase)
    _, y, _ = signal.lsim(second_order(wn, zeta), r, t)
    fr = rs.chirp_response(t, r, y, f0, f1)
    w = 2 * math.pi * fr.f_Hz
    exact = wn * wn / (wn * wn - w * w + 2j * zeta * wn * w)
    band = (fr.f_Hz > 2.0) & (fr.f_Hz < 25.0)
    err_dB = 20 * np.log10(np.abs(fr.H[band]) / np.abs(exact[band]))
    assert np.max(np.abs(err_dB)) < 1.5
    assert rs.bandwidth_3db(fr) == pytest.approx(bw_second_order(wn, zeta), rel=0.06)
