"""Figures: the plan, and the paper's figures 5-7 from a run's telemetry. matplotlib, Agg backend."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

PHASE_COLOURS = {"stand": "#eeeeee", "descent": "#dbe9f6", "push": "#c6dbef", "flight": "#fde0c5",
                 "landing": "#d9f0d3", "fault": "#f4cccc"}


def shade_phases(ax, spans) -> None:
    for name, t0, t1 in spans:
        ax.axvspan(t0, t1, color=PHASE_COLOURS.get(name, "#ffffff"), lw=0, zorder=0)


def plot_plan(plan, path: Path) -> Path:
    t = np.linspace(0.0, plan.t_end, 2000)
    s = plan.sample(t)
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
    for ax, key, label in zip(axes, ("z", "zdot", "zddot"), ("z [m]", "zdot [m/s]", "zddot [m/s^2]")):
        shade_phases(ax, plan.phase_spans())
        ax.plot(t, s[key], "k")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for name, t0, t1 in plan.phase_spans():
        axes[0].text((t0 + t1) / 2, axes[0].get_ylim()[1], name, ha="center", va="bottom", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("Planned body height (minimum jerk, eq. 4)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
