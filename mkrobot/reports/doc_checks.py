"""The numbers and figures the docs quote, recomputed: each quote is rebuilt from a fresh run
and must stand in its page word for word; each figure must be what its command draws.

The tests (``tests/test_results_page.py``) rebuild the quotes of ``docs/results.md`` from
``mkrobot figures``'s tables and from short runs, and the animations of ``docs/animations``;
:func:`check_long_runs` those that need the CVODES closed loops of ``mkrobot derive
--closed-loop`` (a few minutes): results.md's last quotes, the closed-loop table and figure of
``docs/mechanics.md``; :func:`performance_differences` the instruction tables of
``docs/performance.md`` against a bench run (both in ``mkrobot bench``, section ``docs``).
:func:`unquoted_numbers` lists the numbers of a page that no quote covers.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from mkrobot.runtime.compiled import PACKAGE_DIR

RESULTS_PAGE = PACKAGE_DIR.parent / "docs" / "results.md"
#: A number as the pages write it (``1.41e-6``, ``0.815``, ``120``), not part of a word nor
#: an exponent (``m/s^2``).
NUMBER = re.compile(r"(?<![\w.'^])[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?(?![\w'])")


def sci(value: float, digits: int = 3) -> str:
    """``value`` with ``digits`` significant digits as the page writes small numbers:
    ``1.39e-6`` (not ``1.39e-06``)."""
    mantissa, exponent = f"{value:.{digits - 1}e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def g3(value: float) -> str:
    """``value`` as the figures' tables print it (``.3g``)."""
    return f"{value:.3g}"


def parse_table(text: str, numeric: int) -> dict[str, list[str]]:
    """The rows of every Markdown table of ``text`` whose last ``numeric`` cells are values:
    ``{label: [status, *values]}`` (a status may itself hold ``|``, as in ``|s_i|``)."""
    rows = {}
    for line in text.splitlines():
        if not line.startswith("| ") or line.startswith("| run ") or line.startswith("| scenario"):
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        rows[cells[0]] = ["|".join(cells[1:-numeric]).strip(), *cells[-numeric:]]
    return rows


def _range(values, digits: int = 2) -> str:
    return f"{sci(min(values), digits)} to {sci(max(values), digits)}"


def _words(text: str) -> str:
    return " ".join(text.split())


def unquoted_numbers(page: str, quotes, exempt, context: int = 0) -> list[str]:
    """The numbers of ``page`` outside every quote and exempt phrase (each phrase a
    deliberate non-measurement: a figure number, a parameter, a definition); line breaks
    count as spaces. ``context``: each with that many characters of what is left around it."""
    rest = _words(page)
    for phrase in sorted({_words(p) for p in (*quotes, *exempt)}, key=len, reverse=True):
        rest = rest.replace(phrase, " ")
    return [m.group() if not context else rest[max(0, m.start() - context):m.end() + context]
            for m in NUMBER.finditer(rest)]


def missing_quotes(page: str, quotes) -> list[str]:
    """The quotes that do not stand in ``page`` word for word (line breaks count as
    spaces)."""
    text = _words(page)
    return [q for q in quotes if _words(q) not in text]


MECHANICS_FIGURE = PACKAGE_DIR.parent / "docs" / "figures" / "mechanics_closed_loop.png"


MECHANICS_PAGE = PACKAGE_DIR.parent / "docs" / "mechanics.md"
#: The plants of mechanics.md's closed-loop table: its label and the description file.
MECHANICS_PLANTS = (("the print", "paper_printed.toml"),
                    ("only the yaw moment differs", "ablation/printed_sign.toml"),
                    ("only the coupling sign differs", "ablation/printed_moments.toml"),
                    ("the paper's text", "paper.toml"))


def _mechanics_row(label: str, path: str, outcomes, first: bool) -> str:
    """A row of mechanics.md's closed-loop table from the five runs, as the page writes it
    (the table's ``first`` row names the final error)."""
    cells = []
    for k, o in enumerate(outcomes):
        if o.completed:
            cells.append(("final error " if k == 0 and first else "") + f"{sci(o.final_error)} m")
        else:
            cell = ("fails at " if k == 0 else "") + f"{o.t_end:.2f} s"
            if path == "paper.toml":
                cell += f" ({'max error ' if k == 0 else ''}{o.max_error:.2f} m)"
            cells.append(cell)
    return f"| {label} (`{path}`) | " + " | ".join(cells) + " |"


def long_run_quotes(progress=lambda _: None) -> tuple[list[str], bytes, list[str]]:
    """The quotes of results.md's last section that need the CVODES closed loops of the
    paper's controller on the derived plants (a few minutes), the PNG that ``mkrobot derive
    --robot examples/robots/paper.toml --closed-loop --plot F.png`` writes, and the rows of
    mechanics.md's closed-loop table."""
    from mkrobot.model import MKModel
    from mkrobot.model.mechanics import DerivedModel, load_robot
    from mkrobot.model.mechanics.closed_loop import closed_loop_figure, controller_on_plant
    from mkrobot.reports.plots import figure_bytes

    robots = PACKAGE_DIR.parent / "examples" / "robots"
    progress("docs: the paper's controller on the printed model (CVODES, 5 runs)")
    printed = controller_on_plant(MKModel())
    runs = {}
    for label, path in MECHANICS_PLANTS:
        progress(f"docs: the paper's controller on {path} (CVODES, 5 runs)")
        runs[path] = controller_on_plant(DerivedModel(load_robot(robots / path)))
    rows = [_mechanics_row(label, path, runs[path], k == 0)
            for k, (label, path) in enumerate(MECHANICS_PLANTS)]
    text_robot = load_robot(robots / "paper.toml")
    moments, physical = runs["ablation/printed_sign.toml"], runs["paper.toml"]
    figure = figure_bytes(closed_loop_figure(physical, printed,
                                             f"the paper's controller on {text_robot.name}"))
    change = max(abs(a.final_error - b.final_error) for a, b in zip(moments, printed))
    original = [o.t_end for o in physical if o.law == "original"]
    robust = [o.t_end for o in physical if o.law == "robust"]
    if any(o.completed for o in physical) or not all(o.completed for o in moments):
        return ["(the closed loops no longer fail only on the physical plant)"], figure, rows
    return [f"the closed loops change by at most {sci(change, 2)} m in final error",
            f"(at {max(original):.1f} s on the ellipses under the original law, "
            f"{min(robust):.0f}-{max(robust):.1f} s under the robust law)"], figure, rows


#: As :func:`long_run_quotes` writes them in ``docs/results.md`` (checked by ``mkrobot
#: bench``; the tests only check that they stand in the page).
LONG_RUN_QUOTES = (
    "the closed loops change by at most 1.5e-5 m in final error",
    "(at 6.6 s on the ellipses under the original law, 10-11.6 s under the robust law)",
)


def differing_pixels(png: bytes, path: Path) -> int | None:
    """How many pixels of ``png`` differ from the image at ``path`` (None: another size)."""
    import io

    from PIL import Image

    a = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    b = np.asarray(Image.open(path).convert("RGB"))
    return int(np.any(a != b, axis=-1).sum()) if a.shape == b.shape else None


def check_long_runs(progress=lambda _: None, page: Path = RESULTS_PAGE,
                    figure: Path = MECHANICS_FIGURE) -> dict:
    """``{"quotes", "differ", "figure_pixels_differing"}``: the recomputed long-run quotes,
    those that are not what the page says (empty when it is right), and how many pixels of
    the regenerated mechanics figure differ from the checked-in one (0 when it is the same;
    None for another size)."""
    got, png, rows = long_run_quotes(progress)
    mechanics = MECHANICS_PAGE.read_text().splitlines()
    return {"quotes": got,
            "differ": [q for q in got if missing_quotes(page.read_text(), [q])
                       or q not in LONG_RUN_QUOTES],
            "figure": str(figure.relative_to(PACKAGE_DIR.parent)),
            "figure_pixels_differing": differing_pixels(png, figure),
            "mechanics_rows_differing": [r for r in rows if r not in mechanics]}


ANIMATIONS = PACKAGE_DIR.parent / "docs" / "animations"
#: The animations of docs/animations/README.md: file stem, trajectory, law.
ANIMATED = (("fig3_wide_ellipse_original", "wide_ellipse", "original"),
            ("fig4_narrow_ellipse_original", "narrow_ellipse", "original"),
            ("fig5_wide_ellipse_robust", "wide_ellipse", "robust"),
            ("fig6_narrow_ellipse_robust", "narrow_ellipse", "robust"),
            ("fig7_line_robust", "line", "robust"))


def _gif_frames(path: Path) -> list[np.ndarray]:
    from PIL import Image, ImageSequence

    with Image.open(path) as image:
        return [np.asarray(frame.convert("RGB")) for frame in ImageSequence.Iterator(image)]


def animation_differences(folder: Path = ANIMATIONS, progress=lambda _: None,
                          only: tuple[str, ...] | None = None) -> dict[str, int | None]:
    """``{file: differing pixels over all frames}`` of each animation of ``folder`` (or of the
    stems ``only``) against the one ``mkrobot animate --speed 2 --fps 8`` (the folder README's
    command) writes today (None: another frame count or size)."""
    import tempfile

    from mkrobot.reports.animate import AnimationOptions, write_animation
    from mkrobot.reports.metrics import scenario_label
    from mkrobot.simulation.simulate import SimulationOptions, simulate

    found = {}
    with tempfile.TemporaryDirectory() as tmp:
        for stem, trajectory, law in ANIMATED:
            if only is not None and stem not in only:
                continue
            progress(f"docs: animation {stem}.gif")
            result = simulate(SimulationOptions(trajectory, law))
            fresh = Path(tmp) / f"{stem}.gif"
            write_animation(result, fresh, scenario_label(result),
                            AnimationOptions(speed=2.0, fps=8.0), result.params)
            a, b = _gif_frames(fresh), _gif_frames(folder / f"{stem}.gif")
            same_shape = len(a) == len(b) and all(x.shape == y.shape for x, y in zip(a, b))
            found[f"{stem}.gif"] = (int(sum(np.any(x != y, axis=-1).sum() for x, y in zip(a, b)))
                                    if same_shape else None)
    return found


def format_lines(report: dict) -> list[str]:
    """The bench's lines for its ``docs`` section."""
    lines = [f"docs/results.md, quotes of the long closed loops: "
             f"{'as the page says' if not report['differ'] else 'DIFFER'}"]
    lines += [f"  recomputed: {q}" for q in report["differ"]]
    pixels = report["figure_pixels_differing"]
    lines.append(f"{report['figure']}: " + ("what mkrobot derive --closed-loop --plot draws"
                                             if pixels == 0 else f"DIFFERS ({pixels} pixels)"))
    if "mechanics_rows_differing" in report:
        diff = report["mechanics_rows_differing"]
        lines.append("docs/mechanics.md, closed-loop table: "
                     + ("as the page says" if not diff else f"DIFFERS in {len(diff)} rows"))
        lines += [f"  recomputed: {r}" for r in diff]
    for name, pixels in report.get("animations", {}).items():
        lines.append(f"docs/animations/{name}: " + ("what mkrobot animate draws" if pixels == 0
                                                    else f"DIFFERS ({pixels} pixels)"))
    if "performance_differences" in report:
        diff = report["performance_differences"]
        lines.append("docs/performance.md, instruction tables: "
                     + ("as measured" if not diff else f"DIFFER in {len(diff)} cells"))
        lines += [f"  {d}" for d in diff]
    return lines


PERFORMANCE_PAGE = PACKAGE_DIR.parent / "docs" / "performance.md"
#: The columns of the tables of performance.md's first section, as bench names them.
TABLE_COLUMNS = ("mkrobot_api", "mkrobot_kernel", "casadi", "wrenfold", "wrenfold_replay",
                 "symforce", "symforce_replay", "symforce_sympy", "hand")
_FUNCTIONS = {"decoupling": "decoupling", "control (robust)": "control_robust",
              "dynamics": "dynamics", "control (original)": "control_original"}


def performance_tables(page: Path = PERFORMANCE_PAGE) -> dict[str, dict[str, dict[str, int]]]:
    """``{"x86-64 f64" | "M4F f32": {function: {contender: count}}}`` from the two tables of
    the first section of ``page`` (cells ``-`` left out)."""
    section = page.read_text().split("\n## ")[1]
    tables, current = {}, None
    for line in section.splitlines():
        if line.startswith("x86-64, f64, instructions per call"):
            current = tables.setdefault("x86-64 f64", {})
        elif line.startswith("Cortex-M4F, f32, instructions per call"):
            current = tables.setdefault("M4F f32", {})
        elif current is not None and line.startswith("| ") and not line.startswith("| function"):
            cells = [c.strip().strip("*") for c in line.strip().strip("|").split("|")]
            if cells[0] in _FUNCTIONS:
                current[_FUNCTIONS[cells[0]]] = {name: int(v) for name, v in
                                                 zip(TABLE_COLUMNS, cells[1:]) if v != "-"}
    return tables


def performance_differences(peers: dict, page: Path = PERFORMANCE_PAGE) -> list[str]:
    """The cells of performance.md's tables that a bench's ``peers`` result does not give
    (rounded to whole instructions; a contender the run did not measure is not compared)."""
    measured = {"x86-64 f64": {row["function"]: {c: round(row[c]["instructions"])
                                                 for c in TABLE_COLUMNS
                                                 if row.get(c, {}).get("instructions")}
                               for row in peers["table"] if row["precision"] == "f64"},
                "M4F f32": {row["function"]: {c: row[c]["worst"] for c in TABLE_COLUMNS if c in row}
                            for row in peers.get("m4f", {}).get("table", [])}}
    found = []
    for table, rows in performance_tables(page).items():
        for function, cells in rows.items():
            for contender, value in cells.items():
                got = measured[table].get(function, {}).get(contender)
                if got is not None and got != value:
                    found.append(f"{table} {function} {contender}: page {value}, measured {got}")
    return found


def first_second_heading(result) -> tuple[float, float]:
    """``(theta at t = 0, max |theta - pi/2| from t = 1 s on)`` [rad] of a line run."""
    theta = result.theta
    return float(theta[0]), float(np.abs(theta[result.t >= 1.0] - np.pi / 2).max())


__all__ = ["ANIMATED", "ANIMATIONS", "LONG_RUN_QUOTES", "MECHANICS_FIGURE", "PERFORMANCE_PAGE",
           "RESULTS_PAGE", "animation_differences", "check_long_runs", "performance_differences", "performance_tables",
           "differing_pixels", "first_second_heading", "format_lines", "g3", "long_run_quotes",
           "missing_quotes", "parse_table", "sci", "unquoted_numbers"]
