"""Plots people would rather look at than read (matplotlib, headless).

:func:`plot_trajectory` draws position, velocity and snap per axis against time,
like the paper's Fig. 5, with the waypoints marked, and (given a vehicle) the
thrust u1 with its limits.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from offboard.config import VehicleParams
from offboard.planner.trajectory import Trajectory

__all__ = ["plot_trajectory"]


def plot_trajectory(
    traj: Trajectory, path: str | Path, *, title: str = "", vehicle: VehicleParams | None = None, others: dict[str, Trajectory] | None = None
) -> Path:
    """Write a PNG of position, velocity and snap (x, y, z) and, with a vehicle, thrust.

    ``others`` overlays further trajectories (e.g. the three methods, as in Fig. 5).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    t = np.linspace(traj.start_time_s, traj.end_time_s, 800)
    rows = [("position", 0, "m"), ("velocity", 1, "m/s"), ("snap", 4, "m/s$^4$")]
    n_rows = len(rows) + (1 if vehicle is not None else 0)
    fig, axes = plt.subplots(n_rows, 3, figsize=(13, 2.6 * n_rows), sharex=True, squeeze=False)
    series = {traj.method or "trajectory": traj, **(others or {})}
    styles = ["-", "--", ":", "-."]
    for r, (name, k, unit) in enumerate(rows):
        for a, axis_name in enumerate("xyz"):
            ax = axes[r][a]
            for (label, tr), ls in zip(series.items(), styles):
                ax.plot(t, tr.position_derivative(t, k)[:, a], ls, label=label, lw=1.4)
            if k == 0:
                ax.plot(traj.times_s, traj.position_derivative(traj.times_s, 0)[:, a], "ko", ms=3)
            ax.set_ylabel(f"{name} {axis_name} [{unit}]")
            ax.grid(alpha=0.3)
            for tb in traj.times_s[1:-1]:
                ax.axvline(tb, color="0.7", lw=0.8)
    if len(series) > 1:
        axes[0][0].legend(fontsize=8)
    if vehicle is not None:
        acc = traj.position_derivative(t, 2)
        acc[:, 2] += vehicle.gravity_m_s2
        u1 = vehicle.mass_kg * np.linalg.norm(acc, axis=1)
        ax = axes[-1][0]
        ax.plot(t, u1, label="u1")
        ax.axhline(vehicle.thrust_min_n, color="r", ls="--", lw=0.8, label="eps")
        ax.axhline(vehicle.thrust_max_n, color="r", ls=":", lw=0.8, label="max")
        ax.set_ylabel("thrust u1 [N]")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        tilt = np.degrees(np.arccos(np.clip(acc[:, 2] / np.linalg.norm(acc, axis=1), -1, 1)))
        axes[-1][1].plot(t, tilt)
        axes[-1][1].set_ylabel("tilt [deg]")
        axes[-1][1].grid(alpha=0.3)
        axes[-1][2].plot(t, traj.yaw_derivative(t, 0))
        axes[-1][2].set_ylabel("yaw [rad]")
        axes[-1][2].grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(title or f"{traj.method}: {traj.n_segments} segment(s), degree {traj.degree}, cost {traj.cost:.4g}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
