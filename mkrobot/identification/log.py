"""The experiment log: one CSV of what a robot measured and applied, sample by sample.

Format (``docs/identification.md``): a header row of column names, a row of their units,
then one row per sample of the controller, in time order, uniform in time:

| column | unit | meaning |
| --- | --- | --- |
| ``t`` | s | the sample's time |
| ``u1``, ``u2`` | N m | the wheel torques *applied* from this sample to the next (after any limit) |
| ``x``, ``y`` | m | the measured position |
| ``phi1``, ``phi2``, ``alpha`` | rad | the measured wheel angles and swing |
| ``eta1``, ``eta2``, ``eta3`` | m/s | the measured velocity coordinates |
| ``true_x`` ... ``true_eta3`` | as above | optional: the true state of a simulation (tests only) |

The measured state is what the controller saw (with its sensors' noise and quantization).
Other columns (a raw sensor's, a firmware's own) are ignored with a note; a missing
required column, a wrong unit, a non-number or non-uniform time is refused in one line.
"""
from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mkrobot.model import STATE_NAMES
from mkrobot.params import ParamsError

STATE_UNITS = ("m", "m", "rad", "rad", "rad", "m/s", "m/s", "m/s")
#: The required columns and their units, in the order the toolkit writes them.
REQUIRED = (("t", "s"), ("u1", "N m"), ("u2", "N m"),
            *zip(STATE_NAMES, STATE_UNITS))
#: The optional true state of a simulated run.
TRUE_COLUMNS = tuple((f"true_{n}", u) for n, u in zip(STATE_NAMES, STATE_UNITS))
#: The raw sensors' columns of a run with sensors (``simulate --sensors``): the encoders'
#: whole counts and the body IMU's readings (docs/sensors.md); the reader ignores them.
RAW_COLUMNS = (("counts1", "count"), ("counts2", "count"), ("gyro_x", "rad/s"),
               ("gyro_y", "rad/s"), ("gyro_z", "rad/s"), ("acc_x", "m/s^2"),
               ("acc_y", "m/s^2"), ("acc_z", "m/s^2"))
#: Significant digits written (round trip to 5e-13 relative).
DIGITS = 12


class LogError(ParamsError):
    """A log that breaks a rule of the format; one line naming the file and the rule."""


@dataclass(frozen=True)
class ExperimentLog:
    """One experiment.

    Attributes
    ----------
    t : sample times [s], ``(n,)``.
    u : applied torques [N m], ``(n, 2)``, each held to the next sample.
    measured : the measured state ``(n, 8)`` (``STATE_NAMES``, SI).
    true : the true state ``(n, 8)`` of a simulation, or None.
    ignored : names of the columns the reader ignored.
    source : where it came from (a file name), for messages.
    raw : the raw sensors ``(n, 8)`` (:data:`RAW_COLUMNS`) of a run with sensors, or None
        (written, not read: identification uses the measured state).
    """

    t: np.ndarray
    u: np.ndarray
    measured: np.ndarray
    true: np.ndarray | None = None
    ignored: tuple[str, ...] = ()
    source: str = "log"
    raw: np.ndarray | None = None

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self.t) else 0.0

    def part(self, start: float, end: float) -> ExperimentLog:
        """The samples with ``start <= t <= end``."""
        mask = (self.t >= start) & (self.t <= end)
        return ExperimentLog(self.t[mask], self.u[mask], self.measured[mask],
                             None if self.true is None else self.true[mask], self.ignored,
                             self.source)

    def csv(self) -> str:
        """The log as CSV text (the true state's columns when present)."""
        columns = (list(REQUIRED) + (list(TRUE_COLUMNS) if self.true is not None else [])
                   + (list(RAW_COLUMNS) if self.raw is not None else []))
        parts = [self.t[:, None], self.u, self.measured]
        if self.true is not None:
            parts.append(self.true)
        if self.raw is not None:
            parts.append(self.raw)
        table = np.hstack(parts)
        out = io.StringIO()
        out.write(",".join(n for n, _ in columns) + "\n")
        out.write(",".join(u for _, u in columns) + "\n")
        fmt = f"%.{DIGITS}g"
        np.savetxt(out, table, fmt=fmt, delimiter=",")
        return out.getvalue()


def _header(lines: list[str], label: str) -> tuple[list[str], list[str]]:
    if len(lines) < 2:
        raise LogError(f"{label}: needs a header row and a units row")
    names = next(csv.reader([lines[0]]))
    units = next(csv.reader([lines[1]]))
    names = [n.strip() for n in names]
    units = [u.strip() for u in units]
    if len(units) != len(names):
        raise LogError(f"{label}: the units row has {len(units)} entries for "
                       f"{len(names)} columns")
    seen = set()
    for name in names:
        if name in seen:
            raise LogError(f"{label}: column {name!r} appears twice")
        seen.add(name)
    return names, units


def parse_log(text: str, label: str = "log") -> ExperimentLog:
    """A log from its CSV text.

    Raises
    ------
    LogError
        For a missing required column, a wrong unit, a value that is not a finite number,
        fewer than two samples, or times that do not increase.
    """
    lines = text.splitlines()
    names, units = _header(lines, label)
    index = {n: i for i, n in enumerate(names)}
    for name, unit in REQUIRED + TRUE_COLUMNS:
        if name in index and units[index[name]] != unit:
            raise LogError(f"{label}: column {name}: unit must be {unit!r}, got "
                           f"{units[index[name]]!r}")
    missing = [n for n, _ in REQUIRED if n not in index]
    if missing:
        raise LogError(f"{label}: missing column {missing[0]} (a log needs "
                       f"{' '.join(n for n, _ in REQUIRED)})")
    true_names = [n for n, _ in TRUE_COLUMNS]
    present_true = [n for n in true_names if n in index]
    if present_true and len(present_true) != len(true_names):
        absent = next(n for n in true_names if n not in index)
        raise LogError(f"{label}: the true state needs every true_ column ({absent} missing)")
    known = {n for n, _ in REQUIRED} | set(present_true)
    ignored = tuple(n for n in names if n not in known)
    body = [line for line in lines[2:] if line.strip()]
    if len(body) < 2:
        raise LogError(f"{label}: fewer than two samples")
    try:
        table = np.loadtxt(io.StringIO("\n".join(body)), delimiter=",", ndmin=2)
    except ValueError:
        raise LogError(f"{label}: {_first_bad(body, len(names))}") from None
    if table.shape[1] != len(names):
        raise LogError(f"{label}: rows have {table.shape[1]} values for {len(names)} columns")
    bad = ~np.isfinite(table)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise LogError(f"{label}: line {row + 3}: {names[col]} is {table[row, col]!r}, not a "
                       "finite number")
    t = table[:, index["t"]]
    steps = np.diff(t)
    if not np.all(steps > 0):
        row = int(np.argmax(~(steps > 0))) + 1
        raise LogError(f"{label}: line {row + 3}: t = {t[row]!r} does not increase")
    state = table[:, [index[n] for n in STATE_NAMES]]
    true = table[:, [index[n] for n in true_names]] if present_true else None
    return ExperimentLog(t, table[:, [index["u1"], index["u2"]]], state, true, ignored, label)


def _first_bad(body: list[str], columns: int) -> str:
    for number, row in enumerate(csv.reader(body), start=3):
        if len(row) != columns:
            return f"line {number}: {len(row)} values for {columns} columns"
        for value in row:
            try:
                float(value)
            except ValueError:
                return f"line {number}: {value.strip()!r} is not a number"
    return "not a table of numbers"


def read_log(path: str | Path) -> ExperimentLog:
    """Load a log file (see the module docstring).

    Raises
    ------
    LogError
        For a file that cannot be read or breaks a rule (the message starts with its name).
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise LogError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise LogError(f"{path}: not UTF-8 text (a CSV log is expected)") from None
    return parse_log(text, str(path))


__all__ = ["REQUIRED", "TRUE_COLUMNS", "ExperimentLog", "LogError", "parse_log", "read_log"]
