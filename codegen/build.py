"""Compile C sources with gcc (argument lists, no shell) into objects or shared libraries."""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

WARNINGS = ("-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror")


class BuildError(RuntimeError):
    """The compiler failed; the message carries its command and output."""


@dataclass(frozen=True)
class BuildOptions:
    """Compiler, flags and include folders of a build."""

    compiler: str = "gcc"
    flags: tuple[str, ...] = WARNINGS + ("-O2",)
    include_dirs: tuple[Path, ...] = field(default_factory=tuple)
    libraries: tuple[str, ...] = ("-lm",)


def run_compiler(args: list[str]) -> subprocess.CompletedProcess:
    """Run a compiler command; raise :class:`BuildError` with its output when it fails."""
    if shutil.which(args[0]) is None:
        raise BuildError(f"compiler {args[0]!r} not found on PATH")
    proc = subprocess.run(args, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise BuildError(f"{' '.join(args)}\n{proc.stderr.strip() or proc.stdout.strip()}")
    return proc


def build_shared_library(sources: list[Path], output: Path, options: BuildOptions = BuildOptions()) -> Path:
    """Compile and link ``sources`` into the shared library ``output`` (written atomically)."""
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=output.parent, prefix=f".{output.name}.", suffix=".so")
    os.close(fd)
    try:
        run_compiler([options.compiler, *options.flags, "-shared", "-fPIC",
                      *[f"-I{d}" for d in options.include_dirs],
                      *[str(s) for s in sources], "-o", tmp, *options.libraries])
        os.replace(tmp, output)
    finally:
        Path(tmp).unlink(missing_ok=True)
    return output


def cached_shared_library(sources: list[Path], cache_dir: Path, stem: str,
                          options: BuildOptions = BuildOptions(),
                          before_build: Callable[[], None] | None = None) -> Path:
    """Build ``sources`` once per content and options; later calls return the cached library.
    ``before_build()`` is called when it has to be built."""
    digest = hashlib.sha256()
    for item in (options.compiler, *options.flags, *map(str, options.include_dirs),
                 *options.libraries):
        digest.update(item.encode() + b"\0")
    for src in sorted(map(Path, sources)):
        digest.update(src.name.encode() + b"\0" + src.read_bytes())
    for folder in options.include_dirs:
        for header in sorted(Path(folder).glob("*.h")):
            digest.update(header.name.encode() + b"\0" + header.read_bytes())
    target = Path(cache_dir) / f"{stem}-{digest.hexdigest()[:16]}.so"
    if not target.exists():
        if before_build is not None:
            before_build()
        build_shared_library(sources, target, options)
    return target


def compile_object(source: Path, output: Path, flags: list[str], compiler: str = "gcc") -> Path:
    """Compile one source to an object file."""
    run_compiler([compiler, *flags, "-c", str(source), "-o", str(output)])
    return Path(output)


def build_executable(sources: list[Path], output: Path, options: BuildOptions = BuildOptions()) -> Path:
    """Compile and link ``sources`` into the executable ``output``."""
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    run_compiler([options.compiler, *options.flags, *[f"-I{d}" for d in options.include_dirs],
                  *[str(s) for s in sources], "-o", str(output), *options.libraries])
    return output
