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


def save(fig, title: str, path: Path, dpi: int = 100) -> Path:
    """Title, lay out, write the PNG, free the figure."""
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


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
    return save(fig, "Planned body height (minimum jerk, eq. 4)", path, dpi=110)


def plot_run(log: dict, out_dir: Path, joints: tuple[str, ...], truth: dict | None = None) -> list[Path]:
    """The paper's figures 5 (joint torque and angle), 6 (body z, zdot, zddot) and 7 (foot)."""
    from hil.evaluate import phase_spans
    from hil.telemetry import data_rows

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = data_rows(log)
    col = {k: np.asarray([log[k][i] for i in rows]) for k in log if k != "event"}
    t = col["t_s"].astype(float)
    spans = phase_spans(log)
    tr = {k: np.asarray(v, dtype=float) for k, v in truth.items() if k != "contact"} if truth else None
    paths = []

    # Figure 5: joint torque and angle, desired vs actual
    fig, axes = plt.subplots(2, len(joints), sharex=True, figsize=(6 * len(joints), 7), squeeze=False)
    for j, name in enumerate(joints):
        ax = axes[0][j]
        shade_phases(ax, spans)
        ax.plot(t, col[f"tau_d_{name}"], label="tau_d (eq. 11)")
        ax.plot(t, col[f"tau_hat_{name}"], label="tau_hat (Kalman)")
        short = name.split("_")[0]
        if tr is not None and f"tau_{short}_Nm" in tr:
            ax.plot(tr["t_s"], tr[f"tau_{short}_Nm"], "k", lw=0.8, alpha=0.7, label="true (emulator)")
        ax.set_ylabel(f"{name} torque [N*m]")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
        ax = axes[1][j]
        shade_phases(ax, spans)
        ax.plot(t, col[f"q_d_{name}"], label="q_d")
        ax.plot(t, col[f"q_a_{name}"], label="q_a")
        ax.set_ylabel(f"{name} angle [rad]")
        ax.set_xlabel("t [s]")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    paths.append(save(fig, "Figure 5: joint torque and angle, desired vs actual", out_dir / "fig5_joints.png"))

    # Figure 6: body position, velocity, acceleration
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(9, 8))
    keys = (("z_d", "z_hat", "z_m", "z [m]"), ("zdot_d", "zdot_hat", "zdot_m_s", "zdot [m/s]"),
            ("zddot_d", None, None, "zddot [m/s^2]"))
    for ax, (kd, ke, kt, label) in zip(axes, keys):
        shade_phases(ax, spans)
        ax.plot(t, col[kd], label="planned")
        if ke:
            ax.plot(t, col[ke], label="estimated (from replies)")
        if tr is not None:
            if kt:
                ax.plot(tr["t_s"], tr[kt], "k", lw=0.8, alpha=0.7, label="true (emulator)")
            elif len(tr["t_s"]) > 2:
                acc = np.gradient(tr["zdot_m_s"], tr["t_s"])
                ax.plot(tr["t_s"], acc, "k", lw=0.6, alpha=0.6, label="true (emulator)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[-1].set_xlabel("t [s]")
    paths.append(save(fig, "Figure 6: body position, velocity and acceleration", out_dir / "fig6_body.png"))

    # Figure 7: foot position relative to the hip
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(9, 6))
    for ax, axis in zip(axes, ("x", "z")):
        shade_phases(ax, spans)
        ax.plot(t, col[f"P_d_{axis}"], label=f"P_d,{axis}")
        ax.plot(t, col[f"P_a_{axis}"], label=f"P_a,{axis}")
        ax.set_ylabel(f"foot {axis} [m]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[-1].set_xlabel("t [s]")
    paths.append(save(fig, "Figure 7: foot position relative to the hip, desired vs actual", out_dir / "fig7_foot.png"))
    return paths
