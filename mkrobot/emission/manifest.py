"""A folder of generated files kept by a manifest, updated atomically per file and as a set.

The folder belongs to its user; the tool owns only the files its manifest
``.mkrobot-generated`` lists (JSON: the generator and each file's sha256). An update

1. takes an exclusive lock on the folder (``flock`` on the folder itself: no lock file);
2. completes an earlier update that was interrupted (its journal is still there) and removes
   staging folders left by killed runs (hidden folders named ``.mkrobot-staging-*`` that a
   marker inside them proves ours, :mod:`mkrobot.emission.staging`: only those, nothing
   else). A journal is followed only when it is a regular file whose staging folder is
   proven ours by the identity it records and whose staged files have the hashes it
   records: a journal that fails a check (one a clone or an archive carried in, with a
   link or a folder of the same name) is refused, or with ``force`` dropped, never
   followed;
3. plans, for each file of the new set: *write* (new, or unchanged since the manifest's
   hash), *unchanged* (already the new content, also when the manifest does not list it:
   adopted), or a *conflict* (a file edited since it was written, or one the manifest does
   not list with other content): conflicts stop the update with :class:`GenerateError`
   unless ``force``; a directory in the way stops it always. Files of the old manifest that
   the new set drops are removed if unedited, kept (and no longer listed) if edited;
4. stages the whole new set in ``.mkrobot-staging-XXXX/`` inside the folder (same filesystem,
   so every later rename is atomic; its marker first), synced, and runs ``check`` on it (the
   staged set has the real file names);
5. writes the journal ``.mkrobot-generated.journal`` (old and new manifest, staging folder
   and its identity, removals), then renames each staged file over its target, removes
   obsolete files, renames the new manifest into place, and deletes the journal and the
   staging folder.

The folder is never moved, renamed or missing, a file is always wholly old or wholly new,
and files the manifest does not list are never written, moved or deleted. A kill before the
journal exists leaves the folder as it was (the staging folder is removed by the next run);
a kill after it leaves a mix of old and new files that the next run completes
(roll-forward: the staged set is complete and synced before the journal is written). The
set cannot switch at one rename (the files must keep their names in DIR), so while the
journal is there DIR may hold a mix: every consumer refuses such a folder
(:func:`require_settled`, the CMake and Make fragments). A kill between the creation of a
staging folder and its marker (one system call) leaves an empty folder that is not removed.

For tests, every step calls ``fault(label)``; the environment variable
``MKROBOT_GENERATE_FAULT`` set to ``K`` (or ``raise:K``) kills the process with SIGKILL (or
raises :class:`InjectedFault`) at the K-th step (1-based).
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import os
import re
import shutil
import signal
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping

from mkrobot.emission import staging as staging_folders
from mkrobot.emission.staging import NotOurs
from mkrobot.emission.staging import fsync_dir as _fsync_dir
from mkrobot.emission.staging import write_synced as _write_synced
from mkrobot.files import OutputError

MANIFEST = ".mkrobot-generated"
JOURNAL = ".mkrobot-generated.journal"
STAGING_PREFIX = staging_folders.PREFIX
FAULT_ENV = "MKROBOT_GENERATE_FAULT"
_STAGING_NAME = staging_folders.NAME
_SHA256 = re.compile(r"[0-9a-f]{64}\Z")
_NOTE = ("Written by mkrobot. A run replaces the files listed here (unless edited "
         "since: sha256 differs) and touches no other file in this folder.")


class GenerateError(OutputError):
    """A folder that the update must not or cannot change; the message names the file."""


class InjectedFault(RuntimeError):
    """Raised by the test hook at the requested step."""


@dataclass(frozen=True)
class Report:
    """What an update did.

    Attributes
    ----------
    paths : every file of the set and the manifest, in the folder.
    written : names whose content was replaced or created.
    unchanged : names that already had the new content (left untouched, mtime kept).
    removed : files of the old manifest that the new set drops, removed (they were unedited).
    kept : files of the old manifest that the new set drops, edited since: left in place.
    recovered : whether an interrupted earlier update was completed first.
    cleaned : staging folders of killed runs that were removed.
    """

    paths: list[Path]
    written: tuple[str, ...] = ()
    unchanged: tuple[str, ...] = ()
    removed: tuple[str, ...] = ()
    kept: tuple[str, ...] = ()
    recovered: bool = False
    cleaned: tuple[str, ...] = ()


@dataclass
class _Plan:
    write: list[str] = field(default_factory=list)
    unchanged: list[str] = field(default_factory=list)
    remove: list[str] = field(default_factory=list)
    kept: list[str] = field(default_factory=list)
    conflicts: list[str] = field(default_factory=list)


def sha256(data: bytes) -> str:
    """Hex sha256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


def manifest_text(generator: str, files: Mapping[str, str]) -> str:
    """The manifest: JSON, sorted, no timestamps (deterministic)."""
    return json.dumps({"generator": generator, "note": _NOTE,
                       "files": {name: files[name] for name in sorted(files)}},
                      indent=2) + "\n"


def env_fault() -> Callable[[str], None] | None:
    """The fault hook that ``MKROBOT_GENERATE_FAULT`` asks for, or None."""
    value = os.environ.get(FAULT_ENV, "").strip()
    if not value:
        return None
    mode, _, number = value.rpartition(":")
    at = int(number)
    count = 0

    def fault(label: str) -> None:
        nonlocal count
        count += 1
        if count == at:
            if mode == "raise":
                raise InjectedFault(f"injected fault at step {at} ({label})")
            os.kill(os.getpid(), signal.SIGKILL)

    return fault


def _check_name(name: str) -> str:
    if (not isinstance(name, str) or not name or "/" in name or "\0" in name
            or name in (".", "..") or name.startswith(".mkrobot")):
        raise ValueError(f"not a plain file name: {name!r}")
    return name


def _current_hash(path: Path) -> str | None:
    """sha256 of a regular file (not through a link), None when absent or not regular."""
    try:
        info = path.lstat()
    except FileNotFoundError:
        return None
    if not stat.S_ISREG(info.st_mode):
        return None
    return sha256(path.read_bytes())


def _read_json(path: Path, what: str, force: bool) -> dict | None:
    """The JSON object in the regular file ``path`` (never read through a link); None when
    absent (or malformed, a link or nested too deeply, and ``force``)."""
    if path.is_symlink():
        if force:
            return None
        raise GenerateError(f"{path}: is a symbolic link, not a {what} of mkrobot generate; "
                            "move it away or use --force")
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        if force:
            return None
        raise GenerateError(f"{path}: cannot read the {what} ({reason})") from None
    try:
        data = json.loads(text)
        if not isinstance(data, dict):
            raise ValueError("not a JSON object")
        return data
    except RecursionError:
        if force:
            return None
        raise GenerateError(f"{path}: not a {what} of mkrobot generate (nested too deeply); "
                            "move it away or use --force") from None
    except ValueError as exc:
        if force:
            return None
        raise GenerateError(f"{path}: not a {what} of mkrobot generate ({exc}); move it away "
                            "or use --force") from None


def _hashes(value) -> dict[str, str]:
    """A ``{name: sha256}`` mapping from JSON, validated."""
    if not isinstance(value, dict):
        raise ValueError("'files' must be an object")
    for name, digest in value.items():
        _check_name(name)
        if not isinstance(digest, str) or not _SHA256.match(digest):
            raise ValueError(f"{name}: not a sha256")
    return dict(value)


def read_manifest(folder: Path, force: bool = False) -> dict[str, str]:
    """The manifest's ``{name: sha256}`` ({} when there is none).

    Raises
    ------
    GenerateError
        For a malformed manifest (unless ``force``: then it is ignored).
    """
    path = folder / MANIFEST
    data = _read_json(path, "manifest", force)
    if data is None:
        return {}
    try:
        return _hashes(data.get("files"))
    except ValueError as exc:
        if force:
            return {}
        raise GenerateError(f"{path}: not a manifest of mkrobot generate ({exc}); move it "
                            "away or use --force") from None


class _Folder:
    """One locked update of one folder."""

    def __init__(self, folder: Path, fault: Callable[[str], None] | None):
        self.folder = folder
        self.fault = fault or (lambda label: None)
        self.fd: int | None = None

    def __enter__(self):
        self.fd = os.open(self.folder, os.O_RDONLY | os.O_DIRECTORY)
        fcntl.flock(self.fd, fcntl.LOCK_EX)
        return self

    def __exit__(self, *exc) -> None:
        os.close(self.fd)  # closing releases the lock

    def step(self, label: str) -> None:
        self.fault(label)

    def sync(self) -> None:
        os.fsync(self.fd)

    # -- recovery -----------------------------------------------------------------------
    def _journal(self, journal: dict) -> tuple[str, dict, dict, str]:
        """``(staging, entries, over, generator)`` of a journal, every check passed: the
        staging folder proven ours by the identity recorded, each staged file still there
        the regular file of its recorded hash.

        Raises
        ------
        KeyError, ValueError, NotOurs, OSError
            Naming the check that fails.
        """
        staging = journal["staging"]
        if not (isinstance(staging, str) and _STAGING_NAME.match(staging)):
            raise ValueError("bad staging folder name")
        entries = {key: _hashes(journal[key]) for key in ("target", "previous", "remove")}
        over = journal["over"]
        if not isinstance(over, dict) or not set(over) <= set(entries["target"]) or any(
                v is not None and not (isinstance(v, str) and _SHA256.match(v))
                for v in over.values()):
            raise ValueError("bad 'over'")
        generator = str(journal["generator"])
        recorded = journal["staging_id"]
        if not (isinstance(recorded, list) and len(recorded) == 2
                and all(type(v) is int for v in recorded)):
            raise ValueError("bad 'staging_id'")
        try:
            stage = staging_folders.check_folder(self.folder, staging, recorded)
        except FileNotFoundError:
            raise NotOurs(f"its staging folder {staging} is missing") from None
        for name in over:
            staging_folders.check_staged(stage, name, entries["target"][name])
        return staging, entries, over, generator

    def checked_journal(self, force: bool) -> tuple[str, dict, dict, str] | None:
        """The journal's ``(staging, entries, over, generator)`` (:meth:`_journal`), or None
        when there is none (or, with ``force``, when it fails a check: it is not followed).

        Raises
        ------
        GenerateError
            For a journal that fails a check, naming the check (unless ``force``).
        """
        journal_path = self.folder / JOURNAL
        journal = _read_json(journal_path, "journal", force)
        if journal is None:
            return None
        try:
            return self._journal(journal)
        except (KeyError, ValueError, OSError) as exc:  # NotOurs is a ValueError
            if force:
                return None
            what = f"{exc.args[0]!r} missing" if isinstance(exc, KeyError) else _reason(exc)
            raise GenerateError(f"{journal_path}: not a journal of mkrobot generate ({what}); "
                                "move it away or use --force") from None

    def recover(self, force: bool) -> tuple[bool, list[str]]:
        """Complete an interrupted update; remove staging folders of killed runs."""
        journal_path = self.folder / JOURNAL
        journal = self.checked_journal(force)
        recovered = False
        keep = None
        if journal is not None:
            staging, entries, over, generator = journal
            keep = staging
            self._roll_forward(staging, entries, over, generator)
            recovered = True
        if journal_path.is_symlink() or journal_path.exists():
            journal_path.unlink()
            self.sync()
            self.step("recover:journal-removed")
        cleaned = []
        names = staging_folders.ours(self.folder)
        for name in ([keep] if keep and keep not in names else []) + names:
            shutil.rmtree(self.folder / name)
            if name != keep:
                cleaned.append(name)
        return recovered, cleaned

    def _roll_forward(self, staging: str, entries: dict, over: dict, generator: str) -> None:
        """Redo the renames and removals the journal lists, then place the manifest (every
        staged file checked by :meth:`_journal`)."""
        stage, changes = self.folder / staging, self._rolled(staging, entries, over)
        for name in sorted(n for n in changes if changes[n] is not None):
            os.replace(stage / name, self.folder / name)
            self.step(f"recover:{name}")
        for name in sorted(n for n in changes if changes[n] is None):
            (self.folder / name).unlink()
            self.step(f"recover-remove:{name}")
        self.sync()
        final = _final(entries, lambda name: _current_hash(self.folder / name))
        self._place_manifest(stage, generator, final, "recover:manifest")

    def _rolled(self, staging: str, entries: dict, over: dict) -> dict[str, str | None]:
        """What the roll-forward changes: each file it renames into place (its new sha256)
        or removes (None). A file is replaced only while it is what the journal found: the
        regular file of that hash, or nothing (a link or file that appeared since is kept)."""
        stage, changes = self.folder / staging, {}
        for name in over:
            staged, path = stage / name, self.folder / name
            found = (_current_hash(path) == over[name] if over[name] is not None
                     else not os.path.lexists(path))
            if staged.is_file() and not staged.is_symlink() and found:
                changes[name] = entries["target"][name]
        for name, digest in entries["remove"].items():
            if _current_hash(self.folder / name) == digest:
                changes[name] = None
        return changes

    def after_recovery(self, journal) -> tuple[dict[str, str | None], dict[str, str]]:
        """What :meth:`recover` would make of the folder, changing nothing: the files it
        would change (:meth:`_rolled`) and the manifest it would place."""
        staging, entries, over, _ = journal
        changes = self._rolled(staging, entries, over)
        return changes, _final(entries, lambda name: changes[name] if name in changes
                               else _current_hash(self.folder / name))

    def _place_manifest(self, stage: Path, generator: str, files: dict, label: str) -> None:
        stage.mkdir(exist_ok=True)
        tmp = stage / MANIFEST
        _write_synced(tmp, manifest_text(generator, files).encode())
        os.replace(tmp, self.folder / MANIFEST)
        self.sync()
        self.step(label)

    # -- planning -----------------------------------------------------------------------
    def plan(self, files: dict[str, bytes], old: dict[str, str], force: bool,
             changes: dict[str, str | None] | None = None) -> _Plan:
        """The plan of an update to ``files`` over the manifest ``old``; ``changes``: files
        as a pending recovery would leave them (:meth:`after_recovery`), for a dry run."""
        plan, changes = _Plan(), changes or {}
        for name in sorted(files):
            path = self.folder / name
            new = sha256(files[name])
            if name in changes:
                current = changes[name]
                if current is None:
                    plan.write.append(name)
                elif current == new:
                    plan.unchanged.append(name)
                else:
                    plan.write.append(name)  # the recovered file is the manifest's
                continue
            try:
                info = path.lstat()
            except FileNotFoundError:
                plan.write.append(name)
                continue
            if stat.S_ISDIR(info.st_mode) or not (stat.S_ISREG(info.st_mode)
                                                   or stat.S_ISLNK(info.st_mode)):
                plan.conflicts.append(f"{path}: is not a regular file; move it away")
                continue
            current = _current_hash(path)  # None for a symbolic link
            if current == new:
                plan.unchanged.append(name)
            elif current is not None and current == old.get(name):
                plan.write.append(name)
            elif force:
                plan.write.append(name)
            elif stat.S_ISLNK(info.st_mode):
                plan.conflicts.append(f"{path}: is a symbolic link; --force replaces the link")
            elif name in old:
                plan.conflicts.append(f"{path}: edited since mkrobot generate wrote it "
                                      "(sha256 differs from the manifest); --force replaces it")
            else:
                plan.conflicts.append(f"{path}: exists, not written by mkrobot generate (not "
                                      "in the manifest) and differs; --force replaces it")
        for name in sorted(set(old) - set(files)):
            current = changes[name] if name in changes else _current_hash(self.folder / name)
            if current is None:
                continue
            (plan.remove if current == old[name] else plan.kept).append(name)
        return plan

    # -- the update ---------------------------------------------------------------------
    def update(self, files: dict[str, bytes], generator: str, old: dict, plan: _Plan,
               check: Callable[[Path], None] | None, created: bool) -> None:
        target = {name: sha256(data) for name, data in files.items()}
        stage = staging_folders.create(self.folder)
        journal_placed = False
        try:
            for name in sorted(files):
                _write_synced(stage / name, files[name])
                self.step(f"staged:{name}")
            _write_synced(stage / MANIFEST, manifest_text(generator, target).encode())
            _fsync_dir(stage)
            if check is not None:
                check(stage)
            self.step("checked")
            journal = {"generator": generator, "staging": stage.name,
                       "staging_id": staging_folders.identity(stage), "target": target,
                       "previous": {n: h for n, h in old.items() if n in target},
                       "over": {n: _current_hash(self.folder / n) for n in plan.write},
                       "remove": {n: old[n] for n in plan.remove}}
            tmp = stage / JOURNAL
            _write_synced(tmp, (json.dumps(journal, indent=2, sort_keys=True) + "\n").encode())
            os.replace(tmp, self.folder / JOURNAL)
            journal_placed = True
            self.sync()
            self.step("journal")
        except BaseException:
            if not journal_placed:
                shutil.rmtree(stage, ignore_errors=True)
                if created:
                    _rmdir_if_empty(self.folder)
            raise
        try:
            for name in plan.write:
                os.replace(stage / name, self.folder / name)
                self.step(f"replaced:{name}")
            for name in plan.remove:
                (self.folder / name).unlink(missing_ok=True)
                self.step(f"removed:{name}")
            self.sync()
            os.replace(stage / MANIFEST, self.folder / MANIFEST)
            self.sync()
            self.step("manifest")
            (self.folder / JOURNAL).unlink()
            self.sync()
            self.step("journal-removed")
            shutil.rmtree(stage)
        except InjectedFault:
            raise
        except BaseException as exc:
            # Complete what the journal describes, then report; a kill leaves it to the next run.
            try:
                self.recover(force=False)
            except BaseException:
                raise GenerateError(f"{self.folder}: update interrupted ({_reason(exc)}); the "
                                    "next mkrobot generate completes it") from None
            if isinstance(exc, OSError):
                raise GenerateError(f"{self.folder}: {_reason(exc)} during the update; it was "
                                    "completed") from None
            raise


def require_settled(folder: str | Path) -> None:
    """Refuse a folder whose update is under way or was interrupted: while its journal is
    there, its files may be a mix of the old set and the new one.

    Raises
    ------
    GenerateError
        One line naming the journal and the command that completes the update.
    """
    folder = Path(folder)
    if (folder / JOURNAL).is_symlink() or (folder / JOURNAL).exists():
        raise GenerateError(f"{folder}: an update by mkrobot generate is under way or was "
                            f"interrupted ({JOURNAL} is there), its files may be a mix of old "
                            f"and new; run mkrobot generate --out {folder} to complete it")


def _final(entries: dict, current: Callable[[str], str | None]) -> dict[str, str]:
    """The manifest a roll-forward places, from the files' hashes after it: each file of
    the new set that has its new content, and each edited meanwhile under its old hash
    (still reported as edited)."""
    target, previous, final = entries["target"], entries["previous"], {}
    for name in target:
        digest = current(name)
        if digest is not None and digest == target[name]:
            final[name] = digest
        elif digest is not None and name in previous:
            final[name] = previous[name]
    return final


def _reason(exc: BaseException) -> str:
    return getattr(exc, "strerror", None) or str(exc) or type(exc).__name__


def _rmdir_if_empty(path: Path) -> None:
    try:
        path.rmdir()
    except OSError:
        pass


def install(folder: str | Path, files: Mapping[str, str | bytes], *, generator: str,
            force: bool = False, check: Callable[[Path], None] | None = None,
            dry_run: bool = False, fault: Callable[[str], None] | None = None) -> Report:
    """Make ``folder`` hold ``files`` (name -> content), kept by the manifest.

    Parameters
    ----------
    folder : the folder; created (with its parents) when missing.
    files : the new set, plain names (no ``/``, not starting with ``.mkrobot``).
    generator : recorded in the manifest (``"mkrobot 0.1.0"``).
    force : replace files edited since they were written, or not written by the tool.
    check : called with the staging folder holding the complete new set under the real
        names; an exception from it leaves ``folder`` as it was.
    dry_run : plan only (raise on a conflict); change nothing.
    fault : test hook called after every step with its label (default: from the
        ``MKROBOT_GENERATE_FAULT`` environment variable).

    Raises
    ------
    GenerateError
        For a conflict (naming the file), an unreadable manifest, or a failed write; the
        folder is left as it was.
    """
    folder = Path(folder)
    data = {_check_name(name): value.encode() if isinstance(value, str) else bytes(value)
            for name, value in files.items()}
    paths = [folder / name for name in sorted(data)] + [folder / MANIFEST]
    if folder.is_symlink() and not folder.is_dir() or folder.exists() and not folder.is_dir():
        raise GenerateError(f"{folder}: is not a folder")
    created = not folder.exists()
    if created and dry_run:
        return Report(paths, written=tuple(sorted(data)))
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise GenerateError(f"{folder}: cannot create ({_reason(exc)})") from None
    if fault is None:
        fault = env_fault()
    try:
        with _Folder(folder, fault) as f:
            f.step("locked")
            changes = {}
            if dry_run:
                journal = f.checked_journal(force)
                recovered, cleaned = False, []
                if journal is not None:
                    changes, old = f.after_recovery(journal)
                else:
                    old = read_manifest(folder, force)
            else:
                recovered, cleaned = f.recover(force)
                f.step("recovered")
                old = read_manifest(folder, force)
            plan = f.plan(data, old, force, changes)
            if plan.conflicts:
                more = len(plan.conflicts) - 1
                raise GenerateError(plan.conflicts[0] + (f" (and {more} more)" if more else ""))
            manifest_current = (folder / MANIFEST).is_file() and (folder / MANIFEST).read_bytes() \
                == manifest_text(generator, {n: sha256(d) for n, d in data.items()}).encode()
            if not dry_run and (plan.write or plan.remove or not manifest_current):
                f.update(data, generator, old, plan, check, created)
    except OSError as exc:
        if created:
            _rmdir_if_empty(folder)
        raise GenerateError(f"{folder}: cannot write ({_reason(exc)}); left as it was") from None
    return Report(paths, tuple(plan.write), tuple(plan.unchanged), tuple(plan.remove),
                  tuple(plan.kept), recovered, tuple(cleaned))
