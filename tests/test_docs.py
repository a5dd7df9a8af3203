"""Documentation: nothing refers outside the repository, the guides' walkthroughs run as
written, the API reference builds without a warning, the docs agree with the code."""
import doctest
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import mkrobot
from mkrobot.emission import capi

ROOT = Path(__file__).resolve().parent.parent
GUIDE = ROOT / "docs" / "guide"

# --- references outside the repository ---------------------------------------------------------

#: Text that names a place outside the repository (the project's working notes live there).
OUTSIDE = re.compile(r"/work/|DESIGN\.md|\.\./shared\b|\bshared/paper\b")
#: A relative path that climbs: checked by resolving it against its file's folder.
CLIMBING = re.compile(r"(?<![\w.])((?:\.\./)+)([\w.-][\w./-]*)?")


def repository_files(root: Path) -> list[Path]:
    """The tracked files of a clone (git ls-files), else every file under ``root``."""
    proc = subprocess.run(["git", "-C", str(root), "ls-files", "-z"], capture_output=True)
    if proc.returncode == 0 and proc.stdout:
        return [root / name for name in proc.stdout.decode().split("\0") if name]
    return [p for p in root.rglob("*") if p.is_file() and ".git" not in p.parts]


def outside_references(root: Path, files: list[Path]) -> list[str]:
    """``file:line: text`` for each reference to a place outside ``root``."""
    found = []
    root = root.resolve()
    for path in files:
        try:
            text = path.read_text(encoding="utf-8")
        except (UnicodeDecodeError, FileNotFoundError):
            continue  # binary (figures, animations)
        for number, line in enumerate(text.splitlines(), 1):
            where = f"{path.relative_to(root)}:{number}: {line.strip()}"
            if OUTSIDE.search(line):
                found.append(where)
                continue
            for match in CLIMBING.finditer(line):
                target = (path.parent / (match.group(1) + (match.group(2) or ""))).resolve()
                if not target.is_relative_to(root):
                    found.append(where)
                    break
    return found


def test_nothing_refers_outside_the_repository():
    # This file is the one exception: it spells the patterns and plants samples of them.
    files = [p for p in repository_files(ROOT) if p.resolve() != Path(__file__).resolve()]
    assert len(files) > 50
    assert outside_references(ROOT, files) == []


@pytest.mark.parametrize("planted", [
    # (spelled in pieces, so that this file itself holds no outside reference)
    "See ../" "shared/DESIGN" ".md section 5.",
    "the paper is in /work/shared/paper/",
    "as DESIGN" ".md says",
    "include ../../../elsewhere/mk.mk",
    "open ../../../README.md",
])
def test_a_planted_outside_reference_is_found(tmp_path, planted):
    (tmp_path / "docs" / "deep").mkdir(parents=True)
    (tmp_path / "docs" / "deep" / "page.md").write_text(
        f"# Page\n\nFine: ../other.md, ../../README.md\n{planted}\n")
    (tmp_path / "docs" / "other.md").write_text("Inside: ../README.md and ./x\n")
    (tmp_path / "README.md").write_text("no references\n")
    found = outside_references(tmp_path, [p for p in tmp_path.rglob("*") if p.is_file()])
    assert found == [f"docs/deep/page.md:4: {planted}"]


# --- names of files ------------------------------------------------------------------------------

#: A file named in backticks: ``emission/general.py``, ``mk_controller.h``, ``paper.toml``.
FILE_NAME = re.compile(r"`([\w./-]+\.(?:py|c|h|toml|md|sh|ld|awk))(?:[:#][^`]*)?`")
#: Names of what commands write (not files of the repository).
OUTPUTS = {"summary.md", "DIR/summary.md",
           # what generate --path writes (docs/paths.md)
           "mk_reference.h", "mk_reference_f32.c", "mk_reference_f64.c"}
#: Modules that are gone, named by the performance log's history, on that page only.
REMOVED = {"docs/performance.md": {"emission/structured.py", "structured.py"}}


def missing_files(root: Path, pages: list[Path]) -> list[str]:
    """``page:line: name`` for each file a page names that no tracked file is (a name is
    found when a tracked path equals it or ends with ``/name``)."""
    tracked = [p.relative_to(root).as_posix() for p in repository_files(root)]
    found = []
    for page in pages:
        removed = REMOVED.get(page.relative_to(root).as_posix(), set())
        for number, line in enumerate(page.read_text().splitlines(), 1):
            for name in FILE_NAME.findall(line):
                if name in OUTPUTS or name in removed or name.startswith("_"):
                    continue
                if not any(t == name or t.endswith("/" + name) for t in tracked):
                    found.append(f"{page.relative_to(root)}:{number}: {name}")
    return found


def test_docs_name_only_files_that_exist():
    pages = [p for p in repository_files(ROOT) if p.suffix == ".md"]
    assert len(pages) > 10
    assert missing_files(ROOT, pages) == []


def test_a_named_file_that_is_gone_is_found(tmp_path):
    (tmp_path / "mkrobot" / "emission").mkdir(parents=True)
    (tmp_path / "mkrobot" / "emission" / "general.py").write_text("")
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "page.md").write_text(
        "`emission/general.py` and `general.py` exist; `control.py` does not.\n")
    assert missing_files(tmp_path, [tmp_path / "docs" / "page.md"]) == [
        "docs/page.md:1: control.py"]


# --- walkthroughs ------------------------------------------------------------------------------

FENCE = re.compile(r"^```([^\n]*)\n(.*?)^```[ \t]*$", re.MULTILINE | re.DOTALL)


def walkthrough(markdown: str) -> list[tuple[str, str, str]]:
    """The steps of a page, in order: ``("file", path, text)`` for a block whose info string
    has ``file=PATH``, ``("sh", "", code)``, ``("python", "", code)``, and
    ``("expect", "", lines)`` for a ``text expect`` block (lines the step before prints)."""
    steps = []
    for info, body in FENCE.findall(markdown):
        words = info.split()
        target = next((w[5:] for w in words if w.startswith("file=")), None)
        if target:
            steps.append(("file", target, body))
        elif words[:1] in (["sh"], ["python"]):
            steps.append((words[0], "", body))
        elif words[:2] == ["text", "expect"]:
            steps.append(("expect", "", body))
    return steps


def run_walkthrough(page: Path, folder: Path) -> list[str]:
    """Run a page's steps in ``folder`` with the test environment's ``mkrobot``; returns the
    output of each command step. Fails on a non-zero exit or a missing expected line."""
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    outputs = []
    for kind, target, body in walkthrough(page.read_text()):
        if kind == "file":
            (folder / target).parent.mkdir(parents=True, exist_ok=True)
            (folder / target).write_text(body)
            continue
        if kind == "expect":
            assert outputs, f"{page.name}: an expected output before any command"
            for line in filter(None, (ln.rstrip() for ln in body.splitlines())):
                assert line in outputs[-1], f"{page.name}: {line!r} not in\n{outputs[-1]}"
            continue
        command = (["bash", "-euo", "pipefail", "-c", body] if kind == "sh"
                   else [sys.executable, "-c", body])
        proc = subprocess.run(command, cwd=folder, env=env, capture_output=True, text=True,
                              timeout=900)
        assert proc.returncode == 0, f"{page.name}: {body}\n{proc.stdout}\n{proc.stderr}"
        outputs.append(proc.stdout + proc.stderr)
    return outputs


def test_walkthrough_parser_reads_files_commands_and_expectations():
    page = ("# T\n```toml file=a/b.toml\nx = 1\n```\ntext\n```sh\necho hi\n```\n"
            "```text expect\nhi\n```\n```text\nshown only\n```\n```python\nprint(1)\n```\n")
    assert walkthrough(page) == [("file", "a/b.toml", "x = 1\n"), ("sh", "", "echo hi\n"),
                                 ("expect", "", "hi\n"), ("python", "", "print(1)\n")]


def test_walkthrough_fails_on_a_failing_command_or_a_wrong_expectation(tmp_path):
    for body in ("```sh\nfalse\n```\n", "```sh\necho hi\n```\n```text expect\nhello\n```\n"):
        page = tmp_path / "page.md"
        page.write_text(body)
        with pytest.raises(AssertionError):
            run_walkthrough(page, tmp_path)


@pytest.mark.slow
def test_guide_own_robot(tmp_path):
    run_walkthrough(GUIDE / "own-robot.md", tmp_path)
    assert (tmp_path / "my_generated" / "mk_controller.h").is_file()
    assert "mc = 9.0" in (tmp_path / "my_generated" / "mk_controller.h").read_text()
    assert (tmp_path / "run.png").stat().st_size > 10_000
    assert (tmp_path / "robot.gif").stat().st_size > 10_000


@pytest.mark.skipif(not all(shutil.which(t) for t in ("cmake", "arm-none-eabi-gcc")),
                    reason="needs cmake, gcc-arm-none-eabi and libnewlib-arm-none-eabi (apt)")
def test_guide_rigid_robot(tmp_path):
    run_walkthrough(GUIDE / "rigid-robot.md", tmp_path)


def test_guide_real_robot(tmp_path):
    outputs = run_walkthrough(GUIDE / "real-robot.md", tmp_path)
    assert "MK_EST_CONFIG_F32" in (tmp_path / "my_c" / "mk_controller.h").read_text()
    assert len(outputs) == 5


def test_guide_firmware(tmp_path):
    outputs = run_walkthrough(GUIDE / "firmware.md", tmp_path)
    assert any("MK_ERR_SINGULAR" in out for out in outputs)
    for app in ("build-m4f/app", "build-arm/app"):
        header = (tmp_path / app).read_bytes()[:20]
        assert header[:4] == b"\x7fELF" and header[18] == 40  # e_machine EM_ARM


@pytest.mark.slow
def test_library_example_runs_without_the_command_line(tmp_path):
    """examples/library/walkthrough.py as a script: it derives, checks, generates, loads,
    simulates, plots and animates a robot of its own through the public API alone."""
    example = ROOT / "examples" / "library" / "walkthrough.py"
    source = example.read_text()
    assert "mkrobot.cli" not in source and "subprocess" not in source
    imported = set(re.findall(r"^from mkrobot import \(([^)]*)\)", source, re.MULTILINE | re.DOTALL)[0]
                   .replace("\n", " ").replace(",", " ").split())
    assert imported <= set(mkrobot.__all__), imported - set(mkrobot.__all__)
    proc = subprocess.run([sys.executable, str(example)], cwd=tmp_path, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = tmp_path / "library_output"
    header = (out / "generated" / "mk_controller.h").read_text()
    assert "robot = 'heavier body'" in header and "m_body = 8.0" in header
    assert "completed True" in proc.stdout and proc.stdout.count("[ok]") == 4
    assert (out / "wide_ellipse.png").stat().st_size > 10_000
    assert (out / "wide_ellipse.gif").read_bytes()[:6] == b"GIF89a"


def test_guide_index_links_every_page():
    index = (GUIDE / "README.md").read_text()
    for page in ("own-robot.md", "rigid-robot.md", "firmware.md", "hand-derived.md", "paths.md",
                 "real-robot.md", "identify.md"):
        assert f"]({page})" in index


# --- the docs agree with the code ---------------------------------------------------------------

def _code_table(page: Path) -> list[tuple[str, int]]:
    rows = re.findall(r"^\| `(MK_\w+)` \| (\d+) \|", page.read_text(), re.MULTILINE)
    rows += [(name, int(value)) for value, name in
             re.findall(r"^\| (\d+) \| `(MK_\w+)` \|", page.read_text(), re.MULTILINE)]
    return sorted((name, int(value)) for name, value in rows)


@pytest.mark.parametrize("page", ["docs/design.md", "docs/guide/firmware.md"])
def test_error_code_tables_match_the_header(page):
    assert _code_table(ROOT / page) == sorted((name, value) for name, value, _ in capi.ERRORS)


def test_readme_quick_start_is_two_commands():
    readme = (ROOT / "README.md").read_text()
    block = re.search(r"## Quick start\n+```sh\n(.*?)```", readme, re.DOTALL).group(1)
    assert block.strip().splitlines() == [
        "bash tools/setup.sh && .venv/bin/mkrobot all --out figures",
        ".venv/bin/python -m pytest -q"]


def test_readme_python_examples_run(tmp_path):
    blocks = [body for info, body in FENCE.findall((ROOT / "README.md").read_text())
              if info.split()[:1] == ["python"]]
    assert blocks
    for body in blocks:
        proc = subprocess.run([sys.executable, "-c", body], cwd=tmp_path, capture_output=True,
                              text=True, timeout=600)
        assert proc.returncode == 0, body + proc.stderr


def test_readme_offers_the_fast_subset_beside_the_full_run():
    """The Quick start runs every test (CI runs it); the README names the fast subset, whose
    marker is registered (pytest runs with --strict-markers) and used."""
    import tomllib

    readme = (ROOT / "README.md").read_text()
    assert '`.venv/bin/python -m pytest -q -m "not slow"`' in readme
    options = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]
    assert "--strict-markers" in options["addopts"]
    assert any(m.startswith("slow:") for m in options["markers"])
    marked = [p.name for p in (ROOT / "tests").glob("test_*.py")
              if "pytest.mark.slow" in p.read_text()]
    assert len(marked) >= 5
    ci = (ROOT / ".ci" / "run").read_text()
    assert ".venv/bin/python -m pytest -q\n" in ci and "not slow" not in ci


def test_readme_lists_every_command():
    readme = (ROOT / "README.md").read_text()
    from mkrobot.cli import COMMANDS

    for command in COMMANDS:
        name = command.__name__.rsplit(".", 1)[1]
        assert f"`mkrobot {name}" in readme, name


def test_public_api_example_runs():
    failures, tried = doctest.testmod(mkrobot, verbose=False)
    assert tried > 0 and failures == 0


def test_public_api_is_lazy_and_complete():
    code = ("import sys, mkrobot; heavy = [m for m in ('casadi', 'numpy', 'matplotlib') "
            "if m in sys.modules]; print(heavy); "
            "[getattr(mkrobot, n) for n in mkrobot.__all__]; print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=300).stdout.split("\n")
    assert out[0] == "[]" and out[1] == "ok"
    from mkrobot.simulation.simulate import simulate

    assert mkrobot.simulate is simulate and set(mkrobot.__all__) <= set(dir(mkrobot))
    with pytest.raises(AttributeError):
        mkrobot.not_a_name  # noqa: B018


def public_modules() -> list[str]:
    """Every module of mkrobot whose name has no part starting with ``_``."""
    import pkgutil

    return ["mkrobot"] + sorted(m.name for m in pkgutil.walk_packages(mkrobot.__path__, "mkrobot.")
                                if not any(p.startswith("_") for p in m.name.split(".")))


def reference_problems(api: Path) -> list[str]:
    """What a built API reference lacks or shows wrongly: a public module without its page,
    a path of this machine, a docstring role left as text (``:class:`X```)."""
    problems = [f"no page for {name}" for name in public_modules()
                if not (api / (name.replace(".", "/") + ".html")).is_file()]
    places = {str(ROOT), sys.prefix, str(Path.home())}
    roles = re.compile(r":(?:class|func|meth|mod|data|attr|obj|exc):`")
    for page in sorted([*api.rglob("*.html"), *api.rglob("*.js")]):
        text = page.read_text(encoding="utf-8")
        problems += [f"{page.relative_to(api)}: shows {p}" for p in places if p in text]
        docstrings = "".join(re.findall(r'<div class="docstring">(.*?)</div>', text, re.DOTALL))
        if roles.search(docstrings):
            problems.append(f"{page.relative_to(api)}: a docstring role as text")
    return problems


@pytest.mark.slow
def test_api_reference_builds_without_warnings(tmp_path):
    """Every public module, with the top-level API on the first page; no machine path."""
    proc = subprocess.run(["bash", str(ROOT / "tools" / "api-reference.sh"), str(tmp_path / "api")],
                          capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, PYTHON=sys.executable))
    assert proc.returncode == 0, proc.stderr
    page = (tmp_path / "api" / "mkrobot.html").read_text()
    for name in mkrobot.__all__:
        assert f'id="{name}"' in page, name
    assert len(public_modules()) > 60
    assert reference_problems(tmp_path / "api") == []


def test_reference_problems_are_found(tmp_path):
    """The control: a missing page, a machine path and a raw role are each reported."""
    api = tmp_path / "api"
    for name in public_modules():
        (api / (name.replace(".", "/") + ".html")).parent.mkdir(parents=True, exist_ok=True)
        (api / (name.replace(".", "/") + ".html")).write_text("<p>ok</p>")
    assert reference_problems(api) == []
    (api / "mkrobot" / "params.html").unlink()
    (api / "mkrobot.html").write_text(f'<div class="docstring">see :class:`X` in {ROOT}</div>')
    assert sorted(reference_problems(api)) == ["mkrobot.html: a docstring role as text",
                                               f"mkrobot.html: shows {ROOT}",
                                               "no page for mkrobot.params"]


def test_api_reference_fails_on_a_warning(tmp_path):
    """The control for the test above: a module pdoc cannot import is an error, not a note."""
    package = tmp_path / "broken_pkg"
    package.mkdir()
    (package / "__init__.py").write_text('"""A package."""\n')
    (package / "bad.py").write_text('"""A module that fails on import."""\nraise ImportError("x")\n')
    proc = subprocess.run(["bash", str(ROOT / "tools" / "api-reference.sh"), str(tmp_path / "out"),
                           "broken_pkg"], capture_output=True, text=True, timeout=300,
                          env=dict(os.environ, PYTHON=sys.executable, PYTHONPATH=str(tmp_path)))
    assert proc.returncode != 0 and "broken_pkg.bad" in proc.stderr


def test_guide_paths(tmp_path):
    """docs/guide/paths.md as written: plan, a refusal, a run on the rigid robot, its C."""
    run_walkthrough(GUIDE / "paths.md", tmp_path)
    assert (tmp_path / "run_path.png").stat().st_size > 10_000
    assert "mk_reference_f32" in (tmp_path / "my_generated" / "mk_reference.h").read_text()
    assert not (tmp_path / "hurry.toml").exists()


@pytest.mark.slow
def test_guide_identify(tmp_path):
    """docs/guide/identify.md as written: a design, a log, its identification, a refusal,
    the regenerated controller on the real robot, the study of the intervals."""
    run_walkthrough(GUIDE / "identify.md", tmp_path)
    assert (tmp_path / "identified.png").stat().st_size > 10_000
    assert (tmp_path / "my_generated" / "mk_controller.h").is_file()
    assert not (tmp_path / "short.toml").exists()
