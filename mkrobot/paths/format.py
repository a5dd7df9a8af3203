"""PATH.toml (``format = "mkrobot-path/1"``): reading, validating and writing it.

The file is the piecewise-polynomial reference itself (docs/paths.md)::

    format = "mkrobot-path/1"
    name = "figure_eight"        # optional
    degree = 7                   # of every segment's polynomials
    periodic = false             # optional: repeat beyond the end instead of holding
    [[segments]]
    start = 0.0                  # [s]; the first 0, each the previous start + duration
    duration = 2.5               # [s], > 0
    x = [c0, c1, ...]            # degree + 1 ascending coefficients [m/s^k], tau = t - start
    y = [c0, c1, ...]
"""
from __future__ import annotations

import math
from pathlib import Path

from mkrobot.files import read_toml
from mkrobot.paths.polynomial import PathError, PolynomialPath, make_path

FORMAT = "mkrobot-path/1"
#: The keys of the file and of a segment.
TOP_KEYS = ("format", "name", "degree", "periodic", "segments")
SEGMENT_KEYS = ("start", "duration", "x", "y")
#: The most segments a path holds (the C reference's search is bounded by its log2).
MAX_SEGMENTS = 65535
#: The highest degree accepted.
MAX_DEGREE = 15
#: How far a start may be from the previous start + duration [relative to max(1, t)].
START_TOLERANCE = 1e-9


def _number(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise PathError(f"{where}: must be a finite number, got {value!r}")
    return float(value)


def path_from_dict(data, label: str = "path") -> PolynomialPath:
    """A :class:`PolynomialPath` from the parsed file (or a run's JSON record of it).

    Raises
    ------
    PathError
        One line naming ``label``, the key or the segment, and the rule.
    """
    if not isinstance(data, dict):
        raise PathError(f"{label}: must be a table of {FORMAT}")
    unknown = [k for k in data if k not in TOP_KEYS]
    if unknown:
        raise PathError(f"{label}: {unknown[0]}: unknown key (known: {' '.join(TOP_KEYS)})")
    if data.get("format") != FORMAT:
        raise PathError(f"{label}: format must be {FORMAT!r}, got {data.get('format')!r}")
    name = data.get("name", "path")
    if not isinstance(name, str) or not name or len(name) > 200 or not name.isprintable():
        raise PathError(f"{label}: name must be a short printable string")
    degree = data.get("degree")
    if isinstance(degree, bool) or not isinstance(degree, int) or not 3 <= degree <= MAX_DEGREE:
        raise PathError(f"{label}: degree must be an integer from 3 to {MAX_DEGREE} (the "
                        f"controller needs three derivatives), got {degree!r}")
    periodic = data.get("periodic", False)
    if not isinstance(periodic, bool):
        raise PathError(f"{label}: periodic must be true or false")
    segments = data.get("segments")
    if not isinstance(segments, list) or not segments:
        raise PathError(f"{label}: segments must be a list of at least one [[segments]] table")
    if len(segments) > MAX_SEGMENTS:
        raise PathError(f"{label}: {len(segments)} segments, more than {MAX_SEGMENTS}")
    starts, durations, xs, ys = [], [], [], []
    for i, seg in enumerate(segments):
        where = f"{label}: segments[{i}]"
        if not isinstance(seg, dict):
            raise PathError(f"{where}: must be a table")
        missing = [k for k in SEGMENT_KEYS if k not in seg]
        extra = [k for k in seg if k not in SEGMENT_KEYS]
        if missing or extra:
            raise PathError(f"{where}: {(missing or extra)[0]}: "
                            f"{'missing' if missing else 'unknown key'} (keys: "
                            f"{' '.join(SEGMENT_KEYS)})")
        start = _number(seg["start"], f"{where}.start")
        duration = _number(seg["duration"], f"{where}.duration")
        if not duration > 0:
            raise PathError(f"{where}.duration: must be positive, got {duration!r}")
        expected = 0.0 if i == 0 else starts[-1] + durations[-1]
        if abs(start - expected) > START_TOLERANCE * max(1.0, abs(expected)):
            raise PathError(f"{where}.start: must be {expected!r} (the "
                            f"{'first is 0' if i == 0 else 'previous start + duration'}), "
                            f"got {start!r}")
        rows = []
        for axis in ("x", "y"):
            row = seg[axis]
            if not isinstance(row, list) or len(row) != degree + 1:
                raise PathError(f"{where}.{axis}: must be a list of degree + 1 = {degree + 1} "
                                "numbers")
            rows.append([_number(c, f"{where}.{axis}[{k}]") for k, c in enumerate(row)])
        starts.append(start)
        durations.append(duration)
        xs.append(rows[0])
        ys.append(rows[1])
    if not math.isfinite(starts[-1] + durations[-1]):
        raise PathError(f"{label}: the path's duration is not finite")
    return make_path(name, starts, durations, xs, ys, degree, periodic)


def path_to_dict(path: PolynomialPath) -> dict:
    """The file's content of ``path`` (JSON- and TOML-ready; :func:`path_from_dict` inverts
    it exactly)."""
    data = {"format": FORMAT, "name": path.name, "degree": path.degree}
    if path.periodic:
        data["periodic"] = True
    data["segments"] = [{"start": s, "duration": d, "x": list(x), "y": list(y)}
                        for s, d, x, y in zip(path.starts, path.durations, path.x, path.y)]
    return data


def _toml_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def path_toml(path: PolynomialPath, comment: str = "") -> str:
    """``path`` as PATH.toml text (every number as Python's shortest exact repr, so reading
    it back gives the same doubles)."""
    lines = [f"# {line}" if line else "#" for line in comment.splitlines()]
    lines += [f"format = {_toml_string(FORMAT)}", f"name = {_toml_string(path.name)}",
              f"degree = {path.degree}"]
    if path.periodic:
        lines.append("periodic = true")
    for s, d, x, y in zip(path.starts, path.durations, path.x, path.y):
        lines += ["", "[[segments]]", f"start = {s!r}", f"duration = {d!r}",
                  f"x = [{', '.join(repr(c) for c in x)}]",
                  f"y = [{', '.join(repr(c) for c in y)}]"]
    return "\n".join(lines) + "\n"


def load_path(source: str | Path) -> PolynomialPath:
    """Read a PATH.toml into a :class:`PolynomialPath` (a :class:`Trajectory`).

    Raises
    ------
    PathError
        One line naming the file: unreadable, malformed TOML, or a rule broken.
    """
    label = str(source)
    return path_from_dict(read_toml(source, PathError, label), label)


__all__ = ["FORMAT", "MAX_SEGMENTS", "load_path", "path_from_dict", "path_to_dict",
           "path_toml", "PathError"]
