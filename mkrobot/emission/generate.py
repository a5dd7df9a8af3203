"""Write the C API into a folder kept by a manifest (``DIR/.mkrobot-generated``).

Only the files the manifest lists are ever replaced, each atomically and the set as a whole
through a journal (see :mod:`mkrobot.emission.manifest`); the staged sources are
syntax-checked with gcc before anything in the folder changes.

A folder without a manifest (for example one written by mkrobot before manifests existed)
is adopted: files whose content equals what would be written are listed in the new
manifest as they are; a file with other content is refused (exit 2 naming it) unless
``force``.
"""
from __future__ import annotations

import shutil
from pathlib import Path
from typing import Callable

from codegen.build import BuildError, run_compiler
from mkrobot import __version__
from mkrobot.emission.capi import SOURCES, generated_files
from mkrobot.emission.manifest import MANIFEST, GenerateError, Report, install
from mkrobot.model import MKModel
from mkrobot.outputs.tracked import AXLE, Output

#: Recorded in the manifest.
GENERATOR = f"mkrobot {__version__}"


def syntax_check(folder: Path, sources: tuple[str, ...] = SOURCES) -> None:
    """Compile each source with ``-fsyntax-only`` and the strict warnings, if gcc exists."""
    if shutil.which("gcc") is None:
        return
    for name in sources:
        run_compiler(["gcc", "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror",
                      "-fsyntax-only", f"-I{folder}", str(folder / name)])


def generate(model: MKModel, out: str | Path, *, force: bool = False, dry_run: bool = False,
             fault: Callable[[str], None] | None = None, output: Output = AXLE,
             gains=None, path=None, estimation=None) -> Report:
    """Write every generated file for ``model`` into ``out`` and update its manifest.

    Parameters
    ----------
    model : the robot.
    output : the tracked output (``mkrobot.outputs``; the paper's axle by default).
    gains : the design's regulator gains (a :class:`~mkrobot.params.Gains`), written into the
        header of an output other than the axle as ``MK_DESIGN_GAINS_*``.
    estimation : a designed estimator (``mkrobot.estimation.design``), written into the
        header as ``MK_EST_CONFIG_*``; None: none.
    out : the folder (created with its parents when missing).
    force : replace generated files edited since, and same-named files the manifest does
        not list.
    dry_run : only check that the update is possible (raise as the update would).
    path : a :class:`~mkrobot.paths.PolynomialPath` whose reference to add
        (``mk_reference.h``, ``mk_reference_f32.c``, ``mk_reference_f64.c``; docs/paths.md),
        or None (the folder as without it, byte for byte).
    fault : test hook, see :func:`mkrobot.emission.manifest.install`.

    Returns
    -------
    Report
        ``paths`` lists every file of the set and the manifest.

    Raises
    ------
    codegen.build.BuildError
        When the generated C does not compile (``out`` is left as it was).
    GenerateError
        For a file that must not be replaced without ``force`` or a failed write (``out`` is
        left as it was, or, after a failure in the middle of the update, completed).
    """
    files, sources = generated_files(model, output, gains, estimation), SOURCES
    if path is not None:
        from mkrobot.paths import c_reference

        files = c_reference.with_reference(files, path, model)
        sources = SOURCES + c_reference.SOURCES
    return install(out, files, generator=GENERATOR, force=force,
                   check=lambda folder: (syntax_check(folder) if path is None
                                         else syntax_check(folder, sources)), dry_run=dry_run,
                   fault=fault)


__all__ = ["BuildError", "GENERATOR", "GenerateError", "MANIFEST", "Report", "generate",
           "syntax_check"]
