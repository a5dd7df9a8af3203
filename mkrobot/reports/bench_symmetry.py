"""``mkrobot bench`` section ``broken_symmetry``: what a model without the paper's symmetry
costs against the paper's, through the same emission.

The broken-symmetry model is :class:`~mkrobot.model.lateral.LateralOffsetModel` (M11 != M22,
M13 != M23: one dense 3x3 block, both columns of the input map divided by its denominator).
Its ``generated/`` is written to a temporary folder and built into the benchmark harness beside
the checked-in one; every entry is checked against its own model's plain derivation before it is
counted (callgrind instructions per call, x86-64, -O2, sin/cos included). The figure tracked is
the ratio of the control step (``mk_control``, robust law) to the paper's, against
:data:`TARGET`.
"""
from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Callable

from mkrobot.emission.exports import reference_functions
from mkrobot.emission.generate import generate
from mkrobot.model import MKModel
from mkrobot.model.lateral import LateralOffsetModel
from mkrobot.reports.peers import generated as ours, harness
from mkrobot.runtime.compiled import DEFAULT_GENERATED

#: The control step of a broken-symmetry model may cost at most this times the paper's.
TARGET = 1.3


def _counts(model, generated: Path, folder: Path) -> tuple[dict[str, float], list[str]]:
    """Instructions per call of mkrobot's API and kernel entries for ``model`` whose C is in
    ``generated``, and the entries that disagree with its plain derivation (not counted)."""
    sources = [ours.write_sources(model, folder, generated)]
    exe, entries = harness.build(folder, sources, generated)
    rows = harness.input_rows()
    rows_file = harness.write_rows(rows, folder / "rows.txt")
    agreements = harness.check(exe, rows_file, entries,
                               harness.reference_outputs(reference_functions(model), rows))
    good = [a.entry for a in agreements if a.agrees]
    counted = harness.callgrind_instructions(exe, rows_file, [e.symbol for e in good])
    by_entry = {f"{e.contender} {e.function} {e.precision}": counted.get(e.symbol)
                for e in good}
    return by_entry, [a.entry.symbol for a in agreements if not a.agrees]


def run(progress: Callable[[str], None] = lambda _: None, model=None) -> dict:
    """The section's JSON-ready dictionary (``model``: the broken-symmetry model, default
    :class:`LateralOffsetModel`)."""
    model = LateralOffsetModel() if model is None else model
    progress("bench: a broken-symmetry model (lateral offset) against the paper's, callgrind")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        generate(model, folder / "generated")
        (folder / "paper").mkdir()
        (folder / "broken").mkdir()
        paper, paper_bad = _counts(MKModel(), DEFAULT_GENERATED, folder / "paper")
        broken, broken_bad = _counts(model, folder / "generated", folder / "broken")
    rows = []
    for key in sorted(paper):
        mine, theirs = broken.get(key), paper[key]
        rows.append({"entry": key, "paper": theirs, "broken_symmetry": mine,
                     "ratio": mine / theirs if mine and theirs else None})
    step = {p: next((r["ratio"] for r in rows
                     if r["entry"] == f"{ours.API} control_robust {p}"), None)
            for p in ("f64", "f32")}
    return {"model": model.description(), "target": TARGET, "control_step_ratio": step,
            "meets_target": {p: r is not None and r <= TARGET for p, r in step.items()},
            "rows": rows, "disagreeing": paper_bad + broken_bad}


def format_lines(result: dict) -> list[str]:
    """The printed table of the section."""
    lines = [f"broken symmetry (lateral offset: M11 != M22) against the paper's model, "
             f"instructions per call (callgrind); target: control step <= {result['target']}x",
             f"{'entry':<40}{'paper':>10}{'broken':>10}{'ratio':>8}"]
    for row in result["rows"]:
        fmt = lambda v, s: format(v, s) if v is not None else "-"  # noqa: E731
        lines.append(f"{row['entry']:<40}{fmt(row['paper'], '.0f'):>10}"
                     f"{fmt(row['broken_symmetry'], '.0f'):>10}{fmt(row['ratio'], '.3f'):>8}")
    for p, ratio in result["control_step_ratio"].items():
        verdict = "meets" if result["meets_target"][p] else "MISSES"
        lines.append(f"control step {p} (mk_control, robust): {ratio:.3f}x, {verdict} the "
                     f"{result['target']}x target" if ratio is not None
                     else f"control step {p}: not measured")
    lines += [f"DISAGREES with the reference (not counted): {s}" for s in result["disagreeing"]]
    return lines
