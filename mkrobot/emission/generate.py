"""Write ``generated/`` atomically: a temporary folder, checked, then renamed into place."""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from codegen.build import BuildError, run_compiler
from mkrobot.emission.capi import SOURCES, generated_files
from mkrobot.model import MKModel


def syntax_check(folder: Path) -> None:
    """Compile each source with ``-fsyntax-only`` and the strict warnings, if gcc exists."""
    if shutil.which("gcc") is None:
        return
    for name in SOURCES:
        run_compiler(["gcc", "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror",
                      "-fsyntax-only", f"-I{folder}", str(folder / name)])


def generate(model: MKModel, out: str | Path) -> list[Path]:
    """Write every generated file for ``model`` into ``out``, replacing it whole.

    Nothing in ``out`` changes unless all files were written and compile.

    Raises
    ------
    codegen.build.BuildError
        When the generated C does not compile (``out`` is left as it was).
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    files = generated_files(model)
    staging = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.new-"))
    try:
        staging.chmod(0o755)
        for name, text in files.items():
            (staging / name).write_text(text)
        syntax_check(staging)
        if out.exists():
            retired = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.old-"))
            retired.rmdir()
            out.rename(retired)
            staging.rename(out)
            shutil.rmtree(retired)
        else:
            staging.rename(out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return [out / name for name in files]


__all__ = ["BuildError", "generate", "syntax_check"]
