"""Step and chirp response analysis: pure functions of recorded signals (no I/O, no bus).

Signals are 1-D arrays sampled at times ``t_s`` (seconds, monotonic; not necessarily uniform:
a control loop jitters, so everything that needs a uniform grid resamples first). ``r`` is the
reference (the commanded q_d or tau_ff), ``y`` the measured response (q_a or the driver's tau).

Definitions used in reports (one place):

* rise time: 10 % -> 90 % of the way from the initial value y0 to the final value y_ss
  (linear interpolation between samples);
* overshoot: ``(peak - y_ss) / (y_ss - y0)`` in per cent, peak taken in the step's direction;
  0 when the response never passes y_ss;
* settling time: from the step until |y - y_ss| stays within ``band`` (2 %) of |y_ss - y0|;
* steady-state error: ``r_final - y_ss``; y_ss is the mean of the last 10 % of the record;
* tracking error: RMS and max of ``r - y`` (after the step, or over the whole chirp);
* -3 dB bandwidth: the lowest frequency at which the estimated transfer function's magnitude
  falls below 1/sqrt(2) of its low-frequency gain (interpolated on a log-frequency axis).
  From a chirp: H1 estimate ``H = P_ry / P_rr`` (``scipy.signal.csd`` / ``welch``), with the
  coherence. From a step: ``H = FFT(dy/dt) / FFT(dr/dt)`` (the step's derivative is an
  impulse), valid when the response has settled before the record ends.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

SQRT_HALF = 1.0 / math.sqrt(2.0)


@dataclass(frozen=True)
class StepMetrics:
    step: float                   # commanded step size (r after - r before)
    y0: float                     # response before the step
    y_ss: float                   # steady-state response (mean of the last 10 %)
    rise_time_s: float | None     # 10-90 %; None: never reached 90 %
    overshoot_pct: float
    settling_time_s: float | None  # 2 % band; None: never settled
    steady_state_error: float
    tracking_rms: float
    tracking_max: float

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class FrequencyResponse:
    f_Hz: np.ndarray
    H: np.ndarray                 # complex transfer function estimate r -> y
    coherence: np.ndarray         # 0..1 (ones when not estimated)

    @property
    def magnitude_dB(self) -> np.ndarray:
        return 20.0 * np.log10(np.maximum(np.abs(self.H), 1e-300))

    @property
    def phase_deg(self) -> np.ndarray:
        return np.degrees(np.unwrap(np.angle(self.H)))


def uniform(t_s, *signals, fs_Hz: float | None = None):
    """Resample signals onto a uniform grid (median sample period unless ``fs_Hz``)."""
    t = np.asarray(t_s, dtype=float)
    if t.ndim != 1 or t.size < 4:
        raise ValueError("need at least 4 samples")
    if np.any(np.diff(t) <= 0):
        raise ValueError("sample times must increase strictly")
    if fs_Hz is None:
        fs_Hz = 1.0 / float(np.median(np.diff(t)))
    n = int(math.floor((t[-1] - t[0]) * fs_Hz)) + 1
    tu = t[0] + np.arange(n) / fs_Hz
    out = [np.interp(tu, t, np.asarray(s, dtype=float)) for s in signals]
    return (tu, fs_Hz, *out)


def _crossing(t: np.ndarray, y: np.ndarray, level: float, i0: int) -> float | None:
    """First time from index i0 at which y reaches ``level`` (y rising), interpolated."""
    idx = np.nonzero(y[i0:] >= level)[0]
    if idx.size == 0:
        return None
    i = i0 + int(idx[0])
    if i == i0:
        return float(t[i])
    y1, y2 = y[i - 1], y[i]
    frac = 0.0 if y2 == y1 else (level - y1) / (y2 - y1)
    return float(t[i - 1] + frac * (t[i] - t[i - 1]))


def step_metrics(t_s, r, y, t_step_s: float, band: float = 0.02) -> StepMetrics:
    """Metrics of a step response (see the module docstring for the definitions)."""
    t = np.asarray(t_s, dtype=float)
    r = np.asarray(r, dtype=float)
    y = np.asarray(y, dtype=float)
    if not (t.shape == r.shape == y.shape) or t.size < 8:
        raise ValueError("t, r and y must be 1-D arrays of the same length (>= 8 samples)")
    i_step = int(np.searchsorted(t, t_step_s))
    if i_step >= t.size - 4:
        raise ValueError("the step comes too late in the record")
    before = slice(0, i_step) if i_step > 0 else slice(0, 1)
    y0 = float(np.mean(y[before]))
    r0 = float(np.mean(r[before]))
    n_tail = max(3, (t.size - i_step) // 10)
    y_ss = float(np.mean(y[-n_tail:]))
    r_final = float(r[-1])
    step = r_final - r0
    span = y_ss - y0
    sign = 1.0 if span >= 0 else -1.0
    yn = sign * (y - y0)                          # rising, from 0 to |span|
    amp = abs(span)
    rise = None
    if amp > 0:
        t10 = _crossing(t, yn, 0.1 * amp, i_step)
        t90 = _crossing(t, yn, 0.9 * amp, i_step)
        if t10 is not None and t90 is not None:
            rise = t90 - t10
    peak = float(np.max(yn[i_step:])) if amp > 0 else 0.0
    overshoot = max(0.0, (peak - amp) / amp * 100.0) if amp > 0 else 0.0
    settling = None
    if amp > 0:
        outside = np.nonzero(np.abs(y[i_step:] - y_ss) > band * amp)[0]
        if outside.size == 0:
            settling = 0.0
        elif outside[-1] < t.size - i_step - 1:
            settling = float(t[i_step + outside[-1] + 1] - t_step_s)
    e = r[i_step:] - y[i_step:]
    return StepMetrics(step=step, y0=y0, y_ss=y_ss, rise_time_s=rise, overshoot_pct=overshoot,
                       settling_time_s=settling, steady_state_error=r_final - y_ss,
                       tracking_rms=float(np.sqrt(np.mean(e * e))),
                       tracking_max=float(np.max(np.abs(e))))


def tracking_error(r, y) -> tuple[float, float]:
    """(RMS, max |r - y|)."""
    e = np.asarray(r, dtype=float) - np.asarray(y, dtype=float)
    return float(np.sqrt(np.mean(e * e))), float(np.max(np.abs(e)))


def chirp_response(t_s, r, y, f0_Hz: float, f1_Hz: float,
                   nperseg: int | None = None) -> FrequencyResponse:
    """H1 transfer-function estimate r -> y from a chirp (Welch averaged), in [f0, f1]."""
    from scipy import signal

    tu, fs, ru, yu = uniform(t_s, r, y)
    ru = ru - np.mean(ru)
    yu = yu - np.mean(yu)
    n = tu.size
    window = "hann"
    if nperseg is None:
        # Segments (50 % overlap) that tile the whole record (a chirp's high frequencies are
        # at its end: Welch must not drop the tail), each long enough to resolve f0 / 2.
        seg_min = int(math.ceil(2.0 * fs / max(f0_Hz, 1e-6)))
        k = max(1, int(2 * n // max(seg_min, 1)) - 1)
        nperseg = int(2 * n // (k + 1))
        if k == 1:
            window = "boxcar"  # one segment: the chirp tapers itself, weight it evenly
    nperseg = max(16, min(nperseg, n))
    kw = dict(fs=fs, nperseg=nperseg, window=window)
    f, p_rr = signal.welch(ru, **kw)
    _, p_ry = signal.csd(ru, yu, **kw)
    _, coh = signal.coherence(ru, yu, **kw)
    keep = (f >= f0_Hz) & (f <= f1_Hz) & (p_rr > 1e-12 * np.max(p_rr))
    if np.count_nonzero(keep) < 3:
        raise ValueError(f"too few frequency points in [{f0_Hz}, {f1_Hz}] Hz: record longer "
                         "or sample faster")
    return FrequencyResponse(f[keep], p_ry[keep] / p_rr[keep], coh[keep])


def step_response_spectrum(t_s, r, y, f_max_Hz: float | None = None) -> FrequencyResponse:
    """Transfer-function estimate from one step: FFT(dy/dt) / FFT(dr/dt)."""
    tu, fs, ru, yu = uniform(t_s, r, y)
    dr = np.diff(ru)
    dy = np.diff(yu)
    n = dr.size
    nfft = 1 << int(math.ceil(math.log2(max(n, 16)))) + 1  # zero-padded: smoother curve
    R = np.fft.rfft(dr, nfft)
    Y = np.fft.rfft(dy, nfft)
    f = np.fft.rfftfreq(nfft, 1.0 / fs)
    f_hi = fs / 4.0 if f_max_Hz is None else min(f_max_Hz, fs / 2.0)
    keep = (f > 0) & (f <= f_hi) & (np.abs(R) > 1e-9 * np.max(np.abs(R)))
    if np.count_nonzero(keep) < 3:
        raise ValueError("the reference has no step in it")
    return FrequencyResponse(f[keep], Y[keep] / R[keep], np.ones(np.count_nonzero(keep)))


def bandwidth_3db(fr: FrequencyResponse, min_coherence: float = 0.0,
                  n_ref: int = 3) -> float | None:
    """The -3 dB frequency (Hz) of a frequency response; None: it never drops 3 dB in range.

    The reference is the mean magnitude of the ``n_ref`` lowest usable frequencies (points with
    coherence below ``min_coherence`` are skipped)."""
    ok = fr.coherence >= min_coherence
    f = fr.f_Hz[ok]
    mag = np.abs(fr.H[ok])
    if f.size < n_ref + 1:
        return None
    ref = float(np.mean(mag[:n_ref]))
    if not ref > 0:
        return None
    below = np.nonzero(mag[n_ref:] < ref * SQRT_HALF)[0]
    if below.size == 0:
        return None
    i = n_ref + int(below[0])
    # interpolate in dB over log f between i-1 and i
    db1, db2 = 20 * math.log10(mag[i - 1] / ref), 20 * math.log10(max(mag[i], 1e-300) / ref)
    target = 20 * math.log10(SQRT_HALF)
    frac = 0.0 if db1 == db2 else (target - db1) / (db2 - db1)
    frac = min(max(frac, 0.0), 1.0)
    lf = math.log(f[i - 1]) + frac * (math.log(f[i]) - math.log(f[i - 1]))
    return float(math.exp(lf))


def log_chirp(t_s, f0_Hz: float, f1_Hz: float, duration_s: float):
    """Phase (rad) and instantaneous frequency (Hz) of a logarithmic sweep f0 -> f1."""
    t = np.asarray(t_s, dtype=float)
    if not (0 < f0_Hz < f1_Hz and duration_s > 0):
        raise ValueError("a chirp needs 0 < f0 < f1 and a positive duration")
    k = (f1_Hz / f0_Hz) ** (1.0 / duration_s)
    lk = math.log(k)
    phase = 2.0 * math.pi * f0_Hz * (k ** t - 1.0) / lk
    return phase, f0_Hz * k ** t


def taper(t_s, duration_s: float, ramp_s: float):
    """0 -> 1 -> 0 amplitude envelope with raised-cosine ramps of ``ramp_s`` at both ends."""
    t = np.asarray(t_s, dtype=float)
    w = np.ones_like(t)
    if ramp_s > 0:
        a = t < ramp_s
        w[a] = 0.5 - 0.5 * np.cos(np.pi * t[a] / ramp_s)
        b = t > duration_s - ramp_s
        w[b] = 0.5 - 0.5 * np.cos(np.pi * np.clip(duration_s - t[b], 0, None) / ramp_s)
    return w
