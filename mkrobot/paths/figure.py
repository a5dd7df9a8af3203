"""The figure of a planned path: the path from above with its waypoints and stops, and each
segment's peak speed, acceleration, torque and swing against its limit."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mkrobot.paths.limits import LIMIT_UNITS  # noqa: E402


def path_figure(plan, limits, waypoints):
    """A figure: the planned path (left) and the peaks per segment against the limits."""
    path = plan.path
    t = np.linspace(0.0, path.duration, max(400, 40 * path.segments))
    ref = path.sample(t)
    fig = plt.figure(figsize=(13, 6), constrained_layout=True)
    grid = fig.add_gridspec(2, 3, width_ratios=(1.3, 1, 1))
    ax = fig.add_subplot(grid[:, 0])
    speed = np.hypot(ref[:, 2], ref[:, 3])
    points = ax.scatter(ref[:, 0], ref[:, 1], c=speed, s=4, cmap="viridis")
    fig.colorbar(points, ax=ax, label="speed [m/s]")
    ax.plot(waypoints.x, waypoints.y, "o", color="k", mfc="none", label="waypoints")
    stops = [i for i, s in enumerate(waypoints.stops) if s]
    ax.plot(np.asarray(waypoints.x)[stops], np.asarray(waypoints.y)[stops], "s", color="C3",
            label="stops")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{path.name}: {path.segments} segments, {path.duration:.3g} s")
    ax.legend(loc="best", fontsize="small")
    for k, name in enumerate(("speed", "acceleration", "torque", "swing")):
        ax = fig.add_subplot(grid[k // 2, 1 + k % 2])
        if name not in plan.peaks:
            ax.text(0.5, 0.5, f"{name}: not predicted\n(no model given)", ha="center",
                    va="center", transform=ax.transAxes)
            ax.set_axis_off()
            continue
        ax.bar(np.arange(path.segments), plan.peaks[name], color="C0")
        limit = getattr(limits, name)
        if limit is not None:
            ax.axhline(limit, color="C3", linestyle="--", label=f"limit {limit:g}")
            ax.legend(loc="upper right", fontsize="small")
        ax.set_xlabel("segment")
        ax.set_ylabel(f"peak {name} [{LIMIT_UNITS[name]}]")
    return fig


__all__ = ["path_figure"]
