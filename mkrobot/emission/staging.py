"""Staging folders of :mod:`mkrobot.emission.manifest`, and the proof that one is ours.

A folder's update stages its files in ``DIR/.mkrobot-staging-XXXXXXXX/`` and records that
folder's identity (device and inode) in the journal; right after creating it, it writes
the same identity into a marker file inside it. A folder named like a staging folder is
*ours* only when it is a real directory (not a symbolic link) directly in DIR, on DIR's
filesystem, owned by this user, and its identity is the one recorded (in the journal, or
in its own marker). A clone or an archive can carry such names, links, markers and
journals, but not the inode a run of this machine was given: what is not proven ours is
never followed, moved from or deleted.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import stat
import tempfile
from pathlib import Path

PREFIX = ".mkrobot-staging-"
#: The marker file inside a staging folder.
MARKER = ".mkrobot-staging"
#: Names ``tempfile.mkdtemp`` gives with PREFIX: eight of [a-z0-9_].
NAME = re.compile(r"\.mkrobot-staging-[a-z0-9_]{8}\Z")


class NotOurs(ValueError):
    """A staging folder or staged file that is not what an update of this folder made."""


def identity(path: Path) -> list[int]:
    """``[st_dev, st_ino]`` of ``path`` itself (not through a link)."""
    info = os.lstat(path)
    return [info.st_dev, info.st_ino]


def _marker_text(ident: list[int]) -> bytes:
    return json.dumps({"mkrobot": "staging", "identity": ident}).encode()


def write_synced(path: Path, data: bytes) -> None:
    """Create (or truncate) ``path`` with ``data``, mode 0o666 less the umask, synced."""
    umask = os.umask(0)
    os.umask(umask)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666 & ~umask)
    with os.fdopen(fd, "wb") as handle:
        handle.write(data)
        handle.flush()
        os.fsync(handle.fileno())


def fsync_dir(path: Path) -> None:
    """Sync the folder ``path`` (its entries)."""
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def create(folder: Path) -> Path:
    """A new staging folder in ``folder`` with its marker, synced; on a failure, none."""
    stage = Path(tempfile.mkdtemp(dir=folder, prefix=PREFIX))
    try:
        write_synced(stage / MARKER, _marker_text(identity(stage)))
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    return stage


def check_folder(folder: Path, name: str, recorded=None) -> Path:
    """The staging folder ``folder/name``, proven ours: by ``recorded`` (the journal's
    ``[st_dev, st_ino]``) when given, else by its marker.

    Raises
    ------
    NotOurs
        Naming what fails: a link, not a folder, another owner or filesystem, another
        identity (a folder that was copied, cloned or unpacked), or no marker.
    FileNotFoundError
        When it does not exist.
    """
    if not (isinstance(name, str) and NAME.match(name)):
        raise NotOurs(f"{name!r} is not a staging folder's name")
    path = folder / name
    info = os.lstat(path)
    if stat.S_ISLNK(info.st_mode):
        raise NotOurs(f"its staging folder {name} is a symbolic link")
    if not stat.S_ISDIR(info.st_mode):
        raise NotOurs(f"its staging folder {name} is not a folder")
    if info.st_uid != os.geteuid() or info.st_dev != os.lstat(folder).st_dev:
        raise NotOurs(f"its staging folder {name} belongs to another user or filesystem")
    ident = [info.st_dev, info.st_ino]
    if recorded is not None:
        if recorded != ident:
            raise NotOurs(f"its staging folder {name} was not made by an update of this "
                          "folder (copied, cloned or unpacked)")
        return path
    try:
        marker = os.lstat(path / MARKER)
        text = (path / MARKER).read_bytes() if stat.S_ISREG(marker.st_mode) else b""
    except FileNotFoundError:
        text = b""
    if text != _marker_text(ident):
        raise NotOurs(f"{name} has no marker of this folder's updates")
    return path


def check_staged(stage: Path, name: str, digest: str) -> bool:
    """Whether the staged file ``stage/name`` is still there (False: already moved); True
    only for a regular file whose sha256 is ``digest``.

    Raises
    ------
    NotOurs
        For a link, a non-regular file, or other content.
    """
    path = stage / name
    try:
        info = os.lstat(path)
    except FileNotFoundError:
        return False
    if not stat.S_ISREG(info.st_mode):
        raise NotOurs(f"staged {name} is not a regular file")
    if hashlib.sha256(path.read_bytes()).hexdigest() != digest:
        raise NotOurs(f"staged {name} differs from the file it records")
    return True


def ours(folder: Path) -> list[str]:
    """The staging folders in ``folder`` that their markers prove ours, sorted."""
    names = []
    for entry in os.scandir(folder):
        if NAME.match(entry.name):
            try:
                check_folder(folder, entry.name)
            except (NotOurs, OSError):
                continue
            names.append(entry.name)
    return sorted(names)
