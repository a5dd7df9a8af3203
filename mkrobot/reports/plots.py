"""Figures of closed-loop runs, laid out like the paper's Figs. 3-7."""
from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from mkrobot.files import write_atomic  # noqa: E402
from mkrobot.reports.metrics import heading  # noqa: E402
from mkrobot.simulation.simulate import SimulationResult  # noqa: E402


def scenario_figure(result: SimulationResult, title: str):
    """Path with reference, tracking error, u1 and u2, alpha, phi1 and phi2, theta vs time."""
    fig, axes = plt.subplots(2, 3, figsize=(13, 7.5), constrained_layout=True)
    t, s = result.t, result.states
    ax = axes[0, 0]
    ax.plot(result.ref[:, 0], result.ref[:, 1], "k--", lw=1, label="reference")
    ax.plot(s[:, 0], s[:, 1], "C0", lw=1.2, label="robot")
    ax.set(xlabel="x [m]", ylabel="y [m]", title="path")
    ax.legend(loc="best", fontsize=8)
    ax = axes[0, 1]
    ax.semilogy(t, result.error + 1e-12, "C3")
    ax.set(xlabel="t [s]", ylabel="|(x, y) - (x_d, y_d)| [m]", title="tracking error")
    ax = axes[0, 2]
    ax.plot(t, result.u[:, 0], label="u1")
    ax.plot(t, result.u[:, 1], label="u2")
    ax.set(xlabel="t [s]", ylabel="torque [N m]", title="controls")
    ax.legend(fontsize=8)
    ax = axes[1, 0]
    ax.plot(t, s[:, 4], "C2")
    ax.set(xlabel="t [s]", ylabel="alpha [rad]", title="pendulum swing")
    ax = axes[1, 1]
    ax.plot(t, s[:, 2], label="phi1")
    ax.plot(t, s[:, 3], label="phi2")
    ax.set(xlabel="t [s]", ylabel="[rad]", title="wheel angles")
    ax.legend(fontsize=8)
    ax = axes[1, 2]
    ax.plot(t, heading(s), "C4")
    ax.set(xlabel="t [s]", ylabel="theta [rad]", title="orientation")
    for a in axes.flat:
        a.grid(alpha=0.3)
    status = "completed" if result.completed else f"stopped: {result.failure}"
    fig.suptitle(f"{title}\n{status}", fontsize=11)
    return fig


def figure_bytes(fig, fmt: str = "png") -> bytes:
    """``fig`` rendered as ``fmt`` (png, svg or pdf); the figure is closed."""
    buffer = io.BytesIO()
    try:
        fig.savefig(buffer, format=fmt, dpi=100)
    finally:
        plt.close(fig)
    return buffer.getvalue()


def save_figure(fig, path: str | Path) -> Path:
    """Write ``fig`` atomically in the format its extension names (png, svg, pdf); close it."""
    path = Path(path)
    write_atomic(path, figure_bytes(fig, path.suffix.lower().lstrip(".") or "png"))
    return path
