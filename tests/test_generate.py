"""generate --out DIR: the manifest, foreign files kept, edited files refused, and an update
that a kill at any step leaves wholly old or wholly new per file (completed by the next run)."""
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from codegen.build import BuildError
from mkrobot.emission import generate as gen
from mkrobot.emission.capi import generated_files
from mkrobot.emission.generate import GENERATOR, generate
from mkrobot.emission.manifest import (JOURNAL, MANIFEST, GenerateError, InjectedFault,
                                       install, manifest_text, sha256)
from mkrobot.model import MKModel
from mkrobot.params import RobotParams
from mkrobot.runtime import compiled

OLD = generated_files(MKModel())
NEW_PARAMS = RobotParams(R=0.3)
NEW = generated_files(MKModel(NEW_PARAMS))
#: A third set: an update after an interrupted one must not mistake the interrupted update's
#: new files for user edits.
THIRD_PARAMS = RobotParams(R=0.35)
THIRD = generated_files(MKModel(THIRD_PARAMS))
STAGING = re.compile(r"\.mkrobot-staging-[a-z0-9_]{8}\Z")
#: Files a user keeps beside the generated ones (relative path -> bytes).
FOREIGN = {"main.c": b"int main(void) { return 0; }\n", ".git/HEAD": b"ref: refs/heads/main\n",
           ".git/objects/ab/cdef": b"\x00\x01blob", "notes/todo.txt": b"calibrate wheels\n"}


def manifest_of(files):
    return manifest_text(GENERATOR, {n: sha256(t.encode()) for n, t in files.items()})


def tree(folder):
    """Every regular file under ``folder`` (relative path -> (bytes, inode, mtime_ns))."""
    out = {}
    for path in sorted(Path(folder).rglob("*")):
        if path.is_file() and not path.is_symlink():
            st = path.stat()
            out[str(path.relative_to(folder))] = (path.read_bytes(), st.st_ino, st.st_mtime_ns)
    return out


def put(folder, files):
    for rel, data in files.items():
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        (folder / rel).write_bytes(data)


def assert_complete(folder, files, foreign=FOREIGN):
    """``folder`` holds exactly ``files``, their manifest and ``foreign``; nothing staged."""
    names = {p.name for p in folder.iterdir()}
    top_foreign = {rel.split("/")[0] for rel in foreign}
    assert names == set(files) | {MANIFEST} | top_foreign, names
    for name, text in files.items():
        assert (folder / name).read_text() == text, name
    assert (folder / MANIFEST).read_text() == manifest_of(files)
    for rel, data in foreign.items():
        assert (folder / rel).read_bytes() == data, rel


def assert_old_or_new(folder, foreign=FOREIGN):
    """After a kill: the folder exists, each file is wholly old or wholly new, the manifest
    is old or new (new only once every file is new), foreign files are intact, and nothing
    but our own journal and staging folders was added."""
    assert folder.is_dir()
    states = {}
    for name in OLD:
        data = (folder / name).read_text()
        assert data in (OLD[name], NEW[name]), f"{name} is neither old nor new"
        states[name] = "new" if data == NEW[name] and data != OLD[name] else "old"
    manifest = (folder / MANIFEST).read_text()
    assert manifest in (manifest_of(OLD), manifest_of(NEW))
    if manifest == manifest_of(NEW):
        assert all(NEW[n] == (folder / n).read_text() for n in NEW)
    for rel, data in foreign.items():
        assert (folder / rel).read_bytes() == data, rel
    top_foreign = {rel.split("/")[0] for rel in foreign}
    extra = {p.name for p in folder.iterdir()} - set(OLD) - {MANIFEST} - top_foreign
    assert all(name == JOURNAL or STAGING.match(name) for name in extra), extra
    return states


@pytest.fixture
def old_folder(tmp_path):
    """A folder with the paper's generated set, its manifest and foreign files."""
    folder = tmp_path / "g"
    generate(MKModel(), folder)
    put(folder, FOREIGN)
    return folder


# -- the manifest and what is touched -----------------------------------------------------

def test_new_folder_filled_with_a_deterministic_manifest(tmp_path):
    report = generate(MKModel(), tmp_path / "a" / "g")
    assert_complete(tmp_path / "a" / "g", OLD, foreign={})
    data = json.loads((tmp_path / "a" / "g" / MANIFEST).read_text())
    assert data["generator"] == GENERATOR
    assert data["files"] == {n: sha256((tmp_path / "a" / "g" / n).read_bytes()) for n in OLD}
    assert sorted(report.written) == sorted(OLD) and [p.name for p in report.paths][-1] == MANIFEST
    generate(MKModel(), tmp_path / "b")
    first = (tmp_path / "a" / "g" / MANIFEST).read_bytes()
    assert (tmp_path / "b" / MANIFEST).read_bytes() == first


def test_empty_folder_filled(tmp_path):
    (tmp_path / "g").mkdir()
    generate(MKModel(), tmp_path / "g")
    assert_complete(tmp_path / "g", OLD, foreign={})


def test_unchanged_rerun_touches_nothing(old_folder):
    before = tree(old_folder)
    report = generate(MKModel(), old_folder)
    assert report.written == () and sorted(report.unchanged) == sorted(OLD)
    assert tree(old_folder) == before


def test_update_replaces_only_the_manifests_files(old_folder):
    before = tree(old_folder)
    report = generate(MKModel(NEW_PARAMS), old_folder)
    assert_complete(old_folder, NEW)
    after = tree(old_folder)
    for rel in FOREIGN:
        assert after[rel] == before[rel], rel  # same bytes, inode and mtime
    changed = {n for n in NEW if NEW[n] != OLD[n]}
    # the files that carry the parameters: the header, the six sources (controller, extended
    # law, estimator), the fused step
    assert set(report.written) == changed and len(changed) == 8
    for name in set(NEW) - changed:
        assert after[name] == before[name], name  # unchanged files are not rewritten


def test_edited_file_refused_without_force_and_replaced_with_it(old_folder):
    edited = old_folder / "mk_controller_f64.c"
    edited.write_text(OLD["mk_controller_f64.c"] + "/* my tweak */\n")
    before = tree(old_folder)
    with pytest.raises(GenerateError, match=r"mk_controller_f64\.c: edited since .*--force"):
        generate(MKModel(NEW_PARAMS), old_folder)
    assert tree(old_folder) == before  # not one file changed, nothing staged
    generate(MKModel(NEW_PARAMS), old_folder, force=True)
    assert_complete(old_folder, NEW)


def test_edited_file_with_the_new_content_is_accepted(old_folder):
    (old_folder / "mk_controller.h").write_text(NEW["mk_controller.h"])
    generate(MKModel(NEW_PARAMS), old_folder)
    assert_complete(old_folder, NEW)


def test_folder_without_manifest_adopts_equal_files_and_refuses_others(tmp_path):
    folder = tmp_path / "g"
    put(folder, {n: t.encode() for n, t in OLD.items()})  # as written before manifests
    put(folder, FOREIGN)
    before = tree(folder)
    report = generate(MKModel(), folder)
    assert sorted(report.unchanged) == sorted(OLD) and report.written == ()
    assert_complete(folder, OLD)
    assert {k: v for k, v in tree(folder).items() if k != MANIFEST} == before
    (folder / MANIFEST).unlink()
    with pytest.raises(GenerateError, match=r"mk_controller\.h: exists, not written by mkrobot"):
        generate(MKModel(NEW_PARAMS), folder)
    assert not (folder / MANIFEST).exists()
    generate(MKModel(NEW_PARAMS), folder, force=True)
    assert_complete(folder, NEW)


def test_obsolete_files_removed_when_unedited_kept_when_edited(old_folder):
    extra = {"mk_old.c": "/* an old generated file */\n", "mk_old2.c": "/* another */\n"}
    put(old_folder, {n: t.encode() for n, t in extra.items()})
    (old_folder / MANIFEST).write_text(manifest_of({**OLD, **extra}))
    (old_folder / "mk_old2.c").write_text("/* edited by the user */\n")
    report = generate(MKModel(), old_folder)
    assert report.removed == ("mk_old.c",) and report.kept == ("mk_old2.c",)
    assert not (old_folder / "mk_old.c").exists()
    assert (old_folder / "mk_old2.c").read_text() == "/* edited by the user */\n"
    assert_complete(old_folder, OLD,
                    foreign={**FOREIGN, "mk_old2.c": b"/* edited by the user */\n"})


def test_directory_in_place_of_a_generated_file_refused_even_with_force(old_folder):
    (old_folder / "mk_controller.h").unlink()
    (old_folder / "mk_controller.h").mkdir()
    before = tree(old_folder)
    for force in (False, True):
        with pytest.raises(GenerateError, match="mk_controller.h: is not a regular file"):
            generate(MKModel(NEW_PARAMS), old_folder, force=force)
        assert tree(old_folder) == before


def test_symbolic_link_refused_without_force_and_only_the_link_replaced_with_it(old_folder):
    target = old_folder.parent / "elsewhere.h"
    target.write_text("/* the user's header */\n")
    (old_folder / "mk_controller.h").unlink()
    (old_folder / "mk_controller.h").symlink_to(target)
    with pytest.raises(GenerateError, match="symbolic link"):
        generate(MKModel(NEW_PARAMS), old_folder)
    generate(MKModel(NEW_PARAMS), old_folder, force=True)
    assert not (old_folder / "mk_controller.h").is_symlink()
    assert target.read_text() == "/* the user's header */\n"
    assert_complete(old_folder, NEW)


@pytest.mark.parametrize("text", ["not json", "[1, 2]", '{"files": {"../x": "00"}}',
                                  '{"files": {"mk_controller.h": "short"}}'])
def test_malformed_manifest_refused_unless_forced(old_folder, text):
    (old_folder / MANIFEST).write_text(text)
    before = tree(old_folder)
    with pytest.raises(GenerateError, match=r"\.mkrobot-generated: not a manifest"):
        generate(MKModel(NEW_PARAMS), old_folder)
    assert tree(old_folder) == before
    generate(MKModel(NEW_PARAMS), old_folder, force=True)
    assert_complete(old_folder, NEW)


def test_build_error_leaves_folder_untouched_and_creates_nothing(old_folder, monkeypatch):
    def broken(folder):
        assert (folder / "mk_controller.h").read_text() == NEW["mk_controller.h"]
        raise BuildError("simulated compiler failure")
    monkeypatch.setattr(gen, "syntax_check", broken)
    before = tree(old_folder)
    with pytest.raises(BuildError):
        generate(MKModel(NEW_PARAMS), old_folder)
    assert tree(old_folder) == before
    with pytest.raises(BuildError):
        generate(MKModel(NEW_PARAMS), old_folder.parent / "fresh")
    assert not (old_folder.parent / "fresh").exists()


def test_dry_run_changes_nothing(old_folder):
    before = tree(old_folder)
    generate(MKModel(NEW_PARAMS), old_folder, dry_run=True)
    assert tree(old_folder) == before


def test_orphaned_staging_folders_cleaned_and_look_alikes_kept(old_folder, new_params_file):
    """The staging folder of a run killed before its journal is removed by the next run;
    entries that only look like one (another name, a file, no marker) are kept."""
    proc = cli(old_folder, env={"MKROBOT_GENERATE_FAULT": str(STEPS.index("checked") + 1)},
               params=new_params_file)
    assert proc.returncode == -9, proc.stderr
    orphans = sorted(p.name for p in old_folder.iterdir() if STAGING.match(p.name))
    assert len(orphans) == 1 and not (old_folder / JOURNAL).exists()
    look_alikes = {".mkrobot-staging-notes/keep.txt": b"mine",
                   ".mkrobot-staging-abcdefgh9": b"a file, 9 characters",
                   ".mkrobot-staging-ab12_x9z/mk_controller.h": b"half, no marker"}
    put(old_folder, look_alikes)
    report = generate(MKModel(), old_folder)
    assert sorted(report.cleaned) == orphans
    assert_complete(old_folder, OLD, foreign={**FOREIGN, **look_alikes})


@pytest.mark.slow
def test_concurrent_runs_serialize(tmp_path):
    folder = tmp_path / "g"
    procs = [subprocess.Popen([sys.executable, "-m", "mkrobot", "generate", "--out", str(folder)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                              cwd=tmp_path) for _ in range(3)]
    for proc in procs:
        assert proc.wait(timeout=120) == 0, proc.stderr.read()
    assert_complete(folder, OLD, foreign={})


# -- kills and faults at every step ------------------------------------------------------

def update_steps():
    """The labels of the steps of the paper -> NEW_PARAMS update of ``old_folder``."""
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "g"
        generate(MKModel(), folder)
        labels = []
        generate(MKModel(NEW_PARAMS), folder, fault=labels.append)
    return labels


STEPS = update_steps()


def test_steps_cover_staging_journal_each_rename_and_manifest():
    assert STEPS[:2] == ["locked", "recovered"]
    assert [s for s in STEPS if s.startswith("replaced:")] == [
        "replaced:mk_controller.h", "replaced:mk_controller_f32.c", "replaced:mk_controller_f64.c",
        "replaced:mk_estimator_f32.c", "replaced:mk_estimator_f64.c",
        "replaced:mk_extended_f32.c", "replaced:mk_extended_f64.c", "replaced:mk_fused_f64.c"]
    assert STEPS.index("checked") < STEPS.index("journal") < STEPS.index("replaced:mk_controller.h")
    assert STEPS[-2:] == ["manifest", "journal-removed"]


@pytest.mark.parametrize("step", range(1, len(STEPS) + 1), ids=lambda k: STEPS[k - 1])
@pytest.mark.slow
def test_exception_at_each_step_then_next_run_completes(old_folder, step):
    count = 0

    def fault(label):
        nonlocal count
        count += 1
        if count == step:
            raise InjectedFault(label)
    with pytest.raises(InjectedFault):
        generate(MKModel(NEW_PARAMS), old_folder, fault=fault)
    states = assert_old_or_new(old_folder)
    if step <= STEPS.index("journal"):  # before the journal: nothing changed, nothing left
        assert set(states.values()) == {"old"}
        assert not (old_folder / JOURNAL).exists()
        assert not [p for p in old_folder.iterdir() if STAGING.match(p.name)]
    report = generate(MKModel(THIRD_PARAMS), old_folder)
    assert report.recovered == (STEPS.index("journal") < step <= STEPS.index("manifest") + 1)
    assert_complete(old_folder, THIRD)


def cli(folder, *extra, env=None, params=None, flags=()):
    """``mkrobot generate --out folder`` as a process (``extra`` before it: a tracer)."""
    args = [sys.executable, "-m", "mkrobot", "generate", "--out", str(folder), *flags]
    if params is not None:
        args += ["--params", str(params)]
    return subprocess.run([*extra, *args], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1", **(env or {})})


@pytest.fixture
def new_params_file(tmp_path):
    path = tmp_path / "new.toml"
    path.write_text("R = 0.3\n")
    return path


@pytest.fixture
def third_params_file(tmp_path):
    path = tmp_path / "third.toml"
    path.write_text("R = 0.35\n")
    return path


def completed_by_the_next_run(folder, killed_at, third_params_file):
    """The run after a kill at step ``killed_at`` (to THIRD, another set: a missing
    roll-forward would leave the killed run's new files looking edited, and fail) completes
    the killed update first when its journal was placed, and then the update."""
    proc = cli(folder, params=third_params_file)
    assert proc.returncode == 0, proc.stderr
    recovered = STEPS.index("journal") < killed_at <= STEPS.index("manifest") + 1
    assert ("an interrupted earlier update completed" in proc.stderr) == recovered, proc.stderr
    assert_complete(folder, THIRD)


@pytest.mark.parametrize("step", range(1, len(STEPS) + 1), ids=lambda k: STEPS[k - 1])
@pytest.mark.slow
def test_sigkill_at_each_step_then_next_run_completes(old_folder, new_params_file,
                                                      third_params_file, step):
    proc = cli(old_folder, env={"MKROBOT_GENERATE_FAULT": str(step)}, params=new_params_file)
    assert proc.returncode == -9, proc.stderr
    states = assert_old_or_new(old_folder)
    if step < STEPS.index("replaced:mk_controller.h") + 1:
        assert set(states.values()) == {"old"}
    completed_by_the_next_run(old_folder, step, third_params_file)


def raise_at(step):
    count = 0

    def fault(label):
        nonlocal count
        count += 1
        if count == step:
            raise InjectedFault(label)
    return fault


@pytest.mark.parametrize("first", range(STEPS.index("journal") + 1, STEPS.index("manifest") + 2),
                         ids=lambda k: STEPS[k - 1])
@pytest.mark.slow
def test_fault_during_the_recovery_at_each_of_its_steps(tmp_path, first):
    """An update interrupted after its journal, then its recovery interrupted at each step."""
    recovery_steps = None
    second = 1
    while recovery_steps is None or second <= len(recovery_steps):
        folder = tmp_path / f"g{first}-{second}"
        generate(MKModel(), folder)
        put(folder, FOREIGN)
        with pytest.raises(InjectedFault):
            generate(MKModel(NEW_PARAMS), folder, fault=raise_at(first))
        if recovery_steps is None:  # the steps of an uninterrupted recovery, once (of a
            probe = tmp_path / f"probe{first}"  # folder interrupted alike: a copy is refused)
            generate(MKModel(), probe)
            put(probe, FOREIGN)
            with pytest.raises(InjectedFault):
                generate(MKModel(NEW_PARAMS), probe, fault=raise_at(first))
            recovery_steps = []
            generate(MKModel(NEW_PARAMS), probe, fault=recovery_steps.append)
            assert any(s.startswith("recover:") for s in recovery_steps), recovery_steps
            assert_complete(probe, NEW)
        with pytest.raises(InjectedFault):
            generate(MKModel(NEW_PARAMS), folder, fault=raise_at(second))
        assert_old_or_new(folder)
        generate(MKModel(THIRD_PARAMS), folder)
        assert_complete(folder, THIRD)
        second += 1


strace = pytest.mark.skipif(shutil.which("strace") is None,
                            reason="strace not installed (apt-get install -y strace)")


def renames_of_update(tmp_path, params):
    """The rename(2) calls of one CLI update, traced."""
    folder = tmp_path / "count"
    generate(MKModel(), folder)
    log = tmp_path / "strace.log"
    proc = cli(folder, "strace", "-f", "-qq", "-e", "trace=rename,renameat,renameat2",
               "-o", str(log), params=params)
    assert proc.returncode == 0, proc.stderr
    return [line for line in log.read_text().splitlines() if "rename" in line]


@strace
@pytest.mark.slow
def test_sigkill_at_each_rename_by_strace(tmp_path, new_params_file, third_params_file):
    calls = renames_of_update(tmp_path, new_params_file)
    assert all(re.search(r"\brename\(", line) for line in calls), calls  # what Python uses
    # journal, the eight changed files, the manifest
    assert len(calls) == 10, calls
    for n in range(1, len(calls) + 1):
        folder = tmp_path / f"g{n}"
        generate(MKModel(), folder)
        put(folder, FOREIGN)
        proc = cli(folder, "strace", "-f", "-qq", "-o", os.devnull, "-e",
                   f"inject=rename:signal=KILL:when={n}", params=new_params_file)
        assert proc.returncode != 0, f"rename {n} not hit"
        assert_old_or_new(folder)
        # the killed rename did not happen: exactly n - 1 renames took effect
        # (rename 1 is the journal's, 2 .. 7 the six files', 8 the manifest's)
        changed = [name for name in OLD if OLD[name] != NEW[name]]
        expected_new = min(max(n - 2, 0), len(changed))
        assert sum((folder / name).read_text() == NEW[name] for name in changed) == expected_new
        proc = cli(folder, params=third_params_file)
        assert proc.returncode == 0, proc.stderr
        # renames 1 .. 8 all come after the journal exists: each kill is rolled forward
        assert ("an interrupted earlier update completed" in proc.stderr) == (n > 1), proc.stderr
        assert_complete(folder, THIRD)


# -- --out -------------------------------------------------------------------------------

def test_install_refuses_a_file_named_as_folder(tmp_path):
    (tmp_path / "f").write_text("mine")
    with pytest.raises(GenerateError, match="is not a folder"):
        install(tmp_path / "f", {"a.c": "x"}, generator="t")
    assert (tmp_path / "f").read_text() == "mine"


def test_read_only_folder_left_as_it_was(mount_tmpfs, new_params_file):
    files = {f"g/{n}": t.encode() for n, t in OLD.items()}
    files["g/" + MANIFEST] = manifest_of(OLD).encode()
    files["g/main.c"] = FOREIGN["main.c"]
    ro = mount_tmpfs("ro", files=files, readonly=True)
    before = tree(ro)
    proc = cli(ro / "g", params=new_params_file)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"mkrobot: error: --out {ro / 'g'}: cannot write in {ro / 'g'} (Read-only file system)"]
    assert tree(ro) == before
    with pytest.raises(GenerateError, match="Read-only file system"):
        generate(MKModel(NEW_PARAMS), ro / "g")
    assert tree(ro) == before


def test_full_filesystem_left_as_it_was(mount_tmpfs, new_params_file):
    files = {f"g/{n}": t.encode() for n, t in OLD.items()}
    files["g/" + MANIFEST] = manifest_of(OLD).encode()
    full = mount_tmpfs("full", files=files, full=True)
    before = tree(full)
    proc = cli(full / "g", params=new_params_file)
    assert proc.returncode == 2 and "No space left on device" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert tree(full) == before
    with pytest.raises(GenerateError, match="No space left on device"):
        generate(MKModel(NEW_PARAMS), full / "g")
    assert tree(full) == before


# -- the cache of generated folders (runtime.compiled.generated_for) ----------------------


def test_cached_folder_written_through_generate_and_reused(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    folder = compiled.generated_for(NEW_PARAMS)
    assert folder.parent == tmp_path / "cache" / "mkrobot"
    assert_complete(folder, NEW, foreign={})
    before = tree(folder)
    assert compiled.generated_for(NEW_PARAMS) == folder and tree(folder) == before
    assert compiled.generated_for(RobotParams()) == compiled.DEFAULT_GENERATED


def test_cache_key_follows_the_generator(tmp_path, monkeypatch):
    """A changed emitter (another fingerprint) gets a folder of its own, not stale C."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    first = compiled.generated_for(NEW_PARAMS)
    monkeypatch.setattr(compiled, "generator_fingerprint", lambda: "another emitter")
    assert compiled.generated_for(NEW_PARAMS) != first


def test_fingerprint_covers_every_generator_source(tmp_path, monkeypatch):
    root = compiled.PACKAGE_DIR.parent
    copy = tmp_path / "src"
    for entry in compiled.GENERATOR_SOURCES:
        source = root / entry
        if source.is_dir():
            shutil.copytree(source, copy / entry, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            (copy / entry).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(source, copy / entry)
    monkeypatch.setattr(compiled, "PACKAGE_DIR", copy / "mkrobot")
    base = compiled.generator_fingerprint.__wrapped__()
    assert base == compiled.generator_fingerprint()  # same sources, same digest
    for rel in ("codegen/emit.py", "mkrobot/emission/capi.py", "mkrobot/model/paper.py",
                "mkrobot/derivation/decoupling.py", "mkrobot/control/laws.py",
                "mkrobot/outputs/tracked.py", "mkrobot/params.py"):
        original = (copy / rel).read_bytes()
        (copy / rel).write_bytes(original + b"\n# changed\n")
        assert compiled.generator_fingerprint.__wrapped__() != base, rel
        (copy / rel).write_bytes(original)


def test_interrupted_cache_folder_completed_on_next_use(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    step = STEPS.index("replaced:mk_controller.h") + 1
    monkeypatch.setenv("MKROBOT_GENERATE_FAULT", f"raise:{step}")
    with pytest.raises(InjectedFault):
        compiled.generated_for(NEW_PARAMS)
    monkeypatch.delenv("MKROBOT_GENERATE_FAULT")
    folder = compiled.generated_for(NEW_PARAMS)
    assert_complete(folder, NEW, foreign={})


@pytest.mark.parametrize("kind", ["read-only", "full"])
def test_unwritable_cache_is_a_one_line_cache_error(tmp_path, mount_tmpfs, monkeypatch, kind):
    cache = mount_tmpfs("cache", readonly=kind == "read-only", full=kind == "full")
    monkeypatch.setenv("XDG_CACHE_HOME", str(cache))
    reason = "Read-only file system" if kind == "read-only" else "No space left on device"
    with pytest.raises(compiled.CacheError, match=rf"^cache folder {cache}/mkrobot \(from "
                                                  rf"XDG_CACHE_HOME\): .*\({reason}\)$"):
        compiled.generated_for(NEW_PARAMS)
    with pytest.raises(compiled.CacheError, match=reason):
        compiled.library_path(extra_flags=("-DMK_UNCACHED_BUILD_FOR_THIS_TEST",))
    left = {p.name for p in cache.iterdir()} - {"filler"}
    assert left <= {"mkrobot"} and not any((cache / "mkrobot").glob("*"))  # at most the folder


@pytest.mark.parametrize("text", ["{", '{"staging": "../x"}',
                                  '{"staging": ".mkrobot-staging-abcdefgh"}'])
def test_malformed_journal_refused_unless_forced(old_folder, text):
    (old_folder / JOURNAL).write_text(text)
    before = tree(old_folder)
    with pytest.raises(GenerateError, match=r"\.mkrobot-generated\.journal: not a journal"):
        generate(MKModel(NEW_PARAMS), old_folder)
    assert tree(old_folder) == before
    generate(MKModel(NEW_PARAMS), old_folder, force=True)
    assert_complete(old_folder, NEW)


# -- a planted journal, symbolic links, look-alike staging folders (issue 23) --------------

def planted_journal(folder, staging, target=NEW, previous=OLD):
    """A journal as mkrobot writes one, naming ``staging`` (what a cloned folder can carry:
    its recorded identity is the folder's device with an inode of the machine it came
    from, and ``staging`` may be a link)."""
    ident = [os.lstat(folder).st_dev, 4242]
    journal = {"generator": GENERATOR, "staging": staging, "staging_id": ident,
               "target": {n: sha256(t.encode()) for n, t in target.items()},
               "previous": {n: sha256(t.encode()) for n, t in previous.items()},
               "over": {n: sha256(previous[n].encode()) for n in target
                        if target[n] != previous[n]},
               "remove": {}}
    (folder / JOURNAL).write_text(json.dumps(journal))


def outside_folder(tmp_path, name="outside"):
    """A folder beside DIR holding a generated set and a manifest of its own."""
    outside = tmp_path / name
    put(outside, {n: t.encode() for n, t in NEW.items()})
    (outside / MANIFEST).write_text(manifest_of(NEW))
    return outside


@pytest.mark.parametrize("force", [False, True], ids=["refused", "forced"])
def test_planted_journal_with_a_symlinked_staging_folder_moves_nothing_in(old_folder, tmp_path,
                                                                          force):
    """A clone can carry a journal and a staging "folder" that is a link to another folder:
    the journal is refused in one line (exit 2), not followed; with --force it is dropped,
    still not followed. The other folder is never read from, moved or written."""
    outside = outside_folder(tmp_path)
    outside_before = tree(outside)
    link = old_folder / ".mkrobot-staging-abcdefgh"
    link.symlink_to(outside, target_is_directory=True)
    planted_journal(old_folder, link.name)
    before = tree(old_folder)
    proc = cli(old_folder, flags=["--force"] if force else [])
    assert tree(outside) == outside_before
    if not force:
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "journal" in lines[0] and "symbolic link" in lines[0], lines
        assert tree(old_folder) == before and link.is_symlink()
    else:
        assert proc.returncode == 0, proc.stderr
        assert "interrupted earlier update completed" not in proc.stderr
        assert link.is_symlink() and not (old_folder / JOURNAL).exists()
        link.unlink()  # the link is the user's (not proven ours): kept
        assert_complete(old_folder, OLD)


def test_planted_journal_with_a_real_staging_folder_is_refused(old_folder):
    """A staging folder checked out with the journal (a real directory holding a complete
    staged set) is not one this machine's run made: refused, nothing moved."""
    staging = old_folder / ".mkrobot-staging-abcdefgh"
    put(staging, {n: t.encode() for n, t in NEW.items()})
    (staging / MANIFEST).write_text(manifest_of(NEW))
    planted_journal(old_folder, staging.name)
    before = tree(old_folder)
    with pytest.raises(GenerateError, match=r"\.mkrobot-generated\.journal: .*not made by"):
        generate(MKModel(), old_folder)
    assert tree(old_folder) == before


def interrupted_after_journal(folder):
    """An update of ``folder`` to NEW stopped just after its journal was placed."""
    with pytest.raises(InjectedFault):
        generate(MKModel(NEW_PARAMS), folder, fault=raise_at(STEPS.index("journal") + 1))
    (journal,) = [json.loads((folder / JOURNAL).read_text())]
    return folder / journal["staging"]


@pytest.mark.parametrize("tamper", ["link", "content"])
def test_staged_file_replaced_after_the_journal_is_refused(old_folder, tmp_path, tamper):
    """A staged file must be the regular file of the journal's hash: a link to an outside
    file, or other content, stops the recovery before anything moves."""
    stage = interrupted_after_journal(old_folder)
    staged = stage / "mk_controller.h"
    staged.unlink()
    if tamper == "link":
        secret = tmp_path / "secret.h"
        secret.write_text("/* not mkrobot's */\n")
        staged.symlink_to(secret)
    else:
        staged.write_text("/* tampered */\n")
    before = tree(old_folder)
    with pytest.raises(GenerateError, match=r"journal: .*mk_controller\.h"):
        generate(MKModel(NEW_PARAMS), old_folder)
    assert tree(old_folder) == before
    if tamper == "link":
        assert secret.read_text() == "/* not mkrobot's */\n"


def test_journal_or_manifest_that_is_a_link_is_refused(old_folder, tmp_path):
    outside = outside_folder(tmp_path)
    (old_folder / MANIFEST).unlink()
    (old_folder / MANIFEST).symlink_to(outside / MANIFEST)
    with pytest.raises(GenerateError, match=r"\.mkrobot-generated: is a symbolic link"):
        generate(MKModel(NEW_PARAMS), old_folder)
    (old_folder / MANIFEST).unlink()
    (old_folder / MANIFEST).write_text(manifest_of(OLD))
    planted_journal(outside, ".mkrobot-staging-abcdefgh")
    (old_folder / JOURNAL).symlink_to(outside / JOURNAL)
    before = tree(old_folder)
    with pytest.raises(GenerateError, match=r"\.mkrobot-generated\.journal: is a symbolic link"):
        generate(MKModel(NEW_PARAMS), old_folder)
    assert tree(old_folder) == before
    assert (outside / MANIFEST).read_text() == manifest_of(NEW)


def test_user_folder_named_like_a_staging_folder_is_kept(old_folder, new_params_file):
    """Only staging folders that a marker inside them proves ours are removed: a user's
    folder of that name (or one with a copied marker) is kept with its contents, while the
    staging folder of a killed run is removed."""
    proc = cli(old_folder, env={"MKROBOT_GENERATE_FAULT": str(STEPS.index("checked"))},
               params=new_params_file)
    assert proc.returncode == -9, proc.stderr
    (killed,) = [p for p in old_folder.iterdir() if STAGING.match(p.name)]
    mine = {".mkrobot-staging-abcdefgh/notes.txt": b"my notes",
            ".mkrobot-staging-abcdefgh/sub/data.bin": b"\x00\x01"}
    put(old_folder, mine)
    copied = old_folder / ".mkrobot-staging-copied00"
    shutil.copytree(killed, copied)
    kept = {**FOREIGN, **mine, **{f"{copied.name}/{p.relative_to(copied)}": p.read_bytes()
                                  for p in copied.rglob("*") if p.is_file()}}
    report = generate(MKModel(), old_folder)
    assert report.cleaned == (killed.name,) and not killed.exists()
    assert_complete(old_folder, OLD, foreign=kept)


# -- consumers refuse a folder whose update is under way (the mixed-files window) ----------

def test_loader_refuses_a_folder_with_a_journal(old_folder, monkeypatch, capsys):
    """The simulations' loader and bench (which builds generated/ directly) refuse a folder
    whose journal is there, in one line."""
    interrupted_after_journal(old_folder)
    with pytest.raises(GenerateError, match=r"journal.*mkrobot generate --out"):
        compiled.library_path(old_folder)
    from mkrobot.cli import main

    monkeypatch.setattr(compiled, "DEFAULT_GENERATED", old_folder)
    assert main(["bench"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "journal" in lines[0] and "mkrobot generate --out" in lines[0]


@pytest.mark.skipif(shutil.which("make") is None, reason="make not installed")
def test_make_fragment_refuses_a_folder_with_a_journal(old_folder, tmp_path):
    (tmp_path / "Makefile").write_text(f"include {old_folder}/mk_controller.mk\n"
                                       "all: $(MK_CONTROLLER_OBJS)\n")
    build = ["make", "-C", str(tmp_path), "MK_CONTROLLER_BUILD=" + str(tmp_path / "b")]
    assert subprocess.run(build, capture_output=True, text=True).returncode == 0
    interrupted_after_journal(old_folder)
    proc = subprocess.run(build + ["-B"], capture_output=True, text=True)
    assert proc.returncode != 0 and "journal" in proc.stderr and "mkrobot generate" in proc.stderr


@pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake not installed")
def test_cmake_fragment_refuses_a_folder_with_a_journal(old_folder, tmp_path):
    interrupted_after_journal(old_folder)
    proc = subprocess.run(["cmake", "-S", str(old_folder), "-B", str(tmp_path / "b")],
                          capture_output=True, text=True)
    assert proc.returncode != 0 and "journal" in proc.stderr and "mkrobot generate" in proc.stderr


def test_recovery_keeps_a_link_that_appeared_where_the_journal_found_nothing(tmp_path):
    """A file the interrupted update was creating (absent when the journal was written) is
    not placed over a link the user made there since; the rest is completed."""
    folder = tmp_path / "g"
    generate(MKModel(), folder)
    (folder / "mk_fused.h").unlink()
    (folder / MANIFEST).write_text(manifest_of({n: t for n, t in OLD.items() if n != "mk_fused.h"}))
    with pytest.raises(InjectedFault):
        generate(MKModel(NEW_PARAMS), folder, fault=raise_at(STEPS.index("journal") + 1))
    assert json.loads((folder / JOURNAL).read_text())["over"]["mk_fused.h"] is None
    target = tmp_path / "user.h"
    target.write_text("/* the user's */\n")
    (folder / "mk_fused.h").symlink_to(target)
    with pytest.raises(GenerateError, match=r"mk_fused\.h: is a symbolic link"):
        generate(MKModel(NEW_PARAMS), folder)   # recovered first, then the link refused
    assert os.readlink(folder / "mk_fused.h") == str(target)
    assert target.read_text() == "/* the user's */\n" and not (folder / JOURNAL).exists()
    for name in set(NEW) - {"mk_fused.h"}:
        assert (folder / name).read_text() == NEW[name], name
    report = generate(MKModel(NEW_PARAMS), folder, force=True)   # --force replaces the link
    assert not report.recovered and not (folder / "mk_fused.h").is_symlink()
    assert target.read_text() == "/* the user's */\n"
    assert_complete(folder, NEW, foreign={})


def test_load_controller_takes_what_to_load_then_the_precision(tmp_path, monkeypatch):
    """``load_controller(source, precision)``: nothing (the paper's C), a folder, parameters
    or a model (generated into the cache once); precision by keyword; the former order
    (precision first) still works, with a DeprecationWarning."""
    import warnings

    from mkrobot import load_controller

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    paper = load_controller()
    assert paper.precision == "f64" and load_controller(precision="f32").precision == "f32"
    assert load_controller(MKModel()).path == paper.path == load_controller(
        compiled.DEFAULT_GENERATED, "f64").path
    heavy = RobotParams(mc=8.0)
    by_params = load_controller(heavy, precision="f32")
    folder = compiled.generated_for(heavy)
    assert by_params.path == load_controller(str(folder), "f32").path != paper.path
    assert "mc = 8.0" in (folder / "mk_controller.h").read_text()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        old = load_controller("f32", folder)
    assert [w.category for w in caught] == [DeprecationWarning]
    assert old.precision == "f32" and old.path == by_params.path
    with pytest.raises(ValueError, match="precision: must be f64 or f32"):
        load_controller(folder, "f16")
