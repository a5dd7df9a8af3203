"""Command line: exit codes, one-line errors for every bad input, output paths, compare."""
import json
import os
import re
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from mkrobot.cli import main
from mkrobot.emission.capi import generated_files
from mkrobot.emission.generate import generate
from mkrobot.model import MKModel
from mkrobot.runtime.compiled import DEFAULT_GENERATED


def run(*args):
    return subprocess.run([sys.executable, "-m", "mkrobot", *args], capture_output=True,
                          text=True, timeout=300)


def test_check_json_and_progress(tmp_path):
    out = tmp_path / "check.json"
    proc = run("check", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    data = json.loads(out.read_text())
    names = [c["name"] for c in data["checks"]]
    assert names == ["lie_derivative_identity", "closed_form_decoupling", "det_D_equals_eta123",
                     "energy_balance", "internal_dynamics", "relative_degree"]
    assert all(c["passed"] and c["max_error"] < 1e-8 for c in data["checks"])
    assert len([line for line in proc.stderr.splitlines() if line.startswith("[ok  ]")]) == 6
    dynamics = data["internal_dynamics"]
    assert dynamics["stable"] is True and dynamics["unstable_rate"] is None
    assert dynamics["output"] == {"output": "axle"}


@pytest.mark.parametrize("content,fragment", [
    ("R = -1\n", "R: must be positive"),
    ("wheel = 1\n", "wheel: unknown key"),
    ("R = \n", "malformed TOML"),
])
def test_bad_params_one_line_exit_2(tmp_path, content, fragment):
    f = tmp_path / "p.toml"
    f.write_text(content)
    proc = run("check", "--params", str(f))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0] and "Traceback" not in proc.stderr


def test_unknown_command_exit_2(capsys):
    assert main(["nonsense"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "invalid choice" in err[0]


def test_compare_builtin_passes(capsys):
    assert main(["compare", "--samples", "200"]) == 0
    out = capsys.readouterr().out
    assert "decoupling_matrix" in out and "MISMATCH" not in out


def test_compare_user_file_mismatch_reports_worst_state(tmp_path, capsys):
    hand = tmp_path / "hand.py"
    hand.write_text(
        "import numpy as np\n"
        "from mkrobot.derivation import hand_derived as H\n"
        "def inertia(s, p):\n    return H.inertia(s, p)\n"
        "def h(s, p):\n    return H.h(s, p) * 1.01\n")
    assert main(["compare", "--hand", str(hand), "--samples", "100"]) == 1
    out = capsys.readouterr().out
    assert "inertia" in out and "h " in out and "MISMATCH" in out
    assert "worst entry h at s = (" in out
    assert out.count("MISMATCH") == 1


def test_compare_file_without_terms_exit_2(tmp_path, capsys):
    hand = tmp_path / "empty.py"
    hand.write_text("x = 1\n")
    assert main(["compare", "--hand", str(hand)]) == 2
    assert "defines none of" in capsys.readouterr().err


# -- every bad input of issue 9 (files, parameters, compare): exit 2, one line, nothing touched


SIMULATE = ["simulate", "--trajectory", "line", "--law", "robust", "--t-end", "0.5"]
OUTPUT_OPTIONS = {  # command line before the option, the option, a file name for it
    "check-json": (["check"], "--json", "out.json"),
    "simulate-json": (SIMULATE, "--json", "out.json"),
    "simulate-csv": (SIMULATE, "--csv", "out.csv"),
    "simulate-plot": (SIMULATE, "--plot", "out.png"),
    "bench-json": (["bench"], "--json", "out.json"),
}
FOLDER_OPTIONS = {"figures-out": ["figures"], "all-out": ["all"], "generate-out": ["generate"]}
PAPER_FILES = {n: t.encode() for n, t in generated_files(MKModel()).items()}


def snapshot(path):
    """What a path is: absent, a file's bytes, inode and mtime, a folder's tree, a device."""
    path = Path(path)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return None
    if stat.S_ISDIR(st.st_mode):
        return ("dir", st.st_ino, tuple(sorted((p.name, snapshot(p)) for p in path.iterdir())))
    if stat.S_ISREG(st.st_mode):
        return ("file", st.st_ino, st.st_mtime_ns, path.read_bytes())
    return ("special", stat.S_IFMT(st.st_mode), st.st_rdev, st.st_ino, st.st_mtime_ns)


def _output_case(kind, name, tmp, mount):
    """(argv, watched paths) for an output option given a bad place of kind ``kind``."""
    before, option, filename = OUTPUT_OPTIONS[name]
    if kind == "directory":  # named like the file it should have been
        (tmp / filename).mkdir()
        (tmp / filename / "keep.txt").write_text("mine")
        target = tmp / filename
    elif kind == "missing-parent":
        target = tmp / "missing" / filename
    elif kind == "read-only":
        target = mount("ro", files={filename: b"old content"}, readonly=True) / filename
    else:  # full
        target = mount("full", files={filename: b"old content"}, full=True) / filename
    return [*before, option, str(target)], [target]


def _folder_case(kind, name, tmp, mount):
    before = FOLDER_OPTIONS[name]
    if kind == "a-file":
        target = tmp / "afile"
        target.write_text("mine")
    elif kind == "missing-parent":
        target = tmp / "missing" / "out"
    elif kind == "read-only":
        files = {f"out/{n}": t for n, t in PAPER_FILES.items()} if name == "generate-out" else {
            "out/results.md": b"old"}
        target = mount("ro", files=files, readonly=True) / "out"
    else:
        target = mount("full", files={"out/results.md": b"old"}, full=True) / "out"
    return [*before, "--out", str(target)], [target]


BAD_PARAMS = {
    "R-1e308": "R = 1e308", "R-1e-308": "R = 1e-308", "mc-1e308": "mc = 1e308",
    "gravity-1e308": "gravity = 1e308", "R-1e20-integer": "R = 99999999999999999999",
    "body-1e-30": "mc = 1e-30\nlc = 1e-30\nrc = 1e-30", "mk-1e-308": "mk = 1e-308",
    "l-5e-324": "l = 5e-324", "string": 'R = "0.3"', "bool": "mc = true",
    "array": "d = [0.2, 0.3]", "table": "[l]\nvalue = 0.1", "huge-integer": "R = 1" + "0" * 400,
    "ill-conditioned": "mo = 1e-3\nmk = 1e-3\nrc = 1e-3", "unknown-key": "wheel = 0.3",
}
HAND_FILES = {
    "not-python": "this is not Python!\n",
    "raises-on-import": "x = 1 / 0\n",
    "exits-on-import": "import sys\nsys.exit(3)\n",
    "wrong-signature": "def inertia(s):\n    return 0\n",
    "raises-when-called": "def coriolis(s, p):\n    return {}['x']\n",
    "wrong-type": "def h(s, p):\n    return 'a'\n",
    "wrong-shape": "import numpy as np\ndef inertia(s, p):\n    return np.zeros(3)\n",
    "complex": "def h(s, p):\n    return 1j\n",
    "not-a-function": "inertia = 3\n",
    "misspelt-term": "def intertia(s, p):\n    return 0\ndef h(s, p):\n    return 0.0\n",
    "no-term": "x = 1\n",
}


def bad_input_cases():
    cases = {}
    for name in OUTPUT_OPTIONS:
        for kind in ("directory", "missing-parent", "read-only", "full"):
            cases[f"{name}-{kind}"] = lambda tmp, m, k=kind, n=name: _output_case(k, n, tmp, m)
    for suffix in ("gif", "txt", ""):
        cases[f"simulate-plot-extension-{suffix or 'none'}"] = (
            lambda tmp, m, s=suffix: ([*SIMULATE, "--plot", str(tmp / (f"p.{s}" if s else "p"))],
                                      [tmp / (f"p.{s}" if s else "p")]))
    cases["simulate-json-and-csv-both-to-stdout"] = lambda tmp, m: (
        [*SIMULATE, "--json", "-", "--csv", "-"], [])
    for name in FOLDER_OPTIONS:
        for kind in ("a-file", "missing-parent", "read-only", "full"):
            cases[f"{name}-{kind}"] = lambda tmp, m, k=kind, n=name: _folder_case(k, n, tmp, m)
    cases["generate-out-dot"] = lambda tmp, m: (["generate", "--out", "."], [tmp])
    cases["generate-out-parent"] = lambda tmp, m: (["generate", "--out", ".."], [tmp])
    cases["generate-out-parent-is-a-file"] = lambda tmp, m: (
        (tmp / "afile").write_text("mine"), (["generate", "--out", str(tmp / "afile" / "g")],
                                              [tmp / "afile"]))[1]
    cases["check-json-parent-is-a-file"] = lambda tmp, m: (
        (tmp / "afile").write_text("mine"), (["check", "--json", str(tmp / "afile" / "c.json")],
                                              [tmp / "afile"]))[1]
    cases["generate-out-empty"] = lambda tmp, m: (["generate", "--out", ""], [tmp])
    for command in ("figures", "bench", "all"):
        cases[f"{command}-cache-read-only"] = lambda tmp, m, c=command: (
            [c, *(["--out", str(tmp / "figs")] if c != "bench" else [])],
            [tmp / "figs"], {"XDG_CACHE_HOME": str(m("cache", readonly=True))})
        cases[f"{command}-cache-full"] = lambda tmp, m, c=command: (
            [c, *(["--out", str(tmp / "figs")] if c != "bench" else [])],
            [tmp / "figs"], {"XDG_CACHE_HOME": str(m("cache", full=True))})
    for key, text in BAD_PARAMS.items():
        def params_case(tmp, m, text=text, command=None):
            (tmp / "p.toml").write_text(text + "\n")
            out = {"check": ["--json", str(tmp / "c.json")], "generate": ["--out", str(tmp / "g")],
                   "simulate": ["--json", str(tmp / "s.json")]}[command]
            argv = [*(SIMULATE if command == "simulate" else [command]), "--params",
                    str(tmp / "p.toml"), *out]
            return argv, [tmp / "c.json", tmp / "g", tmp / "s.json"]
        for command in ("check", "generate", "simulate"):
            cases[f"params-{key}-{command}"] = (
                lambda tmp, m, f=params_case, c=command: f(tmp, m, command=c))
    for value in ("0", "-5", str(10**12), "1e3", "many"):
        cases[f"compare-samples-{value}"] = lambda tmp, m, v=value: (
            ["compare", f"--samples={v}"], [])
    for key, text in HAND_FILES.items():
        def hand_case(tmp, m, text=text):
            (tmp / "hand.py").write_text(text)
            return ["compare", "--hand", str(tmp / "hand.py"), "--samples", "5"], [tmp / "hand.py"]
        cases[f"compare-hand-{key}"] = hand_case
    cases["compare-hand-missing"] = lambda tmp, m: (
        ["compare", "--hand", str(tmp / "absent.py")], [tmp / "absent.py"])

    def edited(tmp, m, command="generate"):
        folder = tmp / ("generated" if command == "all" else "g")
        generate(MKModel(), folder)
        with open(folder / "mk_controller_f64.c", "a") as handle:
            handle.write("/* my tweak */\n")
        if command == "all":
            return ["all", "--out", str(tmp / "figs")], [folder, tmp / "figs"]
        return ["generate", "--params", str(tmp / "p.toml"), "--out", str(folder)], [folder]
    cases["generate-edited-file-without-force"] = lambda tmp, m: (
        (tmp / "p.toml").write_text("R = 0.3\n"), edited(tmp, m))[1]
    cases["all-edited-generated-file"] = lambda tmp, m: edited(tmp, m, "all")
    return cases


BAD_INPUT = bad_input_cases()


@pytest.mark.parametrize("case", list(BAD_INPUT))
def test_bad_input_one_line_exit_2_nothing_touched(case, tmp_path, mount_tmpfs, monkeypatch,
                                                    capsys):
    made = BAD_INPUT[case](tmp_path, mount_tmpfs)
    argv, watched = made[0], made[1]
    for key, value in (made[2] if len(made) > 2 else {}).items():
        monkeypatch.setenv(key, value)
    monkeypatch.chdir(tmp_path)
    before = {str(p): snapshot(p) for p in watched}
    code = main(argv)
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert code == 2, (argv, captured.err)
    assert len(lines) == 1 and lines[0].startswith("mkrobot: error: "), captured.err
    assert "Traceback" not in captured.err and captured.out == ""
    assert {str(p): snapshot(p) for p in watched} == before


@pytest.mark.parametrize("case", ["params-R-1e308-check", "compare-hand-not-python",
                                  "generate-out-dot", "simulate-json-directory",
                                  "compare-samples-0"])
def test_bad_input_as_a_process(case, tmp_path, mount_tmpfs):
    """The same through a real process: exit status 2, one line, no traceback."""
    argv, watched = BAD_INPUT[case](tmp_path, mount_tmpfs)[:2]
    before = {str(p): snapshot(p) for p in watched}
    proc = subprocess.run([sys.executable, "-m", "mkrobot", *argv], capture_output=True,
                          text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    assert {str(p): snapshot(p) for p in watched} == before


def test_simulate_with_an_unwritable_cache_is_exit_2(tmp_path, mount_tmpfs, monkeypatch, capsys):
    """Other parameters need their C generated and built in the cache. (simulate prints its
    progress line before the cache is first used, so here the error is the last line.)"""
    monkeypatch.setenv("XDG_CACHE_HOME", str(mount_tmpfs("cache", readonly=True)))
    (tmp_path / "p.toml").write_text("R = 0.3\n")
    assert main([*SIMULATE, "--params", str(tmp_path / "p.toml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("mkrobot: error: cache folder ")
    assert "Read-only file system" in err[-1]


# -- outputs that must work: devices, FIFOs, standard output, plot formats ----------------

def test_json_to_a_character_device_writes_plainly_and_keeps_the_device(tmp_path):
    node = tmp_path / "null"
    try:
        os.mknod(node, stat.S_IFCHR | 0o666, os.makedev(1, 3))  # like /dev/null
    except PermissionError:
        pytest.skip("mknod not permitted")
    for target in (node, Path("/dev/null")):
        before = os.stat(target)
        assert main(["check", "--json", str(target)]) == 0
        after = os.stat(target)
        assert stat.S_ISCHR(after.st_mode) and after.st_rdev == before.st_rdev
        assert after.st_ino == before.st_ino


def test_json_to_a_fifo_is_written_plainly(tmp_path):
    import threading
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    received = []
    reader = threading.Thread(target=lambda: received.append(fifo.read_bytes()))
    reader.start()
    assert main(["check", "--json", str(fifo)]) == 0
    reader.join(timeout=60)
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert json.loads(received[0])["checks"]


def test_json_and_csv_to_standard_output(capsys):
    assert main(["check", "--json", "-"]) == 0
    assert json.loads(capsys.readouterr().out)["checks"]
    assert main([*SIMULATE, "--csv", "-"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("t,") and len(out) > 10


@pytest.mark.parametrize("suffix,magic", [("png", b"\x89PNG\r\n\x1a\n"), ("pdf", b"%PDF-"),
                                          ("svg", b"<?xml"), ("SVG", b"<?xml")])
def test_plot_writes_the_format_its_extension_names(tmp_path, suffix, magic):
    out = tmp_path / f"run.{suffix}"
    assert main([*SIMULATE, "--plot", str(out)]) == 0
    data = out.read_bytes()
    assert data.startswith(magic)
    if suffix.lower() == "svg":
        assert b"<svg" in data[:2000]


def test_regular_output_file_replaced_atomically_keeping_its_mode(tmp_path):
    out = tmp_path / "c.json"
    out.write_text("old")
    os.chmod(out, 0o640)
    link = tmp_path / "link.json"
    link.symlink_to(out)
    assert main(["check", "--json", str(link)]) == 0
    assert link.is_symlink() and json.loads(out.read_text())["checks"]
    assert stat.S_IMODE(os.stat(out).st_mode) == 0o640
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.json", "link.json"]


# -- compare -----------------------------------------------------------------------------

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "hand_derived" / "mk_hand.py"


def test_compare_example_hand_file_passes(capsys):
    assert main(["compare", "--hand", str(EXAMPLE), "--samples", "300"]) == 0
    out = capsys.readouterr().out
    for term in ("inertia", "coriolis", "input_map", "h", "output_velocity",
                 "output_acceleration", "decoupling_matrix", "drift"):
        assert re.search(rf"^{term} .* ok$", out, re.M), term


def test_compare_broken_example_names_the_entry(tmp_path, capsys):
    text = EXAMPLE.read_text()
    broken = text.replace("m13 = (m + p.mc * p.l / p.R * np.cos(a))",
                          "m13 = (m + p.mc * p.l / (2 * p.R) * np.cos(a))")
    assert broken != text
    (tmp_path / "broken.py").write_text(broken)
    assert main(["compare", "--hand", str(tmp_path / "broken.py"), "--samples", "200"]) == 1
    out = capsys.readouterr().out
    assert "worst entry inertia[0, 2] at s = (" in out
    assert re.search(r"^inertia .* MISMATCH$", out, re.M)
    assert re.search(r"^output_velocity .* ok$", out, re.M)


def test_compare_report_prints_nan_and_q_only_for_terms_that_take_it(tmp_path, capsys):
    (tmp_path / "hand.py").write_text(
        "import numpy as np\n"
        "from mkrobot.derivation import hand_derived as H\n"
        "def h(s, p):\n    return float('nan')\n"
        "def output_acceleration(s, q, p):\n    return H.output_acceleration(s, q, p) * 1.1\n")
    assert main(["compare", "--hand", str(tmp_path / "hand.py"), "--samples", "50"]) == 1
    out = capsys.readouterr().out.splitlines()
    h_line = next(line for line in out if line.strip().startswith("worst entry h "))
    acc_line = next(line for line in out if "worst entry output_acceleration[" in line)
    assert "hand NaN" in h_line and ", q = " not in h_line
    assert ", q = " in acc_line


def test_compare_lists_public_functions_that_are_not_terms(tmp_path, capsys):
    (tmp_path / "hand.py").write_text(
        "from mkrobot.derivation.hand_derived import h, inertia\n"
        "def theta(s, p):\n    return 0.0\n"
        "def _helper(s, p):\n    return 0.0\n")
    assert main(["compare", "--hand", str(tmp_path / "hand.py"), "--samples", "20"]) == 0
    captured = capsys.readouterr()
    assert captured.err.strip().splitlines() == [
        f"mkrobot: warning: {tmp_path / 'hand.py'}: theta is not a term, not compared"]
    assert "inertia" in captured.out and "h " in captured.out


def test_all_runs_its_three_steps(tmp_path, monkeypatch, capsys):
    """The main job wires check, generate and figures together (the figures' runs replaced
    by a stand-in: they are the slow part, tested in test_simulation and test_reports)."""
    import mkrobot.reports.figures as figs

    monkeypatch.setattr(figs, "paper_figures", lambda progress=None: (
        [], {f"{s.stem}.png": b"\x89PNG\r\n\x1a\nstand-in" for s in figs.PAPER_SCENARIOS}))
    monkeypatch.setattr(figs, "conditions_study", lambda progress=None: "study\n")
    out, gen = tmp_path / "figs", tmp_path / "gen"
    assert main(["all", "--out", str(out), "--generated", str(gen)]) == 0, capsys.readouterr().err
    assert (gen / "mk_controller.h").is_file() and (gen / ".mkrobot-generated").is_file()
    assert (gen / "mk_controller_f32.c").read_bytes() == (
        DEFAULT_GENERATED / "mk_controller_f32.c").read_bytes()
    assert (out / "results.md").is_file() and (out / "conditions.md").read_text().endswith("study\n")


# -- hostile inputs that gave tracebacks (issue 23): one line, exit 2 ---------------------

DEEP_TOML = "a = " + "[" * 3000 + "]" * 3000 + "\n"
DEEP_JSON = "[" * 100000 + "]" * 100000


def _recorded_run(tmp, **changes):
    """A --json record of a short run, with ``changes`` to its run options."""
    assert main([*SIMULATE, "--t-end", "0.1", "--json", str(tmp / "run.json")]) == 0
    data = json.loads((tmp / "run.json").read_text())
    data["run"].update(changes)
    (tmp / "run.json").write_text(json.dumps(data))
    return str(tmp / "run.json")


def _robot(tmp, old, new):
    text = (Path(__file__).resolve().parent.parent / "examples" / "robots" / "paper.toml").read_text()
    assert old in text
    (tmp / "robot.toml").write_text(text.replace(old, new))
    return str(tmp / "robot.toml")


def _deep(tmp, name, text=DEEP_TOML):
    (tmp / name).write_text(text)
    return str(tmp / name)


HOSTILE = {
    "params-deep": (lambda t: ["check", "--params", _deep(t, "p.toml")], "nested too deeply"),
    "plant-params-deep": (lambda t: [*SIMULATE, "--plant-params", _deep(t, "p.toml")],
                          "nested too deeply"),
    "robot-deep": (lambda t: ["derive", "--robot", _deep(t, "r.toml")], "nested too deeply"),
    "from-json-deep": (lambda t: ["simulate", "--from-json", _deep(t, "r.json", DEEP_JSON)],
                       "nested too deeply"),
    "study-spec-deep": (lambda t: ["study", _deep(t, "s.toml"), "--out", str(t / "o")],
                        "nested too deeply"),
    "study-plant-params-deep": (lambda t: (
        _deep(t, "p.toml"), ["study", _deep(t, "s.toml", "runs = 1\nseed = 1\n"
                                            "survival_max_error = 0.1\n[scenario]\n"
                                            "plant_params = 'p.toml'\n"),
                             "--out", str(t / "o")])[1], "nested too deeply"),
    "generate-manifest-deep": (lambda t: (
        (t / "g").mkdir(), _deep(t, "g/.mkrobot-generated", DEEP_JSON),
        ["generate", "--out", str(t / "g")])[2], "nested too deeply"),
    "scheduler-garbage": (lambda t: ["study", _deep(t, "s.toml", "runs = 1\nseed = 1\n"
                                                    "survival_max_error = 0.1\n"),
                                     "--out", str(t / "o"), "--scheduler", "garbage"],
                          "not a scheduler address"),
    "scheduler-ipv6-unclosed": (lambda t: ["study", _deep(t, "s.toml", "runs = 1\nseed = 1\n"
                                                          "survival_max_error = 0.1\n"),
                                           "--out", str(t / "o"), "--scheduler", "tcp://[::1"],
                                "not a scheduler address"),
    "scheduler-inproc": (lambda t: ["study", _deep(t, "s.toml", "runs = 1\nseed = 1\n"
                                                   "survival_max_error = 0.1\n"),
                                    "--out", str(t / "o"), "--scheduler", "inproc://x"],
                         "not a scheduler address"),
    "step-5e-324": (lambda t: [*SIMULATE, "--step", "5e-324"], "--step 4.94066e-324"),
    "sample-time-5e-324": (lambda t: [*SIMULATE, "--sample-time", "5e-324"], "--s"),
    "t-end-1e308": (lambda t: [*SIMULATE, "--t-end", "1e308"], "steps"),
    "from-json-t-end-1e308": (lambda t: ["simulate", "--from-json", _recorded_run(t, t_end=1e308)],
                              "t_end"),
    "study-additive-uniform-1e308": (lambda t: ["study", _deep(
        t, "s.toml", "runs = 1\nseed = 1\nsurvival_max_error = 0.1\n"
                     "[initial_state.additive_uniform]\nx = 1e308\n"), "--out", str(t / "o")],
        "initial_state.additive_uniform.x"),
    "study-relative-uniform-1e308": (lambda t: ["study", _deep(
        t, "s.toml", "runs = 1\nseed = 1\nsurvival_max_error = 0.1\n"
                     "[plant.relative_uniform]\nmc = 1e308\n"), "--out", str(t / "o")],
        "plant.relative_uniform.mc"),
    "derive-wheel-radius-1e300": (lambda t: ["derive", "--robot", _robot(
        t, "radius = 0.254 ", "radius = 1e300 ")], "beyond a double"),
    "derive-com-1e300": (lambda t: ["derive", "--robot", _robot(
        t, "com = [0.0, 0.0, -0.12]", "com = [0.0, 0.0, 1e300]")], "beyond a double"),
    "check-robot-wheel-radius-1e300": (lambda t: ["check", "--robot", _robot(
        t, "radius = 0.254 ", "radius = 1e300 ")], "beyond a double"),
}


@pytest.mark.parametrize("case", list(HOSTILE))
def test_hostile_input_is_one_line_exit_2(case, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    make, fragment = HOSTILE[case]
    argv = make(tmp_path)
    capsys.readouterr()
    before = snapshot(tmp_path)
    code = main(argv)
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert code == 2, (argv, captured.err[-2000:])
    assert len(lines) == 1 and lines[0].startswith("mkrobot: error: "), captured.err[-2000:]
    assert fragment in lines[0], lines[0]
    assert "Traceback" not in captured.err and captured.out == ""
    assert snapshot(tmp_path) == before      # nothing written, nothing removed


def test_trajectory_names_are_named_as_values(tmp_path, capsys):
    """A recorded run's unknown trajectory lists the valid ones as values (wide_ellipse),
    not as flags (--wide-ellipse); option keys in messages still read as flags."""
    source = _recorded_run(tmp_path, trajectory="wide-ellipse")
    capsys.readouterr()
    assert main(["simulate", "--from-json", source]) == 2
    line = capsys.readouterr().err.strip()
    assert "valid: wide_ellipse, narrow_ellipse, line" in line and "--wide-ellipse" not in line
    assert main([*SIMULATE, "--t-end", "10", "--sample-time", "3"]) == 2
    assert "whole number of --sample-time" in capsys.readouterr().err


# --- conventions -------------------------------------------------------------------------------

def test_version_and_bare_command_list_the_commands():
    import mkrobot
    from mkrobot.cli import COMMANDS

    version = run("--version")
    assert version.returncode == 0 and version.stdout.strip() == f"mkrobot {mkrobot.__version__}"
    bare = run()
    assert bare.returncode == 0 and bare.stderr == ""
    for command in COMMANDS:
        assert re.search(rf"^\s+{command.__name__.rsplit('.', 1)[1]}\s+\S", bare.stdout,
                         re.MULTILINE), bare.stdout


def test_every_command_help_has_a_description_without_markup():
    import argparse

    from mkrobot.cli import COMMANDS, build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for command in COMMANDS:
        name = command.__name__.rsplit(".", 1)[1]
        text = sub.choices[name].format_help()
        description = text.split("\n\n")[1]
        assert len(description.split()) >= 8 and not description.lstrip().startswith(
            ("options:", "positional")), (name, description)
        assert "``" not in text and ":class:" not in text and ":func:" not in text, name
    assert "``" not in parser.format_help()


def test_quiet_prints_only_results_and_errors(tmp_path):
    loud = run("generate", "--out", str(tmp_path / "a"))
    quiet = run("--quiet", "generate", "--out", str(tmp_path / "b"))
    assert loud.returncode == quiet.returncode == 0
    assert "generating C" in loud.stderr and quiet.stderr == ""
    assert quiet.stdout.replace(str(tmp_path / "b"), "X") == loud.stdout.replace(
        str(tmp_path / "a"), "X")
    after = run("simulate", "--trajectory", "line", "--law", "robust", "--t-end", "0.1",
                "--quiet")
    assert after.returncode == 0 and after.stderr == "" and "completed=True" in after.stdout
    bad = run("--quiet", "simulate", "--trajectory", "nowhere", "--law", "robust")
    assert bad.returncode == 2 and bad.stderr.startswith("mkrobot: error:")


def test_first_simulate_of_new_parameters_says_it_generates_and_compiles(tmp_path):
    (tmp_path / "p.toml").write_text("k1 = 0.0512\n")
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path / "cache"))
    args = [sys.executable, "-m", "mkrobot", "simulate", "--params", str(tmp_path / "p.toml"),
            "--trajectory", "line", "--law", "robust", "--t-end", "0.5"]
    first, second = (subprocess.run(args, capture_output=True, text=True, env=env, timeout=600)
                     for _ in range(2))
    assert first.returncode == second.returncode == 0, first.stderr
    assert "generating the C of this robot" in first.stderr and "compiling" in first.stderr
    assert "generating" not in second.stderr and "compiling" not in second.stderr


def test_study_without_pyarrow_says_which_extra(tmp_path):
    """pyarrow is the studies extra: without it, study is one line naming the extra."""
    (tmp_path / "fake" / "pyarrow").mkdir(parents=True)
    (tmp_path / "fake" / "pyarrow" / "__init__.py").write_text("raise ImportError('absent')\n")
    env = dict(os.environ, PYTHONPATH=str(tmp_path / "fake"))
    proc = subprocess.run([sys.executable, "-m", "mkrobot", "study", "spec.toml", "--out",
                           str(tmp_path / "o")], capture_output=True, text=True, env=env,
                          timeout=300)
    assert proc.returncode == 2 and proc.stderr.strip().splitlines() == [
        "mkrobot: error: study needs pyarrow: pip install 'mkrobot[studies]'"]
    simulate = subprocess.run([sys.executable, "-m", "mkrobot", "simulate", "--trajectory",
                               "line", "--law", "robust", "--t-end", "0.1"],
                              capture_output=True, text=True, env=env, timeout=300)
    assert simulate.returncode == 0, simulate.stderr      # nothing else needs it
