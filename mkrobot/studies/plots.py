"""Figures of a study: survival against each swept option (95 % Wilson intervals), the error
against each drawn parameter, and peak torque against error; failed runs marked."""
from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pyarrow as pa  # noqa: E402

from mkrobot.reports.plots import save_figure  # noqa: E402
from mkrobot.studies.results import GroupSummary, point_keys, wilson_interval  # noqa: E402
from mkrobot.studies.spec import StudySpec  # noqa: E402


#: Lines in one survival plot; beyond, the other keys' values are pooled.
MAX_SERIES = 10
#: Runs drawn in a scatter plot at most; a larger study draws every k-th run (its memory
#: stays bounded: each drawn point costs matplotlib about 80 bytes per panel).
PLOT_ROWS = 100_000


def _text(value) -> str:
    return value if isinstance(value, str) else json.dumps(value)


def _others(point: dict, key: str) -> str:
    return ", ".join(f"{k} {_text(v)}" for k, v in point.items() if k != key) or "all"


def survival_figure(spec: StudySpec, groups: list[GroupSummary], key: str):
    """Survival against the values of ``key``, one line per combination of the other keys."""
    values = list(dict.fromkeys(_text(g.point[key]) for g in groups))
    series: dict[str, dict[str, GroupSummary]] = {}
    for g in groups:
        series.setdefault(_others(g.point, key), {})[_text(g.point[key])] = g
    if len(series) > MAX_SERIES:   # pool the other keys' values
        pooled: dict[str, list] = {}
        for g in groups:
            pooled.setdefault(_text(g.point[key]), []).append(g)
        series = {f"all {len(series)} combinations of the other keys, pooled": {
            v: GroupSummary({}, sum(x.runs for x in gs), sum(x.completed for x in gs),
                            sum(x.survived for x in gs), None, None, None, None, {})
            for v, gs in pooled.items()}}
    fig, ax = plt.subplots(figsize=(min(24.0, max(7.0, 0.5 * len(values) + 4)), 5.0),
                           constrained_layout=True)
    x = np.arange(len(values))
    width = 0.8 / max(1, len(series))
    for i, (label, by_value) in enumerate(series.items()):
        xs, ys, lo, hi = [], [], [], []
        for j, v in enumerate(values):
            if v in by_value:
                g = by_value[v]
                a, b = wilson_interval(g.survived, g.runs)
                xs.append(x[j] + (i - (len(series) - 1) / 2) * width)
                ys.append(g.survival)
                lo.append(g.survival - a)
                hi.append(b - g.survival)
        ax.errorbar(xs, ys, yerr=[lo, hi], fmt="o", capsize=3, label=label)
    ax.set_xticks(x, values, rotation=30 if len(values) > 4 else 0, ha="right" if len(values) > 4 else "center")
    ax.set(ylim=(-0.05, 1.05), xlabel=key, ylabel="survival (95 % Wilson interval)",
           title=f"survival against {key} (max error after {spec.survival_after:g} s < "
                 f"{spec.survival_max_error:g} m)")
    if len(series) > 1:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return fig


def _every(table: pa.Table) -> int:
    """Every how many runs a scatter plot draws one (1: all)."""
    return -(-table.num_rows // PLOT_ROWS)


def _sampled(table: pa.Table) -> str:
    k = _every(table)
    return f"; every {k}th of {table.num_rows} runs" if k > 1 else ""


def _columns(table: pa.Table, names: list[str]) -> dict:
    """The columns ``names`` (and ``point``) as numpy arrays (a null number is NaN), of
    every :func:`_every`-th run: only those, a study's table may hold a million rows."""
    k = max(1, _every(table))
    return {name: table.column(name).to_numpy()[::k] for name in dict.fromkeys(["point", *names])}


def _groups_of(spec: StudySpec, columns: dict) -> tuple[np.ndarray, list[str]]:
    """A color group per run and the groups' labels: the points themselves when few, else
    the values of the first varying key (law, case, then the grid's) that has few."""
    point = np.array(columns["point"], dtype=int)
    if len(spec.points) <= MAX_SERIES:
        return point, [", ".join(f"{k} {_text(v)}" for k, v in p.values) or "all"
                       for p in spec.points]
    keys = [k for k in ("law", "case", *(k for k, _ in spec.axes)) if k in dict(spec.points[0].values)]
    for key in keys:
        values = list(dict.fromkeys(_text(dict(p.values)[key]) for p in spec.points))
        if len(values) <= MAX_SERIES:
            of_point = np.array([values.index(_text(dict(p.values)[key])) for p in spec.points])
            return of_point[point], [f"{key} {v}" for v in values]
    return np.zeros_like(point), ["all runs"]


def _as_float(values) -> np.ndarray:
    if isinstance(values, np.ndarray) and values.dtype.kind == "f":
        return values
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def draws_figure(spec: StudySpec, table: pa.Table):
    """Max error after ``survival_after`` against each drawn plant factor and initial-state
    offset; failed runs as crosses at the top of each panel."""
    names = [f"factor.{n}" for n in spec.draws.drawn_parameters] + [
        f"delta.{n}" for n in spec.draws.drawn_states]
    columns = _columns(table, ["max_error_after", "completed", *names])
    cols = min(4, len(names))
    rows = -(-len(names) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.0 * rows), squeeze=False,
                             constrained_layout=True)
    point, labels = _groups_of(spec, columns)
    error = _as_float(columns["max_error_after"])
    completed = np.array(columns["completed"], dtype=bool)
    top = np.nanmax(error[completed]) * 2 if np.any(completed & np.isfinite(error)) else 1.0
    for ax, name in zip(axes.flat, names):
        x = _as_float(columns[name])
        for g in np.unique(point):
            mine = point == g
            ok = mine & completed
            ax.semilogy(x[ok], error[ok], ".", ms=3, color=f"C{g % 10}", label=labels[g])
            bad = mine & ~completed
            ax.semilogy(x[bad], np.full(bad.sum(), top), "x", ms=4, color=f"C{g % 10}")
        ax.axhline(spec.survival_max_error, color="k", lw=0.8, ls="--")
        ax.set(xlabel=name, ylabel="max error after [m]")
    for ax in list(axes.flat)[len(names):]:
        ax.axis("off")
    handles, texts = axes.flat[0].get_legend_handles_labels()
    if len(set(texts)) > 1:
        fig.legend(handles, texts, fontsize=7, loc="outside lower center",
                   ncol=min(4, len(set(texts))))
    fig.suptitle("max error after {:g} s against each draw (x: failed runs; dashed: survival "
                 "bound{})".format(spec.survival_after, _sampled(table)))
    return fig


def tradeoff_figure(spec: StudySpec, table: pa.Table):
    """Peak torque against max error after ``survival_after``, per grid point; failed runs
    as crosses at their max error over the whole run."""
    columns = _columns(table, ["max_error_after", "max_error", "peak_torque", "completed"])
    point, labels = _groups_of(spec, columns)
    error = _as_float(columns["max_error_after"])
    whole = _as_float(columns["max_error"])
    torque = _as_float(columns["peak_torque"])
    completed = np.array(columns["completed"], dtype=bool)
    fig, ax = plt.subplots(figsize=(8, 5), constrained_layout=True)
    for g in np.unique(point):
        mine = point == g
        ok = mine & completed
        ax.loglog(error[ok], torque[ok], ".", ms=4, color=f"C{g % 10}", label=labels[g])
        bad = mine & ~completed & np.isfinite(whole) & (torque > 0)
        ax.loglog(whole[bad], torque[bad], "x", ms=5, color=f"C{g % 10}")
    ax.axvline(spec.survival_max_error, color="k", lw=0.8, ls="--")
    ax.set(xlabel=f"max error after {spec.survival_after:g} s [m] (x: failed, max error of the run)",
           ylabel="peak torque [N m]", title=f"peak torque against error{_sampled(table)}")
    if len(np.unique(point)) > 1:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return fig


def study_plots(spec: StudySpec, table: pa.Table, groups: list[GroupSummary],
                folder: Path) -> list[Path]:
    """Write every figure of the study into ``folder`` (PNG); their paths."""
    figures = {f"survival_vs_{key}.png": survival_figure(spec, groups, key)
               for key in point_keys(spec)}
    if spec.draws.drawn_parameters or spec.draws.drawn_states:
        figures["error_vs_draws.png"] = draws_figure(spec, table)
    figures["peak_torque_vs_error.png"] = tradeoff_figure(spec, table)
    paths = []
    for name, fig in figures.items():
        paths.append(save_figure(fig, Path(folder) / name))
        plt.close(fig)
    return paths


__all__ = ["study_plots", "survival_figure", "draws_figure", "tradeoff_figure"]
