"""A study's results folder: chunks written as they finish (resume), ``runs.parquet``,
``summary.json`` and ``summary.md``.

``DIR/study.json`` names the spec (its digest) whose results the folder holds; a folder with
results of another spec is refused, and a file of ours that exists without that manifest (a
user's ``runs.parquet``) is never overwritten. Nothing else in DIR is touched, and nothing is
written through a link: a symbolic link under a name the study writes (in DIR, ``chunks/``
or ``plots/``) is refused before any work. Each chunk carries the spec's digest and its index
in its parquet metadata; on resume a chunk is kept only when they and its run ids are the
ones it should hold.
"""
from __future__ import annotations

import io
import json
import math
import os
import stat
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

import mkrobot
from mkrobot.files import OutputError, write_atomic
from mkrobot.model import STATE_NAMES
from mkrobot.studies.execute import METRICS
from mkrobot.studies.spec import StudySpec

MANIFEST = "study.json"
CHUNKS = "chunks"
#: Files and folders a study writes in DIR.
OWNED = (MANIFEST, CHUNKS, "runs.parquet", "summary.json", "summary.md", "plots")
#: Keys of a chunk's parquet metadata: the spec's digest and the chunk's index.
DIGEST_KEY, CHUNK_KEY = b"mkrobot.digest", b"mkrobot.chunk"
#: z of a two-sided 95 % interval.
Z95 = 1.959963984540054


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (95 % by default)."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1 + z * z / n
    center = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    lo = 0.0 if successes == 0 else min(p, center - half)    # exact ends, whatever the rounding
    hi = 1.0 if successes == n else max(p, center + half)
    return (max(0.0, lo), min(1.0, hi))


def row_schema(spec: StudySpec) -> pa.Schema:
    """The columns of ``runs.parquet``: ids, the grid point, draws, inputs, metrics."""
    f64, fields = pa.float64(), [pa.field("run_id", pa.int64()), pa.field("point", pa.int64()),
                                 pa.field("replicate", pa.int64())]
    fields += [pa.field(f"point.{key}", pa.string()) for key in point_keys(spec)]
    fields += [pa.field(f"factor.{n}", f64) for n in spec.draws.drawn_parameters]
    fields += [pa.field(f"plant.{n}", f64) for n in spec.draws.drawn_parameters]
    fields += [pa.field(f"delta.{n}", f64) for n in spec.draws.drawn_states]
    fields += [pa.field(f"s0.{n}", f64) for n in STATE_NAMES if n in spec.draws.drawn_states]
    if spec.draws.noise_seed:
        fields.append(pa.field("noise_seed", pa.uint64()))
    for name in METRICS:
        kind = {"completed": pa.bool_(), "failure_kind": pa.string()}.get(name, f64)
        fields.append(pa.field(name, kind))
    fields += [pa.field("failure", pa.string()), pa.field("survived", pa.bool_())]
    return pa.schema(fields)


def point_keys(spec: StudySpec) -> tuple[str, ...]:
    """The keys that vary between grid points (``case`` first)."""
    return (("case",) if spec.cases else ()) + tuple(k for k, _ in spec.axes)


def _text(value) -> str:
    return value if isinstance(value, str) else json.dumps(value, sort_keys=True)


def with_point_columns(spec: StudySpec, rows: list[dict]) -> list[dict]:
    """``rows`` with a ``point.<key>`` text column per varying key."""
    out = []
    for row in rows:
        values = dict(spec.points[row["point"]].values)
        out.append({**row, **{f"point.{k}": _text(values[k]) for k in point_keys(spec)}})
    return out


class StudyFolder:
    """The results folder of one spec (see the module's docstring)."""

    def __init__(self, folder: Path, spec: StudySpec, chunk_size: int, source: str = ""):
        self.folder, self.spec, self.chunk_size = Path(folder), spec, chunk_size
        self.schema = row_schema(spec)
        self.source = source

    @property
    def chunk_dir(self) -> Path:
        return self.folder / CHUNKS

    def chunk_path(self, index: int) -> Path:
        return self.chunk_dir / f"chunk-{index:07d}.parquet"

    def _refuse_links(self, label: str) -> None:
        """OutputError for a symbolic link under a name the study writes."""
        for name in OWNED:
            path = self.folder / name
            if path.is_symlink():
                raise OutputError(f"{label}: {name} is a symbolic link; a study writes its "
                                  "files in DIR itself, not through links: remove it or "
                                  "choose another folder")
            if name in (CHUNKS, "plots") and path.is_dir():
                for entry in os.scandir(path):
                    if entry.is_symlink():
                        raise OutputError(f"{label}: {name}/{entry.name} is a symbolic link; "
                                          "a study writes its files in DIR itself, not "
                                          "through links: remove it or choose another folder")

    def _manifest(self, label: str) -> dict:
        """``study.json``, checked: an object whose chunk_size is an integer >= 1."""
        bad = f"{label}: {MANIFEST} is not a study manifest"
        try:
            data = json.loads(self.folder.joinpath(MANIFEST).read_bytes().decode("utf-8"))
        except (OSError, ValueError, RecursionError):
            raise OutputError(f"{bad}; choose another folder") from None
        if not isinstance(data, dict):
            raise OutputError(f"{bad} (not an object); choose another folder")
        size = data.get("chunk_size")
        if type(size) is not int or size < 1:
            raise OutputError(f"{bad} (chunk_size {size!r}: must be an integer >= 1); "
                              "choose another folder")
        return data

    def check(self) -> bool:
        """Check, changing nothing, that the study can use the folder; whether it holds this
        spec's study (resume: ``chunk_size`` becomes the manifest's).

        Raises
        ------
        OutputError
            When DIR holds another spec's study, a malformed manifest, a file of a study's
            names without the manifest, or a symbolic link under a name the study writes.
        """
        manifest = self.folder / MANIFEST
        label = f"--out {self.folder}"
        self._refuse_links(label)
        if manifest.exists():
            data = self._manifest(label)
            if data.get("digest") != self.spec.digest:
                raise OutputError(f"{label}: holds the results of another spec (digest "
                                  f"{data.get('digest')}, this one {self.spec.digest}); "
                                  "choose another folder")
            if self.spec.chunk_size and data["chunk_size"] != self.spec.chunk_size:
                raise OutputError(f"{label}: {MANIFEST} is not a study manifest (chunk_size "
                                  f"{data['chunk_size']}, the spec's {self.spec.chunk_size}); "
                                  "choose another folder")
            self.chunk_size = data["chunk_size"]
            return True
        for name in OWNED:
            if (self.folder / name).exists():
                raise OutputError(f"{label}: {name} exists and is not a study's "
                                  "(no study.json); choose another folder")
        return False

    def open(self) -> None:
        """Create the folder and its manifest, or check that they are this spec's (raises as
        :meth:`check`)."""
        if self.check():
            return
        manifest = self.folder / MANIFEST
        self.folder.mkdir(parents=True, exist_ok=True)
        self.chunk_dir.mkdir(exist_ok=True)
        write_atomic(manifest, json.dumps({
            "digest": self.spec.digest, "chunk_size": self.chunk_size,
            "total_runs": self.spec.total_runs, "mkrobot_version": mkrobot.__version__,
            "source": self.source, "spec": self.spec.as_dict()}, indent=2, default=str) + "\n")

    def done(self, chunks: list[tuple[int, range]]) -> set[int]:
        """The chunks already written and complete: a regular file whose metadata names this
        spec's digest and its index, and whose run ids are the ones it should hold."""
        finished = set()
        for index, ids in chunks:
            path = self.chunk_path(index)
            try:
                if not stat.S_ISREG(os.lstat(path).st_mode):
                    continue
                metadata = pq.read_schema(path).metadata or {}
                if (metadata.get(DIGEST_KEY) != self.spec.digest.encode()
                        or metadata.get(CHUNK_KEY) != str(index).encode()):
                    continue
                got = pq.read_table(path, columns=["run_id"]).column("run_id").to_pylist()
            except (OSError, pa.ArrowException):
                continue
            if got == list(ids):
                finished.add(index)
        return finished

    def write_chunk(self, index: int, rows: list[dict]) -> None:
        """Write one chunk's rows atomically, with the spec's digest and its index."""
        table = pa.Table.from_pylist(with_point_columns(self.spec, rows), schema=self.schema)
        table = table.replace_schema_metadata({DIGEST_KEY: self.spec.digest.encode(),
                                               CHUNK_KEY: str(index).encode()})
        sink = io.BytesIO()
        pq.write_table(table, sink)
        write_atomic(self.chunk_path(index), sink.getvalue())

    def table(self, chunks: list[tuple[int, range]]) -> pa.Table:
        """Every run, sorted by run id."""
        tables = [pq.read_table(self.chunk_path(i), schema=self.schema).replace_schema_metadata()
                  for i, _ in chunks]
        table = pa.concat_tables(tables) if tables else self.schema.empty_table()
        return table.sort_by("run_id")

    def write_runs(self, table: pa.Table) -> Path:
        """``runs.parquet``, atomically."""
        sink = io.BytesIO()
        pq.write_table(table, sink)
        path = self.folder / "runs.parquet"
        write_atomic(path, sink.getvalue())
        return path


@dataclass(frozen=True)
class GroupSummary:
    """The runs of one grid point."""

    point: dict
    runs: int
    completed: int
    survived: int
    max_error_after_median: float | None
    max_error_after_p95: float | None
    peak_torque_median: float | None
    peak_torque_p95: float | None
    failure_kinds: dict
    rms_torque_median: float | None = None
    rms_torque_p95: float | None = None

    @property
    def survival(self) -> float:
        return self.survived / self.runs if self.runs else 0.0

    def as_dict(self) -> dict:
        return {"point": self.point, "runs": self.runs, "completed": self.completed,
                "survived": self.survived, "survival": self.survival,
                "survival_interval": list(wilson_interval(self.survived, self.runs)),
                "max_error_after_median": self.max_error_after_median,
                "max_error_after_p95": self.max_error_after_p95,
                "peak_torque_median": self.peak_torque_median,
                "peak_torque_p95": self.peak_torque_p95,
                "rms_torque_median": self.rms_torque_median,
                "rms_torque_p95": self.rms_torque_p95, "failure_kinds": self.failure_kinds}


def _quantile(values: np.ndarray, q: float) -> float | None:
    values = values[np.isfinite(values)]
    return float(np.quantile(values, q)) if values.size else None


def summarize(spec: StudySpec, table: pa.Table) -> list[GroupSummary]:
    """Per grid point: counts, survival, and the median and 95th percentile of the max error
    after ``survival_after`` and of the peak torque over the completed runs."""
    names = ["point", "completed", "survived", "max_error_after", "peak_torque", "failure_kind"]
    names += ["rms_torque"] if "rms_torque" in table.column_names else []
    columns = table.select(names).to_pydict()   # only these: up to 1e6 rows
    point = np.array(columns["point"], dtype=int)
    completed = np.array(columns["completed"], dtype=bool)
    survived = np.array(columns["survived"], dtype=bool)
    as_float = lambda name: np.array([np.nan if v is None else v for v in columns[name]],  # noqa: E731
                                     dtype=float)
    error, torque = as_float("max_error_after"), as_float("peak_torque")
    rms = as_float("rms_torque") if "rms_torque" in columns else np.full(len(error), np.nan)
    groups = []
    for p in spec.points:
        mine = point == p.index
        done = mine & completed
        kinds: dict[str, int] = {}
        for kind, here in zip(columns["failure_kind"], mine):
            if here and kind:
                kinds[kind] = kinds.get(kind, 0) + 1
        groups.append(GroupSummary(
            dict(p.values), int(mine.sum()), int(done.sum()), int((mine & survived).sum()),
            _quantile(error[done], 0.5), _quantile(error[done], 0.95),
            _quantile(torque[done], 0.5), _quantile(torque[done], 0.95), dict(sorted(kinds.items())),
            _quantile(rms[done], 0.5), _quantile(rms[done], 0.95)))
    return groups


def summary_json(spec: StudySpec, groups: list[GroupSummary], wall_s: float, computed: int,
                 pairs: list[dict] = ()) -> dict:
    """The pinned layout of ``summary.json`` (plus the spec's title, digest and criterion),
    with the paired comparisons of its cases (``studies.pairs``)."""
    runs = sum(g.runs for g in groups)
    return {"title": spec.title, "digest": spec.digest,
            "survival": {"max_error": spec.survival_max_error, "after": spec.survival_after},
            "groups": [g.as_dict() for g in groups], "pairs": list(pairs), "runs": runs,
            "computed_runs": computed,
            "wall_s": wall_s, "runs_per_s": computed / wall_s if wall_s > 0 else None,
            "mkrobot_version": mkrobot.__version__}


def _fmt(value, digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}g}"


def _point_text(point: dict) -> str:
    return ", ".join(f"{k} {v if isinstance(v, str) else json.dumps(v)}" for k, v in point.items()) or "all runs"


def summary_markdown(spec: StudySpec, groups: list[GroupSummary], summary: dict) -> str:
    """``summary.md``: one table row per grid point."""
    lines = [f"# {spec.title or 'Study'}", "",
             f"{summary['runs']} runs ({summary['computed_runs']} computed now in "
             f"{summary['wall_s']:.1f} s); survival: completed and max error for t > "
             f"{spec.survival_after:g} s below {spec.survival_max_error:g} m. Errors and "
             "torques over the completed runs.", "",
             "| point | runs | completed | survived | survival [95 % CI] | max error after "
             "(median / p95) [m] | peak torque (median / p95) [N m] | RMS torque (median / "
             "p95) [N m] | failures |",
             "|---|---|---|---|---|---|---|---|---|"]
    for g in groups:
        lo, hi = wilson_interval(g.survived, g.runs)
        kinds = ", ".join(f"{k} {v}" for k, v in g.failure_kinds.items()) or "-"
        lines.append(f"| {_point_text(g.point)} | {g.runs} | {g.completed} | {g.survived} | "
                     f"{g.survival:.3f} [{lo:.3f}, {hi:.3f}] | "
                     f"{_fmt(g.max_error_after_median)} / {_fmt(g.max_error_after_p95)} | "
                     f"{_fmt(g.peak_torque_median)} / {_fmt(g.peak_torque_p95)} | "
                     f"{_fmt(g.rms_torque_median)} / {_fmt(g.rms_torque_p95)} | {kinds} |")
    pivot = pivot_markdown(spec, groups)
    if pivot:
        lines += ["", "By case (survived/runs, median max error after, median peak torque):",
                  "", pivot.rstrip("\n")]
    from mkrobot.studies.pairs import pairs_markdown

    paired = pairs_markdown(summary.get("pairs", []))
    if paired:
        lines += ["", "Paired comparisons (the same draws; McNemar's exact test):", "",
                  paired.rstrip("\n")]
    return "\n".join(lines) + "\n"


def pivot_markdown(spec: StudySpec, groups: list[GroupSummary]) -> str:
    """A compact table of a study with cases and a grid: one row per case, one column per
    combination of the grid's values; each cell ``survived/runs, median max error after [m],
    median peak torque [N m]`` (or the failures)."""
    if not spec.cases or not spec.axes:
        return ""
    columns = list(dict.fromkeys(_point_text({k: v for k, v in g.point.items() if k != "case"})
                                 for g in groups))
    cells: dict[str, dict[str, str]] = {}
    for g in groups:
        column = _point_text({k: v for k, v in g.point.items() if k != "case"})
        if g.survived == g.runs:
            mark = "ok"
        elif g.survived:
            mark = "partly"
        else:
            mark = "FAILS"
        text = f"{mark} {g.survived}/{g.runs}"
        if g.completed:
            text += (f", {_fmt(g.max_error_after_median)} m, "
                     f"{_fmt(g.peak_torque_median)} N m")
        if g.failure_kinds:
            text += ", " + ", ".join(f"{k.replace('MK_SIM_', '').replace('MK_ERR_', '')} {v}"
                                     for k, v in g.failure_kinds.items())
        cells.setdefault(g.point["case"], {})[column] = text
    lines = ["| case | " + " | ".join(columns) + " |", "|---|" + "---|" * len(columns)]
    for case, row in cells.items():
        lines.append(f"| {case} | " + " | ".join(row.get(c, "") for c in columns) + " |")
    return "\n".join(lines) + "\n"


__all__ = ["StudyFolder", "pivot_markdown", "GroupSummary", "summarize", "summary_json", "summary_markdown",
           "wilson_interval", "row_schema", "OWNED", "MANIFEST"]
