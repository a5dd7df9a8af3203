"""Waypoints: the points a planned path passes through, from a CSV or a TOML file.

CSV: a header naming ``x, y`` [m] and optionally ``t`` [s] and ``stop`` (1 or 0), then
optionally a units row (as the toolkit writes its CSV: ``m,m,s,``), then one row a point.
TOML::

    name = "aisle"               # optional
    closed = false               # optional: a loop, planned periodic (no stops)
    period = 24.0                # [s]: a closed path's lap, needed when its points have t
    [[waypoints]]
    x = 0.0                      # [m]
    y = 0.0                      # [m]
    t = 0.0                      # [s], optional: every point or none, increasing from 0
    stop = true                  # optional: the path comes to rest here

The first and last points of an open path are always stops.
"""
from __future__ import annotations

import csv
import io
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from mkrobot.paths.polynomial import PathError

#: The most waypoints a file holds.
MAX_WAYPOINTS = 10000
_COLUMNS = ("x", "y", "t", "stop")
_TOML_KEYS = ("name", "closed", "period", "waypoints")


@dataclass(frozen=True)
class Waypoints:
    """Points to pass through, in order.

    Attributes
    ----------
    x, y : the points [m].
    times : the time of each [s] (the first 0), or None to plan them.
    stops : at each point, whether the path comes to rest there (the ends of an open path
        always do).
    closed : a loop: the path returns to the first point and repeats (periodic).
    name : the path's name.
    """

    x: tuple[float, ...]
    y: tuple[float, ...]
    times: tuple[float, ...] | None = None
    stops: tuple[bool, ...] = ()
    closed: bool = False
    name: str = "path"

    def __post_init__(self):
        n = len(self.x)
        if len(self.y) != n:
            raise PathError("waypoints: x and y must be as many")
        stops = tuple(bool(s) for s in self.stops) if self.stops else (False,) * n
        if len(stops) != n:
            raise PathError("waypoints: one stop flag per point")
        if not self.closed:
            stops = (True,) + stops[1:-1] + (True,) if n > 1 else (True,)
        object.__setattr__(self, "stops", stops)
        minimum = 3 if self.closed else 2
        if n < minimum:
            raise PathError(f"waypoints: {'a closed path' if self.closed else 'a path'} needs "
                            f"at least {minimum} points, got {n}")
        if n > MAX_WAYPOINTS:
            raise PathError(f"waypoints: {n} points, more than {MAX_WAYPOINTS}")
        if self.closed and any(stops):
            raise PathError("waypoints: a closed path takes no stops (plan it open, from a "
                            "stop back to the same point, to stop on it)")
        for i in range(1, n):
            if self.x[i] == self.x[i - 1] and self.y[i] == self.y[i - 1]:
                raise PathError(f"waypoints: point {i} repeats point {i - 1} "
                                f"({self.x[i]:g}, {self.y[i]:g}); put a stop there instead")
        if self.closed and self.x[-1] == self.x[0] and self.y[-1] == self.y[0]:
            raise PathError("waypoints: a closed path returns to its first point by itself; "
                            "leave the last point out")
        if self.times is not None:
            if len(self.times) != n + (1 if self.closed else 0):
                raise PathError("waypoints: t: one time per point" +
                                (" and one more, the lap's end (closed)" if self.closed else ""))
            if self.times[0] != 0:
                raise PathError(f"waypoints: t: the first must be 0, got {self.times[0]:g}")
            for i in range(1, len(self.times)):
                if not self.times[i] > self.times[i - 1]:
                    raise PathError(f"waypoints: t: must increase (point {i}: "
                                    f"{self.times[i]:g} after {self.times[i - 1]:g})")

    @property
    def count(self) -> int:
        """The number of points."""
        return len(self.x)


def _finite(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise PathError(f"{where}: must be a finite number, got {value!r}")
    return float(value)


def waypoints_from_toml(data: dict, label: str) -> Waypoints:
    """Waypoints from a parsed TOML table (see the module's docstring)."""
    unknown = [k for k in data if k not in _TOML_KEYS]
    if unknown:
        raise PathError(f"{label}: {unknown[0]}: unknown key (known: {' '.join(_TOML_KEYS)})")
    points = data.get("waypoints")
    if not isinstance(points, list) or not points:
        raise PathError(f"{label}: waypoints must be a list of [[waypoints]] tables")
    closed = data.get("closed", False)
    if not isinstance(closed, bool):
        raise PathError(f"{label}: closed must be true or false")
    name = data.get("name", Path(label).stem or "path")
    if not isinstance(name, str) or not name.isprintable() or not 0 < len(name) <= 200:
        raise PathError(f"{label}: name must be a short printable string")
    xs, ys, ts, stops = [], [], [], []
    for i, point in enumerate(points):
        where = f"{label}: waypoints[{i}]"
        if not isinstance(point, dict):
            raise PathError(f"{where}: must be a table")
        extra = [k for k in point if k not in _COLUMNS]
        if extra:
            raise PathError(f"{where}: {extra[0]}: unknown key (known: {' '.join(_COLUMNS)})")
        for key in ("x", "y"):
            if key not in point:
                raise PathError(f"{where}: {key}: missing")
        xs.append(_finite(point["x"], f"{where}.x"))
        ys.append(_finite(point["y"], f"{where}.y"))
        if "t" in point:
            ts.append(_finite(point["t"], f"{where}.t"))
        stop = point.get("stop", False)
        if not isinstance(stop, bool):
            raise PathError(f"{where}.stop: must be true or false")
        stops.append(stop)
    if ts and len(ts) != len(points):
        raise PathError(f"{label}: t: give it at every point or at none")
    period = data.get("period")
    if period is not None:
        if not closed or not ts:
            raise PathError(f"{label}: period: only for a closed path with times t")
        ts.append(_finite(period, f"{label}: period"))
    elif closed and ts:
        raise PathError(f"{label}: period: a closed path with times needs the lap's duration "
                        "[s] (when it is back at the first point)")
    try:
        return Waypoints(tuple(xs), tuple(ys), tuple(ts) if ts else None, tuple(stops), closed,
                         name)
    except PathError as exc:
        raise PathError(f"{label}: {exc}") from None


def waypoints_from_csv(text: str, label: str) -> Waypoints:
    """Waypoints from CSV text (see the module's docstring)."""
    rows = [row for row in csv.reader(io.StringIO(text)) if any(c.strip() for c in row)]
    if not rows:
        raise PathError(f"{label}: empty")
    header = [c.strip() for c in rows[0]]
    unknown = [c for c in header if c not in _COLUMNS]
    if unknown or "x" not in header or "y" not in header or len(set(header)) != len(header):
        raise PathError(f"{label}: the header must name x, y and optionally t, stop (got "
                        f"{','.join(header)})")
    body = rows[1:]
    if body and not _numeric(body[0][0] if body[0] else ""):
        body = body[1:]   # the units row
    columns = {name: [] for name in header}
    for number, row in enumerate(body, 1):
        if len(row) != len(header):
            raise PathError(f"{label}: point {number}: {len(row)} values, the header has "
                            f"{len(header)}")
        for name, cell in zip(header, row):
            where = f"{label}: point {number}: {name}"
            try:
                value = float(cell)
            except ValueError:
                raise PathError(f"{where}: not a number: {cell.strip()!r}") from None
            columns[name].append(_finite(value, where))
    if not body:
        raise PathError(f"{label}: no points")
    stops = columns.get("stop")
    if stops is not None and any(s not in (0.0, 1.0) for s in stops):
        raise PathError(f"{label}: stop must be 0 or 1")
    try:
        return Waypoints(tuple(columns["x"]), tuple(columns["y"]),
                         tuple(columns["t"]) if "t" in columns else None,
                         tuple(bool(s) for s in stops) if stops is not None else (),
                         False, Path(label).stem or "path")
    except PathError as exc:
        raise PathError(f"{label}: {exc}") from None


def _numeric(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def load_waypoints(source: str | Path) -> Waypoints:
    """Read waypoints from a ``.csv`` or ``.toml`` file.

    Raises
    ------
    PathError
        One line naming the file (and the point or key) for anything that breaks a rule.
    """
    label = str(source)
    suffix = Path(source).suffix.lower()
    if suffix not in (".csv", ".toml"):
        raise PathError(f"{label}: waypoints must be a .csv or .toml file")
    try:
        text = Path(source).read_bytes().decode("utf-8")
    except OSError as exc:
        raise PathError(f"{label}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise PathError(f"{label}: not UTF-8 text") from None
    if suffix == ".csv":
        return waypoints_from_csv(text, label)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PathError(f"{label}: malformed TOML ({exc})") from None
    except RecursionError:
        raise PathError(f"{label}: malformed TOML (nested too deeply)") from None
    return waypoints_from_toml(data, label)


__all__ = ["Waypoints", "load_waypoints", "waypoints_from_csv", "waypoints_from_toml",
           "MAX_WAYPOINTS"]
