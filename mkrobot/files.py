"""Output files: validated before the work starts, written so that a failure loses nothing.

* :func:`output_file` and :func:`output_dir` check a path given on the command line up front
  (not a directory where a file is meant, an existing parent, a writable and not full
  filesystem) and raise :class:`OutputError` with one line naming the option otherwise.
* :func:`write_atomic` replaces a regular file through a temporary file in the same folder,
  synced, then renamed over it (a reader, or a crash, sees the old or the new content, never a
  part); the file keeps its permissions, and a symbolic link is written through, not replaced.
  A path that exists and is not a regular file (``/dev/null``, a FIFO, ``/dev/fd/N``) is
  opened and written plainly, never replaced.
* :func:`probe_writable` proves a folder writable and not full by writing a small file in it.
"""
from __future__ import annotations

import json
import os
import stat
import sys
import tempfile
import tomllib
from dataclasses import dataclass
from pathlib import Path

#: Bytes the probe writes: one page, so that a full filesystem refuses it.
PROBE_BYTES = 4096


class OutputError(ValueError):
    """An output path that cannot be written; the message names the option and the rule."""


def probe_writable(folder: str | Path, label: str) -> None:
    """Create, fill, sync and remove a small hidden file in ``folder``.

    Raises
    ------
    OutputError
        ``"{label}: cannot write in {folder} (reason)"`` when the folder is missing,
        read-only, not permitted or full.
    """
    folder = Path(folder)
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".mkrobot-probe-")
    except OSError as exc:
        raise OutputError(f"{label}: cannot write in {folder} ({exc.strerror})") from None
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(b"\0" * PROBE_BYTES)
            handle.flush()
            os.fsync(handle.fileno())
    except OSError as exc:
        raise OutputError(f"{label}: cannot write in {folder} ({exc.strerror})") from None
    finally:
        Path(tmp).unlink(missing_ok=True)


def _label(option: str, value: str) -> str:
    """``--json run.json``; the value quoted when empty or padded with blanks."""
    return f"{option} {value!r}" if not value or value != value.strip() else f"{option} {value}"


def _resolved(path: Path) -> Path:
    """``path`` with symbolic links followed (a dangling link gives its target's path)."""
    return Path(os.path.realpath(path)) if path.is_symlink() else path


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
        """Write ``data`` (standard output, a plain write, or an atomic replacement).

        A FIFO blocks until a reader opens it, as any writer would.

        Raises
        ------
        OutputError
            When the write fails (the file is then left as it was).
        """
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
    label = _label(option, value)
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
    real = _resolved(path)
    _require_folder(real.parent, label)
    if real.exists():
        if not os.access(real, os.W_OK):
            raise OutputError(f"{label}: not writable{_why_not_writable(real)}")
        if not stat.S_ISREG(real.stat().st_mode):
            return OutputTarget(label, path)  # a device or FIFO: written plainly
    probe_writable(real.parent, label)
    return OutputTarget(label, path)


def _require_folder(folder: Path, label: str) -> None:
    if folder.is_dir():
        return
    if folder.exists() or folder.is_symlink():
        raise OutputError(f"{label}: {folder} is not a folder")
    raise OutputError(f"{label}: folder {folder} does not exist")


def _why_not_writable(path: Path) -> str:
    try:
        return " (Read-only file system)" if os.statvfs(path).f_flag & os.ST_RDONLY else ""
    except OSError:
        return ""


def _contains_cwd(path: Path) -> bool:
    """Whether ``path`` is the current folder or one of its ancestors."""
    try:
        real, cwd = path.resolve(), Path.cwd().resolve()
    except OSError:
        return False
    return real == cwd or real in cwd.parents


def output_dir(value: str, option: str, *, own_folder: bool = False) -> Path:
    """Validate ``value`` as the folder of ``option``: an existing writable folder, or a new
    one whose parent exists and is writable (it is not created here).

    Parameters
    ----------
    value : the path as given.
    option : the option's name, for messages (``"--out"``).
    own_folder : refuse the current folder and the folders that contain it (for a folder the
        command fills with files of its own, such as ``generate --out``).

    Raises
    ------
    OutputError
        For an empty path, a path naming a file, a missing parent, an unwritable or full
        place, or (with ``own_folder``) the current folder or one containing it.
    """
    label = _label(option, value)
    if not value:
        raise OutputError(f"{label}: empty path")
    path = Path(value)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{label}: is a file, name a folder")
    if own_folder and _contains_cwd(path):
        raise OutputError(f"{label}: is the current folder or contains it; "
                          "name a folder of its own (e.g. generated)")
    if path.is_dir():
        probe_writable(path, label)
        return path
    _require_folder(path.parent, label)
    probe_writable(path.parent, label)
    return path



def read_toml(path: str | Path, error: type[Exception], label: str | None = None) -> dict:
    """The TOML table in ``path``; unreadable, not UTF-8, malformed or nested too deeply:
    ``error`` with one line naming ``label`` (default the path)."""
    label = str(path) if label is None else label
    try:
        return tomllib.loads(Path(path).read_bytes().decode("utf-8"))
    except OSError as exc:
        raise error(f"{label}: cannot read ({exc.strerror})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise error(f"{label}: malformed TOML ({exc})") from None
    except RecursionError:
        raise error(f"{label}: malformed TOML (nested too deeply)") from None

def write_atomic(path: str | Path, data: str | bytes) -> None:
    """Write ``data`` to ``path``.

    A regular file (or a new one) is replaced through a synced temporary file in the same
    folder and a rename, so a reader sees the old or the new content, never a part; it keeps
    the permissions it had (a new file gets ``0o666`` less the umask). A symbolic link is
    followed and its target replaced. A path that exists and is not a regular file (a
    device, a FIFO) is opened and written plainly.

    Raises
    ------
    OSError
        When the write fails; the temporary file is removed and ``path`` left as it was.
        (A missing folder is created.)
    """
    path = _resolved(Path(path))
    mode = "wb" if isinstance(data, bytes) else "w"
    try:
        info = path.stat()
    except FileNotFoundError:
        info = None
    if info is not None and not stat.S_ISREG(info.st_mode):
        with open(path, mode) as handle:
            handle.write(data)
        return
    if info is not None:
        permissions = stat.S_IMODE(info.st_mode)
    else:
        umask = os.umask(0)
        os.umask(umask)
        permissions = 0o666 & ~umask
        path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp, permissions)
        if info is not None and os.geteuid() == 0:
            try:  # keep the owner where the filesystem allows it
                os.chown(tmp, info.st_uid, info.st_gid)
            except OSError:
                pass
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
