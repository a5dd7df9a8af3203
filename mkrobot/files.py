"""Output files: validated before the work starts, written so that a failure loses nothing.

* :func:`output_file` and :func:`output_dir` check a path given on the command line up front
  (not a directory where a file is meant, an existing parent, a writable and not full
  filesystem) and raise :class:`OutputError` with one line naming the option otherwise.
* :func:`write_atomic` replaces a regular file through a temporary file and a rename; a path
  that exists and is not a regular file (``/dev/null``, a FIFO) is written plainly, never
  replaced.
"""
from __future__ import annotations

import json
import os
import stat
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path


class OutputError(ValueError):
    """An output path that cannot be written; the message names the option and the rule."""


def _probe(folder: Path, label: str) -> None:
    """Create, fill, sync and remove a small file in ``folder``: proves it writable, not full."""
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".mkrobot-probe-")
    except OSError as exc:
        raise OutputError(f"{label}: cannot write in {folder} ({exc.strerror})") from None
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(b"\0" * 4096)
            handle.flush()
            os.fsync(handle.fileno())
    except OSError as exc:
        raise OutputError(f"{label}: cannot write in {folder} ({exc.strerror})") from None
    finally:
        Path(tmp).unlink(missing_ok=True)


@dataclass(frozen=True)
class OutputTarget:
    """A validated destination of one output file.

    Attributes
    ----------
    label : the option and value as the user gave them, for messages (``--json run.json``).
    path : the file, or None for standard output.
    """

    label: str
    path: Path | None

    @property
    def is_stdout(self) -> bool:
        return self.path is None

    @property
    def suffix(self) -> str:
        """The lower-case extension without the dot (``""`` for standard output)."""
        return "" if self.path is None else self.path.suffix.lower().lstrip(".")

    def write(self, data: str | bytes) -> None:
        """Write ``data`` (standard output, a plain write, or an atomic replacement)."""
        if self.path is None:
            if isinstance(data, bytes):
                sys.stdout.buffer.write(data)
            else:
                sys.stdout.write(data)
            sys.stdout.flush()
            return
        try:
            write_atomic(self.path, data)
        except OSError as exc:
            raise OutputError(f"{self.label}: cannot write ({exc.strerror})") from None


def output_file(value: str, option: str, *, allow_stdout: bool = False,
                suffixes: tuple[str, ...] | None = None) -> OutputTarget:
    """Validate ``value`` as the file of ``option``; ``-`` is standard output when allowed.

    Parameters
    ----------
    value : the path as given.
    option : the option's name, for messages (``"--json"``).
    allow_stdout : whether ``-`` means standard output.
    suffixes : allowed extensions (lower case, no dot), or None for any.

    Raises
    ------
    OutputError
        For an empty path, a directory, a missing parent, an unwritable or full place, or an
        extension not in ``suffixes``.
    """
    label = f"{option} {value!r}" if not value or value != value.strip() else f"{option} {value}"
    if value == "-":
        if allow_stdout:
            return OutputTarget(label, None)
        raise OutputError(f"{label}: standard output is not possible here, name a file")
    if not value:
        raise OutputError(f"{label}: empty path")
    path = Path(value)
    if suffixes is not None and path.suffix.lower().lstrip(".") not in suffixes:
        raise OutputError(f"{label}: extension must be one of "
                          f"{', '.join('.' + s for s in suffixes)}")
    if path.is_dir():
        raise OutputError(f"{label}: is a directory, name a file")
    parent = path.parent
    if not parent.is_dir():
        raise OutputError(f"{label}: folder {parent} does not exist")
    if path.exists() and not stat.S_ISREG(path.stat().st_mode):
        if not os.access(path, os.W_OK):
            raise OutputError(f"{label}: not writable")
        return OutputTarget(label, path)
    if path.exists() and not os.access(path, os.W_OK):
        raise OutputError(f"{label}: not writable")
    _probe(parent, label)
    return OutputTarget(label, path)


def output_dir(value: str, option: str) -> Path:
    """Validate ``value`` as the folder of ``option``: an existing writable folder, or a new
    one whose parent exists and is writable (it is not created here).

    Raises
    ------
    OutputError
        For an empty path, a path naming a file, a missing parent, or an unwritable or full
        place.
    """
    label = f"{option} {value!r}" if not value or value != value.strip() else f"{option} {value}"
    if not value:
        raise OutputError(f"{label}: empty path")
    path = Path(value)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{label}: is a file, name a folder")
    if path.is_dir():
        _probe(path, label)
        return path
    if not path.parent.is_dir():
        raise OutputError(f"{label}: folder {path.parent} does not exist")
    _probe(path.parent, label)
    return path


def write_atomic(path: str | Path, data: str | bytes) -> None:
    """Write ``data`` to ``path``.

    A regular file (or a new one) is replaced through a temporary file in the same folder
    and a rename, so a reader sees the old or the new content, never a part. A path that
    exists and is not a regular file (a device, a FIFO) is opened and written plainly.
    """
    path = Path(path)
    mode = "wb" if isinstance(data, bytes) else "w"
    if path.exists() and not stat.S_ISREG(path.stat().st_mode):
        with open(path, mode) as handle:
            handle.write(data)
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as handle:
            handle.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def json_text(obj) -> str:
    """``obj`` as indented JSON with a final newline."""
    return json.dumps(obj, indent=2, sort_keys=False) + "\n"


def write_json(path: str | Path, obj) -> None:
    """Write ``obj`` as indented JSON, atomically."""
    write_atomic(path, json_text(obj))
