"""Command line: exit codes, one-line errors, JSON of check, compare with a user file."""
import json
import subprocess
import sys

import pytest

from mkrobot.cli import main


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
                     "energy_balance"]
    assert all(c["passed"] and c["max_error"] < 1e-8 for c in data["checks"])
    assert len([line for line in proc.stderr.splitlines() if line.startswith("[ok  ]")]) == 4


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
    assert "inertia" in out and "h " in out and "MISMATCH" in out and "worst at s = (" in out
    assert out.count("MISMATCH") == 1


def test_compare_file_without_terms_exit_2(tmp_path, capsys):
    hand = tmp_path / "empty.py"
    hand.write_text("x = 1\n")
    assert main(["compare", "--hand", str(hand)]) == 2
    assert "defines none of" in capsys.readouterr().err
