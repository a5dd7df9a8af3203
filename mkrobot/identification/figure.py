"""The figure of one identification: the held-out part of the log against the identified
and the described model (the first simulated stretch of the validation), and each base
parameter's estimate with its 95 % interval relative to the described value."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

#: The signals of the validation's traces, with their units.
SIGNALS = (("alpha", "rad"), ("eta1", "m/s"), ("eta2", "m/s"), ("eta3", "m/s"))


def identification_figure(identification):
    """A figure: four traces of the validation (left, right top) and the base parameters
    (bottom right)."""
    val, est, base = identification.validation, identification.estimate, identification.base
    t, logged, ident, nominal = val.traces
    fig = plt.figure(figsize=(13, 7), constrained_layout=True)
    grid = fig.add_gridspec(2, 3)
    for k, (name, unit) in enumerate(SIGNALS):
        ax = fig.add_subplot(grid[k // 2, k % 2])
        ax.plot(t, logged[:, k], color="k", lw=1.0, label="logged")
        ax.plot(t, ident[:, k], color="C0", lw=1.0, label="identified model")
        ax.plot(t, nominal[:, k], color="C3", lw=1.0, ls="--", label="described model")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"{name} [{unit}]")
        if k == 0:
            ax.legend(loc="best", fontsize=8)
            ax.set_title("held-out part: the models driven by the logged torque")
    ax = fig.add_subplot(grid[:, 2])
    nominal_base = base.nominal()
    scale = np.where(nominal_base != 0, nominal_base, 1.0)
    ratio = est.values / scale
    half = est.quantile * est.standard_errors / np.abs(scale)
    rows = np.arange(base.rank)
    ax.errorbar(ratio, rows, xerr=half, fmt="o", color="C0", capsize=3,
                label="estimate, 95 % interval")
    ax.axvline(1.0, color="C3", ls="--",
               label="described")
    ax.set_yticks(rows, [c if len(c) < 40 else c[:37] + "..." for c in base.combinations()],
                  fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("base parameter / described value")
    ax.set_title(f"condition number {est.condition:.3g}")
    ax.legend(loc="best", fontsize=8)
    return fig


__all__ = ["identification_figure"]
