"""A whole study: open (or resume) the folder, run the chunks not yet written, merge, summarize,
plot."""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from mkrobot.files import write_atomic, json_text
from mkrobot.progress import bar
from mkrobot.studies.execute import chunk_size_of, chunks, execute
from mkrobot.studies.pairs import paired_comparisons
from mkrobot.studies.results import StudyFolder, summarize, summary_json, summary_markdown
from mkrobot.studies.spec import StudySpec


@dataclass(frozen=True)
class StudyReport:
    """What a study did: runs in all, computed now, resumed, wall time, paths written."""

    runs: int
    computed: int
    resumed: int
    wall_s: float
    summary: dict
    written: tuple[Path, ...]


def run_study(spec: StudySpec, out: Path, workers: int, scheduler: str | None = None,
              source: str = "", plots: bool = True,
              progress: Callable[[str], None] = lambda _: None) -> StudyReport:
    """Run ``spec`` into ``out`` (see :mod:`mkrobot.studies.results` for what is written)."""
    folder = StudyFolder(out, spec, chunk_size_of(spec, workers), source)
    folder.open()
    every = chunks(spec, folder.chunk_size)
    finished = folder.done(every)
    todo = [c for c in every if c[0] not in finished]
    resumed = sum(len(ids) for index, ids in every if index in finished)
    if resumed:
        progress(f"study: resuming, {resumed} of {spec.total_runs} runs already in {out}")
    computed = sum(len(ids) for _, ids in todo)
    start = time.perf_counter()
    with bar(total=computed, desc="study", unit="run") as runs_bar:
        for index, rows in execute(spec, todo, workers, scheduler):
            folder.write_chunk(index, rows)
            runs_bar.update(len(rows))
    wall = time.perf_counter() - start
    table = folder.table(every)
    written = [folder.write_runs(table)]
    groups = summarize(spec, table)
    summary = summary_json(spec, groups, wall, computed, paired_comparisons(spec, table))
    write_atomic(out / "summary.json", json_text(summary))
    write_atomic(out / "summary.md", summary_markdown(spec, groups, summary))
    written += [out / "summary.json", out / "summary.md"]
    if plots:
        from mkrobot.studies.plots import study_plots

        written += study_plots(spec, table, groups, out / "plots")
    return StudyReport(spec.total_runs, computed, resumed, wall, summary, tuple(written))


__all__ = ["run_study", "StudyReport"]
