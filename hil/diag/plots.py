"""Figures of the response tests (matplotlib, Agg backend): time response and Bode plot."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _bode(ax_mag, ax_ph, fr, bw, label: str) -> None:
    ax_mag.semilogx(fr.f_Hz, fr.magnitude_dB, "k", lw=1)
    ref = float(np.mean(fr.magnitude_dB[:3]))
    ax_mag.axhline(ref - 3.0, color="tab:red", ls="--", lw=0.8, label="-3 dB")
    if bw is not None:
        ax_mag.axvline(bw, color="tab:red", lw=0.8)
        ax_mag.text(bw, ref - 3.0, f" {bw:.2f} Hz", color="tab:red", va="bottom", fontsize=8)
    ax_mag.set_ylabel("|H| [dB]")
    ax_mag.set_title(f"frequency response {label}", fontsize=9)
    ax_mag.grid(alpha=0.3, which="both")
    ax_mag.legend(fontsize=8, loc="lower left")
    ax_ph.semilogx(fr.f_Hz, fr.phase_deg, "k", lw=1)
    ax_ph.set_ylabel("phase [deg]")
    ax_ph.set_xlabel("f [Hz]")
    ax_ph.grid(alpha=0.3, which="both")


def plot_step(doc: dict, a: dict, fr, path: Path) -> Path:
    plt = _plt()
    torque = doc["mode"] == "torque"
    r, y = (a["tau_ff"], a["tau"]) if torque else (a["q_d"], a["q"])
    unit = doc["unit"]
    fig, axes = plt.subplots(3 if fr is not None else 1, 1, figsize=(8, 8 if fr else 4))
    axes = np.atleast_1d(axes)
    ax = axes[0]
    ax.plot(a["t_s"], r, "tab:blue", lw=1, label="commanded")
    ax.plot(a["t_s"], y, "k", lw=1, label="measured")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"{'tau' if torque else 'q'} [{unit}]")
    rt = doc.get("rise_time_s")
    ax.set_title(f"{doc['joint']}: {doc['mode']} step {doc['size']:g} {unit}; rise "
                 f"{rt * 1e3:.1f} ms, overshoot {doc['overshoot_pct']:.1f} %" if rt else
                 f"{doc['joint']}: {doc['mode']} step {doc['size']:g} {unit}", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if fr is not None:
        _bode(axes[1], axes[2], fr, doc.get("bandwidth_Hz"), "(from the step)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_chirp(doc: dict, a: dict, fr, path: Path) -> Path:
    plt = _plt()
    torque = doc["mode"] == "torque"
    r, y = (a["tau_ff"], a["tau"]) if torque else (a["q_d"], a["q"])
    fig, axes = plt.subplots(3, 1, figsize=(8, 9))
    ax = axes[0]
    ax.plot(a["t_s"], r, "tab:blue", lw=0.8, label="commanded")
    ax.plot(a["t_s"], y, "k", lw=0.8, label="measured")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"{'tau' if torque else 'q'} [{doc['unit']}]")
    ax.set_title(f"{doc['joint']}: {doc['mode']} chirp {doc['f0_Hz']:g}-{doc['f1_Hz']:g} Hz, "
                 f"amplitude {doc['amplitude']:g} {doc['unit']}", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    _bode(axes[1], axes[2], fr, doc.get("bandwidth_Hz"), "(H1 = P_ry / P_rr)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
