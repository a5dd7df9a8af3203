"""Robots from descriptions through the whole pipeline: a robot without input-map singular
angle (generate, build, simulate), descriptions through JSON, the printed controller on a
described plant (``simulate --plant-robot``)."""
import json
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from mkrobot.model import MKModel
from mkrobot.model.mechanics import DerivedModel, load_robot

ROOT = Path(__file__).resolve().parent.parent
ROBOTS = ROOT / "examples" / "robots"


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "mkrobot", *args], capture_output=True,
                          text=True, timeout=600)


def test_robot_without_singular_angle_generates_builds_and_simulates(tmp_path):
    """The paper's description with a thick body (r_c = 0.20 m): ``det(T M^-1 B)`` keeps its
    sign over a whole turn of alpha (computed here from M and B alone), so the input map has
    no singular angle. generate (of the axle, whose input map this is), the build and
    simulate go through (they raised a TypeError,
    ``float()`` of a shape-(1,) array, in the root search); the header says the guard never
    refuses; the C computes the description's own plain derivation."""
    from mkrobot.emission.exports import reference_functions
    from mkrobot.emission.singularity import singular_angles
    from mkrobot.runtime.compiled import load_controller

    text = (ROBOTS / "paper.toml").read_text()
    assert text.count("radius = 0.035") == 1
    robot = tmp_path / "thick.toml"
    robot.write_text(text.replace("radius = 0.035", "radius = 0.20"))
    model = DerivedModel(load_robot(robot))
    a = ca.SX.sym("a")
    M = ca.Function("M", [a], [model.inertia(a)])
    B, T = np.array(ca.DM(model.input_matrix())), np.array([[1, 1, 1], [-1, 1, 0]])
    dets = [np.linalg.det(T @ np.linalg.solve(np.array(M(x)), B))
            for x in np.linspace(-np.pi, np.pi, 721)]
    assert min(dets) * max(dets) > 0 and singular_angles(model) == ()
    paper_dets = [np.linalg.det(T @ np.linalg.solve(np.array(M0(x)), B))
                  for M0 in [ca.Function("M0", [a], [MKModel().inertia(a)])]
                  for x in np.linspace(-np.pi, np.pi, 721)]
    assert min(paper_dets) * max(paper_dets) < 0   # the same test sees the paper's roots

    out = tmp_path / "gen"
    proc = run_cli("generate", "--robot", str(robot), "--output", "axle",
                   "--allow-unstable-internal-dynamics", "--out", str(out))
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    header = (out / "mk_controller.h").read_text()
    assert header.splitlines()[1].startswith(" *   mkrobot generate --robot F.toml --out DIR")
    assert "den has no root for this robot" in header
    assert "#define MK_INPUT_MAP_TOL_F64 0.0\n" in header
    reference = reference_functions(model)
    rng = np.random.default_rng(22)
    gains, eps = np.array([7.0, 20, 20, 7, 20, 20]), np.array([0.01, 0.01])
    for precision, bound in (("f64", 1e-10), ("f32", 1e-3)):
        controller = load_controller(out, precision)
        for _ in range(50):
            s = np.r_[rng.uniform(-1, 1, 4), rng.uniform(-np.pi, np.pi), rng.uniform(-1, 1, 3)]
            q, ref = rng.uniform(-1, 1), rng.uniform(-1, 1, 8)
            code, got = controller.control(s, q, ref, gains, eps)
            want = np.array(reference["control_robust"](s, q, ref, gains, eps)[0]).ravel()
            assert code == 0 and np.max(np.abs(got["u"] - want) / (1 + np.abs(want))) <= bound
    # simulate: the robot's own controller (the body point; its input map searched as well)
    proc = run_cli("simulate", "--trajectory", "wide_ellipse", "--law", "robust", "--robot",
                   str(robot), "--t-end", "2", "--json", "-")
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    assert json.loads(proc.stdout)["completed"]


@pytest.mark.parametrize("robot", sorted(p.relative_to(ROBOTS).as_posix()
                                         for p in ROBOTS.rglob("*.toml")))
def test_description_round_trips_through_json(robot):
    """``description_from_dict(as_dict())`` through JSON (sorted keys, as a study's manifest
    writes it) is the description again."""
    from mkrobot.model.mechanics.description import description_from_dict

    original = load_robot(ROBOTS / robot)
    again = description_from_dict(json.loads(json.dumps(original.as_dict(), sort_keys=True)))
    assert again == original and again.key() == original.key()


@pytest.mark.slow
def test_simulate_printed_controller_on_a_described_plant(tmp_path):
    """simulate --plant-robot: the printed controller on the plant derived from a description
    (Python loop). On the print's choices (paper_printed.toml, the print to 4e-16) it is the
    paper's closed loop, to 1e-9; on the robot of the paper's text it is another loop (the
    coupling sign of docs/mechanics.md: at 3 s twice the tracking error, a third of the
    swing); --json then --from-json repeats it bit for bit; the C loop and a second plant are
    refused in one line."""
    common = ("simulate", "--trajectory", "wide_ellipse", "--law", "original", "--t-end", "3",
              "--backend", "casadi")
    base = run_cli(*common, "--json", "-")
    printed = run_cli(*common, "--plant-robot", str(ROBOTS / "paper_printed.toml"), "--json", "-")
    record = tmp_path / "run.json"
    physical = run_cli(*common, "--plant-robot", str(ROBOTS / "paper.toml"), "--json", str(record))
    assert [base.returncode, printed.returncode, physical.returncode] == [0, 0, 0], physical.stderr
    a, b = json.loads(base.stdout), json.loads(printed.stdout)
    assert b["final_error"] == pytest.approx(a["final_error"], rel=1e-9, abs=1e-12)
    assert b["max_abs_alpha"] == pytest.approx(a["max_abs_alpha"], rel=1e-9)
    first = json.loads(record.read_text())
    assert first["final_error"] > 1.5 * a["final_error"]
    assert first["max_abs_alpha"] < 0.5 * a["max_abs_alpha"]
    assert first["run"]["plant_robot"]["name"] == load_robot(ROBOTS / "paper.toml").name
    again = run_cli("simulate", "--from-json", str(record), "--json", "-")
    assert again.returncode == 0
    assert {k: v for k, v in json.loads(again.stdout).items() if k != "sim_wall_s"} == \
        {k: v for k, v in first.items() if k != "sim_wall_s"}
    (tmp_path / "p.toml").write_text("mc = 8.0\n")
    for extra, fragment in ((("--backend", "c"), "--plant-robot"),
                            (("--backend", "casadi", "--plant-params", str(tmp_path / "p.toml")),
                             "one plant")):
        args = [a for a in common if a not in ("--backend", "casadi")] + list(extra)
        proc = run_cli(*args, "--plant-robot", str(ROBOTS / "paper.toml"))
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1 and fragment in lines[0], proc.stderr


def test_derived_model_with_other_R_and_d_moves_with_them():
    """A derived model with the quantities R and d overridden (a plant of a study) has the
    kinematics of those values, as the plant family's model (QuantityModel, the C plant)
    has: heading and rates at a random state agree, and differ from the described ones."""
    from mkrobot.model.mechanics.parametric import QuantityModel

    robot = load_robot(ROBOTS / "paper.toml")
    values = {"R": 0.3, "d": 0.2}
    model = DerivedModel(robot).with_quantities(values)
    family = QuantityModel(robot, values)
    s, u = ca.DM([0.1, -0.2, 0.4, -0.3, 0.2, 0.1, 0.3, -0.05]), ca.DM([0.5, -0.2])
    ours = np.array(ca.evalf(model.dynamics(s, u))).ravel()
    theirs = np.array(ca.evalf(family.dynamics(s, u))).ravel()
    nominal = np.array(ca.evalf(DerivedModel(robot).dynamics(s, u))).ravel()
    assert np.allclose(ours, theirs, rtol=1e-12, atol=1e-12)
    assert model.wheel_radius == 0.3 and model.half_track == 0.2
    assert np.abs(ours[:5] - nominal[:5]).max() > 1e-2
