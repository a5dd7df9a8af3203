"""Figures of closed-loop runs, laid out like the paper's Figs. 3-7 and extended.

One figure per run: the path to scale (equal aspect, a zoomed inset of the turnaround when the
path is narrow, start and end markers, heading arrows), the tracking error, the torques, the
pendulum swing, the wheel angles, the heading, ``|det D| = |eta123|`` with the smallest
singular value of D against the damping level, ``q`` and the virtual inputs ``v1``, ``v2``
(see :mod:`mkrobot.reports.signals` for how those are computed). Legends sit above their
panels, off the data. A run that failed is drawn up to where it stopped, with the place and
the reason marked.
"""
from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mkrobot.emission.capi import SINGULAR_TOL  # noqa: E402
from mkrobot.files import write_atomic  # noqa: E402
from mkrobot.control.trajectories import get_trajectory  # noqa: E402
from mkrobot.reports.signals import RunSignals, plot_rows, run_signals  # noqa: E402
from mkrobot.simulation.simulate import SimulationResult  # noqa: E402

#: A path whose width is below this fraction of its height gets a zoomed inset.
NARROW = 0.2
#: Heading arrows drawn along the path.
ARROWS = 12
FAIL_COLOR = "C3"


def _legend_above(ax, ncol: int = 2) -> None:
    """The legend above the axes, never over the data; the panel's title becomes its title."""
    title = ax.get_title()
    ax.set_title("")
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=ncol, fontsize=8,
              frameon=False, borderaxespad=0.3, handlelength=1.6, columnspacing=1.0,
              title=title, title_fontsize=10)


def _series(ax, t, y, *args, **kwargs):
    """``ax.plot``; a run of one row is drawn as a marker, not an invisible line."""
    if len(t) == 1:
        kwargs.setdefault("marker", "o")
    return ax.plot(t, y, *args, **kwargs)


def _time_axes(ax, result: SimulationResult, title: str, ylabel: str) -> None:
    """Title, labels, the run's planned horizon on t, and the failure marked."""
    ax.set_title(title, fontsize=10)
    ax.set(xlabel="t [s]", ylabel=ylabel, xlim=(0.0, result.options.t_end))
    ax.grid(alpha=0.3)
    if not result.completed:
        ax.axvline(result.t[-1], color=FAIL_COLOR, ls=":", lw=1.2)


def planned_reference(result: SimulationResult, points: int = 1001) -> np.ndarray:
    """The reference over the run's whole planned horizon (also past where a run stopped)."""
    times = np.linspace(0.0, result.options.t_end, points)
    return get_trajectory(result.options.trajectory).sample(times)


def _path_panel(ax, result: SimulationResult) -> None:
    s, ref = result.states, planned_reference(result)
    theta = result.theta
    ax.plot(ref[:, 0], ref[:, 1], "k--", lw=1, label="reference", zorder=2)
    _series(ax, s[:, 0], s[:, 1], "C0", lw=1.2, label="robot", zorder=3)
    ax.plot(s[0, 0], s[0, 1], "o", color="C2", ms=7, label="start", zorder=5)
    if result.completed:
        ax.plot(s[-1, 0], s[-1, 1], "s", color="k", ms=6, label="end", zorder=5)
    else:
        ax.plot(s[-1, 0], s[-1, 1], "X", color=FAIL_COLOR, ms=10, zorder=6,
                label=f"stopped, t = {result.t[-1]:.3g} s")
    arrows = plot_rows(len(result.t), ARROWS + 1) if len(result.t) > 1 else np.array([0])
    # angles="uv" (the aspect is equal, so it points the same way as "xy") copes with a
    # path of a single point, where "xy" divides by the zero extent of the data.
    ax.quiver(s[arrows, 0], s[arrows, 1], np.cos(theta[arrows]), np.sin(theta[arrows]),
              angles="uv", scale_units="inches", scale=3.5, width=0.006, color="C1",
              label="heading", zorder=4)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set(xlabel="x [m]", ylabel="y [m]")
    ax.set_title("path, to scale")
    ax.grid(alpha=0.3)
    _legend_above(ax, ncol=3)
    ref_width, height = np.ptp(ref[:, 0]), np.ptp(np.r_[ref[:, 1], s[:, 1]])
    width = np.ptp(np.r_[ref[:, 0], s[:, 0]])
    if len(result.t) > 1 and ref_width > 0 and width < NARROW * height:
        _turnaround_inset(ax, result, ref, theta)


def _turnaround_inset(ax, result: SimulationResult, ref: np.ndarray, theta: np.ndarray) -> None:
    """A zoom, to scale, of the reference's top turnaround and the robot's path through it."""
    s = result.states
    top = int(np.argmax(ref[:, 1]))
    half = 1.5 * np.ptp(ref[:, 0])
    cx, cy = ref[top, 0], ref[top, 1] - 0.6 * half
    inset = ax.inset_axes([0.57, 0.56, 0.41, 0.36])
    inset.plot(ref[:, 0], ref[:, 1], "k--", lw=1, zorder=2)
    inset.plot(s[:, 0], s[:, 1], "C0", lw=1.2, zorder=3)
    near = np.flatnonzero((np.abs(s[:, 0] - cx) < half) & (np.abs(s[:, 1] - cy) < half))
    if near.size:
        pick = near[np.linspace(0, near.size - 1, min(near.size, 8)).round().astype(int)]
        inset.quiver(s[pick, 0], s[pick, 1], np.cos(theta[pick]), np.sin(theta[pick]),
                     angles="uv", scale_units="inches", scale=5, width=0.012, color="C1",
                     zorder=4)
    inset.set_xlim(cx - half, cx + half)
    inset.set_ylim(cy - half, cy + half)
    inset.set_aspect("equal", adjustable="box")
    inset.tick_params(labelsize=6)
    inset.set_title("top turnaround, zoomed, to scale", fontsize=8)
    ax.indicate_inset_zoom(inset, edgecolor="0.4")


def _singularity_panel(ax, result: SimulationResult, sig: RunSignals) -> None:
    """``|det D| = |eta123|`` and ``sigma_min(D)`` on a log scale, with the level that matters."""
    if result.options.tracked.state_names:   # det D of the output's own D, at the signals' rows
        t, eta, label = sig.t, np.abs(sig.eta123), "|det D| [m/s]"
    else:
        t, label = result.t, "|det D| = |eta123| [m/s]"
        eta = np.abs(result.states[:, 5:8].sum(axis=1))
    positive = np.where(eta > 0, eta, np.nan)
    _series(ax, t, positive, "C0", lw=1.4, label=label)
    _series(ax, sig.t, np.where(sig.sigma_min > 0, sig.sigma_min, np.nan), "C1", lw=1.0,
            ls=(0, (3, 2)), label="sigma_min(D)")
    options = result.options
    if options.law == "robust":
        eps = max(options.damping)
        ax.axhline(np.sqrt(eps), color="k", ls="--", lw=1,
                   label=f"sqrt(eps) = {np.sqrt(eps):.3g}: damped below")
    else:
        tol = SINGULAR_TOL[options.precision]
        ax.axhline(tol, color=FAIL_COLOR, ls="--", lw=1,
                   label=f"MK_SINGULAR_TOL = {tol:g}: error below")
    ax.set_yscale("log")
    finite = np.r_[positive[np.isfinite(positive)], sig.sigma_min[sig.sigma_min > 0]]
    if finite.size == 0:  # nothing positive to draw: |eta123| was 0 at every row
        ax.set_ylim(SINGULAR_TOL[options.precision] / 10, 1.0)
        ax.text(0.5, 0.5, "eta123 = 0 at every row:\nD singular", transform=ax.transAxes,
                ha="center", va="center", color=FAIL_COLOR, fontsize=9)
    _time_axes(ax, result, "singularity of D", "[m/s]")
    _legend_above(ax, ncol=1)


def scenario_figure(result: SimulationResult, title: str, note: str | None = None):
    """The figure of one run (``v2`` and ``D`` from the run's controller model).

    Parameters
    ----------
    result : the run.
    title : first line of the figure's title.
    note : an optional line under the title (e.g. how the run compares with the paper).
    """
    sig = run_signals(result)
    fig = plt.figure(figsize=(17, 11), constrained_layout=True)
    grid = fig.add_gridspec(3, 4, width_ratios=(1.15, 1, 1, 1))
    _path_panel(fig.add_subplot(grid[:, 0]), result)
    axes = [fig.add_subplot(grid[r, c]) for r in range(3) for c in range(1, 4)]
    t, s = result.t, result.states

    ax = axes[0]
    _series(ax, t, np.where(result.error > 0, result.error, np.nan), "C3")
    ax.set_yscale("log")
    _time_axes(ax, result, "tracking error", "|(x, y) - (x_d, y_d)| [m]")
    ax = axes[1]
    _series(ax, t, result.u[:, 0], label="u1")
    _series(ax, t, result.u[:, 1], label="u2")
    _time_axes(ax, result, "wheel torques", "[N m]")
    _legend_above(ax)
    ax = axes[2]
    _series(ax, t, s[:, 4], "C2")
    _time_axes(ax, result, "pendulum swing", "alpha [rad]")

    ax = axes[3]
    _series(ax, t, s[:, 2], label="phi1")
    _series(ax, t, s[:, 3], label="phi2")
    _time_axes(ax, result, "wheel angles (against the body)", "[rad]")
    _legend_above(ax)
    ax = axes[4]
    _series(ax, t, result.theta, "C4")
    _time_axes(ax, result, "heading", "theta [rad]")
    _singularity_panel(axes[5], result, sig)

    ax = axes[6]
    _series(ax, t, result.q, "C5")
    _time_axes(ax, result, "extra state q = P M^-1 B u", "q [m/s^2]")
    ax = axes[7]
    _series(ax, sig.t, sig.v1, "C6")
    _time_axes(ax, result, "virtual input v1 = q'", "v1 [m/s^3]")
    ax = axes[8]
    _series(ax, sig.t, sig.v2, "C7")
    _time_axes(ax, result, "virtual input v2 = Q M^-1 B u", "v2 [1/s^2]")
    if len(t) == 1:  # stopped on its first row: say so where the lines would be
        for ax in axes[:5] + axes[6:]:
            ax.text(0.5, 0.5, f"one row: the run stopped at t = {t[-1]:.3g} s",
                    color=FAIL_COLOR, transform=ax.transAxes, ha="center", va="center",
                    fontsize=9)

    status = ("completed" if result.completed
              else f"stopped at t = {result.t[-1]:.4g} s: {result.failure}")
    lines = [title, status] + ([note] if note else [])
    fig.suptitle("\n".join(lines), fontsize=12)
    return fig


def plot_run(result: SimulationResult, path: str | Path | None = None, *,
             title: str | None = None, note: str | None = None):
    """The figure of one run, as ``mkrobot simulate --plot`` draws it.

    Parameters
    ----------
    result : the run (:func:`mkrobot.simulate`).
    path : where to write it (.png, .svg or .pdf, by extension; atomically); None: keep it open.
    title : the title's first line; default the run's scenario (trajectory, law, precision).
    note : an optional line under the title.

    Returns
    -------
    matplotlib.figure.Figure or pathlib.Path
        The open figure, or ``path`` once written (the figure is then closed).
    """
    from mkrobot.reports.metrics import scenario_label

    fig = scenario_figure(result, scenario_label(result) if title is None else title, note)
    return fig if path is None else save_figure(fig, path)


def figure_bytes(fig, fmt: str = "png") -> bytes:
    """``fig`` rendered as ``fmt`` (png, svg or pdf); the figure is closed."""
    buffer = io.BytesIO()
    try:
        fig.savefig(buffer, format=fmt, dpi=80)
    finally:
        plt.close(fig)
    return buffer.getvalue()


def save_figure(fig, path: str | Path) -> Path:
    """Write ``fig`` atomically in the format its extension names (png, svg, pdf); close it."""
    path = Path(path)
    write_atomic(path, figure_bytes(fig, path.suffix.lower().lstrip(".") or "png"))
    return path
