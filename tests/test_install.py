"""Packaging: an sdist and a wheel built with ``python -m build``, installed (not editable)
into a new virtual environment and run from a folder outside the repository."""
import json
import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
GENERATED = ROOT / "generated"


def _site_packages(python: Path) -> Path:
    out = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                         capture_output=True, text=True, check=True).stdout
    return Path(out.strip())


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """``python -m build`` of the clone: the sdist, then the wheel built from that sdist."""
    dist = tmp_path_factory.mktemp("dist")
    proc = subprocess.run([sys.executable, "-m", "build", "--no-isolation", "--outdir", str(dist),
                           str(ROOT)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    wheels = list(dist.glob("mkrobot-*.whl"))
    assert len(wheels) == 1 and list(dist.glob("mkrobot-*.tar.gz")), list(dist.iterdir())
    return wheels[0]


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory):
    """A new venv holding the wheel (no deps: it sees this venv's site-packages through a
    .pth line, which adds the path but runs none of that folder's .pth files, so the editable
    install of the clone stays invisible). Returns ``run(*args, cwd)`` and the venv."""
    venv = tmp_path_factory.mktemp("venv")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True,
                   timeout=300)
    python = venv / "bin" / "python"
    (_site_packages(python) / "mkrobot-test-deps.pth").write_text(
        sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q",
                    "--no-deps", "--no-index", str(wheel)], check=True, timeout=300)
    cache = tmp_path_factory.mktemp("cache")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["XDG_CACHE_HOME"] = str(cache)

    def run(*args, cwd):
        return subprocess.run([str(venv / "bin" / "mkrobot"), *args], cwd=cwd, env=env,
                              capture_output=True, text=True, timeout=600)

    def python_run(code, cwd):
        return subprocess.run([str(python), "-c", code], cwd=cwd, env=env, capture_output=True,
                              text=True, timeout=600)

    return run, python_run, venv


def test_wheel_ships_the_paper_c_and_the_loop(wheel):
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
        for source in GENERATED.iterdir():
            shipped = f"mkrobot/runtime/generated/{source.name}"
            assert shipped in names, shipped
            assert archive.read(shipped) == source.read_bytes(), shipped
        assert {"mkrobot/runtime/csrc/mk_sim.c", "mkrobot/runtime/csrc/bench_harness.c"} <= names
        assert "codegen/emit.py" in names and "mkrobot/cli/__init__.py" in names
    assert not [n for n in names if n.startswith(("tests/", "examples/", "generated/", "docs/"))
                or n.endswith((".so", ".o", ".pyc"))]


SHIPPED_EXAMPLES = ("robots", "studies", "hand_derived", "sensors", "paths", "identify")


def test_wheel_carries_the_examples_the_commands_name(wheel):
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
        for folder in SHIPPED_EXAMPLES:
            files = [p for p in (ROOT / "examples" / folder).rglob("*")
                     if p.is_file() and "__pycache__" not in p.parts]
            assert files, folder
            for source in files:
                shipped = f"mkrobot/{source.relative_to(ROOT).as_posix()}"
                assert shipped in names and archive.read(shipped) == source.read_bytes(), shipped


def test_installed_commands_find_the_examples_they_name(installed, tmp_path):
    """From a folder without examples/, examples/... is the package's copy (and it says so)."""
    run, _, venv = installed
    proc = run("derive", "--robot", "examples/robots/battery_offset.toml", "--json", "-",
               cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["name"] == "MK robot with an offset battery"
    assert "using mkrobot's copy" in proc.stderr and str(venv) in proc.stderr
    proc = run("compare", "--hand", "examples/hand_derived/mk_hand.py", "--samples", "20",
               cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    proc = run("derive", "--robot", "examples/robots/none.toml", cwd=tmp_path)
    assert proc.returncode == 2 and "examples/robots/none.toml: cannot read" in proc.stderr


def test_installed_package_simulates_from_another_folder(installed, tmp_path):
    run, python_run, venv = installed
    where = python_run("import mkrobot, mkrobot.runtime.compiled as c; "
                       "print(mkrobot.__file__); print(c.paper_generated()); "
                       "print(c.repository_root())", cwd=tmp_path)
    package_file, generated, root = where.stdout.split()
    assert Path(package_file).is_relative_to(venv) and root == "None", where.stdout
    assert Path(generated).is_relative_to(venv)
    for source in GENERATED.iterdir():
        assert (Path(generated) / source.name).read_bytes() == source.read_bytes(), source.name
    proc = run("simulate", "--trajectory", "narrow_ellipse", "--law", "robust", "--t-end", "2",
               "--json", "run.json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    installed_run = json.loads((tmp_path / "run.json").read_text())
    clone = subprocess.run([sys.executable, "-m", "mkrobot", "simulate", "--trajectory",
                            "narrow_ellipse", "--law", "robust", "--t-end", "2", "--json", "-"],
                           capture_output=True, text=True, timeout=600, check=True)
    clone_run = json.loads(clone.stdout)
    assert installed_run["completed"] and installed_run["t_end"] == 2.0
    # The same C and the same loop: the same numbers to the last bit.
    assert installed_run["final_error"] == clone_run["final_error"]
    assert installed_run["max_error"] == clone_run["max_error"]


def test_installed_generate_writes_the_checked_in_c(installed, tmp_path):
    run, _, _ = installed
    proc = run("generate", "--out", "mine", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    written = sorted(p.name for p in (tmp_path / "mine").iterdir())
    assert written == sorted(p.name for p in GENERATED.iterdir())
    for name in written:
        assert (tmp_path / "mine" / name).read_bytes() == (GENERATED / name).read_bytes(), name


def test_installed_check_passes(installed, tmp_path):
    run, _, _ = installed
    proc = run("check", "--json", "check.json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert all(c["passed"] for c in json.loads((tmp_path / "check.json").read_text())["checks"])


def test_installed_bench_says_it_needs_a_clone(installed, tmp_path):
    run, _, _ = installed
    proc = run("bench", cwd=tmp_path)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "needs a clone of the mkrobot repository" in lines[0]


def test_all_checks_its_generated_folder_before_any_work(tmp_path, capsys):
    from mkrobot.cli import main

    taken = tmp_path / "a-file"
    taken.write_text("a user's file\n")
    assert main(["all", "--out", str(tmp_path / "figs"), "--generated", str(taken)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mkrobot: error: --generated") and "is a file" in err[0]
    assert taken.read_text() == "a user's file\n" and not (tmp_path / "figs").exists()


def test_all_help_says_what_it_writes_where():
    proc = subprocess.run([sys.executable, "-m", "mkrobot", "all", "--help"], capture_output=True,
                          text=True, timeout=300, check=True)
    assert "--generated DIR" in proc.stdout and "./generated/" in proc.stdout
    assert "./figures/" in proc.stdout
