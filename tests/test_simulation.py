"""Simulation layer: trajectories, the closed loop in C and in CasADi, CVODES reference,
failure detection, figures."""
import dataclasses
import json
import math
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

from mkrobot.simulation.adaptive import integrate_cvodes
from mkrobot.reports.figures import PAPER_SCENARIOS, narrower_ellipse, paper_figures
from mkrobot.params import Damping, RobotParams
from mkrobot.reports.metrics import RunMetrics
from mkrobot.simulation.simulate import SimulationOptions, simulate
from mkrobot.control.trajectories import COMMON_INITIAL_STATE, OMEGA, TRAJECTORIES, Trajectory


def test_reference_derivatives_by_differentiation():
    t = np.linspace(0, 25, 7)
    ref = TRAJECTORIES["wide_ellipse"].sample(t)
    w = OMEGA
    np.testing.assert_allclose(ref[:, 0], np.cos(w * t) / 20, atol=1e-15)
    np.testing.assert_allclose(ref[:, 3], w * np.cos(w * t), atol=1e-15)
    np.testing.assert_allclose(ref[:, 4], -w**2 * np.cos(w * t) / 20, atol=1e-15)
    np.testing.assert_allclose(ref[:, 7], -w**3 * np.cos(w * t), atol=1e-15)
    np.testing.assert_allclose(TRAJECTORIES["line"].sample(t)[:, [0, 2, 4, 6]], 0)


def test_user_trajectory_is_one_expression():
    circle = Trajectory.from_expression("circle", lambda t: (0.5 * ca.cos(t / 4), 0.5 * ca.sin(t / 4)))
    r = simulate(SimulationOptions(circle, "robust", t_end=5.0,
                                   initial_state=(0.5, 0, -1, 1, 0, 0.05, 0.05, 0)))
    assert r.completed and r.summary()["trajectory"] == "circle"
    np.testing.assert_allclose(r.ref[:, 0], 0.5 * np.cos(r.t / 4), atol=1e-15)


@pytest.mark.parametrize("scenario", PAPER_SCENARIOS[:5], ids=lambda s: s.stem)
def test_rk4_matches_cvodes(scenario):
    rk4 = simulate(scenario.options)
    reference = integrate_cvodes(scenario.options, reltol=1e-11, abstol=1e-12)
    assert rk4.completed and reference.completed
    diff = np.abs(rk4.states[::10] - reference.states)
    assert diff[:, :2].max() < 1e-8, diff[:, :2].max()
    assert diff.max() < 1e-5, diff.max()


def test_cvodes_comparison_sees_a_perturbed_plant():
    """The same comparison fails when CVODES integrates a plant with 20% more friction."""
    options = SimulationOptions("wide_ellipse", "robust")
    rk4 = simulate(options)
    other = integrate_cvodes(options, reltol=1e-11, abstol=1e-12, params=RobotParams(k1=0.06))
    assert np.abs(rk4.states[::10] - other.states)[:, :2].max() > 1e-6


@pytest.mark.parametrize("kwargs", [
    dict(trajectory="narrow_ellipse", law="original"),
    dict(trajectory="wide_ellipse", law="robust"),
    dict(trajectory="line", law="robust", sample_time=0.005),
])
def test_c_and_casadi_backends_agree(kwargs):
    options = SimulationOptions(t_end=3.0, **kwargs)
    c = simulate(options)
    py = simulate(dataclasses.replace(options, backend="casadi"))
    assert c.completed and py.completed
    np.testing.assert_allclose(c.states, py.states, rtol=0, atol=1e-9)
    np.testing.assert_allclose(c.u, py.u, rtol=1e-9, atol=1e-9)


def test_f32_controller_in_the_loop_tracks_like_f64():
    f64 = simulate(SimulationOptions("narrow_ellipse", "robust", sample_time=0.001))
    f32 = simulate(SimulationOptions("narrow_ellipse", "robust", sample_time=0.001,
                                     precision="f32"))
    assert f32.completed
    assert abs(f32.error[-1] - f64.error[-1]) < 1e-4
    assert np.abs(f32.states[:, :2] - f64.states[:, :2]).max() < 1e-3


def test_singular_start_is_reported():
    r = simulate(SimulationOptions("line", "original"))
    assert not r.completed and r.failure.startswith("MK_ERR_SINGULAR") and "t = 0.0000 s" in r.failure
    assert len(r.t) == 1 and np.all(np.isfinite(r.states))


@pytest.mark.parametrize("backend", ["c", "casadi"])
def test_divergence_stops_without_nan_rows(backend):
    options = SimulationOptions(narrower_ellipse(120), "original", initial_state=COMMON_INITIAL_STATE,
                                backend=backend, t_end=19.0)
    r = simulate(options)
    assert not r.completed and r.failure.startswith("MK_SIM_DIVERGED")
    assert 17.5 < r.t[-1] < 18.5
    for arr in (r.states, r.q, r.u):
        assert np.all(np.isfinite(arr))


def test_robust_law_tracks_where_original_diverges():
    options = SimulationOptions(narrower_ellipse(120), "robust", initial_state=COMMON_INITIAL_STATE)
    r = simulate(options)
    assert r.completed and r.error[-1] < 2e-3 and np.abs(r.u).max() < 5


def test_sampled_mode_converges_to_continuous():
    cont = simulate(SimulationOptions("wide_ellipse", "robust"))
    errs = []
    for ts in (0.01, 0.002):
        r = simulate(SimulationOptions("wide_ellipse", "robust", sample_time=ts))
        errs.append(np.abs(r.states[:, :2] - cont.states[:: round(ts / 1e-3), :2]).max())
    assert errs[1] < errs[0] / 3


@pytest.mark.parametrize("bad,match", [
    (dict(law="pid"), "law pid: unknown"), (dict(backend="gpu"), "backend gpu: unknown"),
    (dict(trajectory="circle"), "valid: wide_ellipse"), (dict(eps=Damping(0, 0)), "robust law needs"),
    (dict(backend="casadi", precision="f32"), "needs backend c"),
    (dict(initial_state=(0,) * 7), "needs 8 numbers"),
    (dict(sample_time=-1.0), "sample_time -1: must be positive"),
])
def test_options_validated(bad, match):
    with pytest.raises(ValueError, match=match):
        SimulationOptions(**bad)


def test_paper_figures_and_metrics(tmp_path):
    rows = paper_figures(tmp_path)
    assert {p.name for p in tmp_path.glob("*.png")} == {f"{s.stem}.png" for s in PAPER_SCENARIOS}
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in tmp_path.glob("*.png"))
    by = {r.label.split(":")[0]: r for r in rows}
    assert by["Fig. 7"].completed and by["Fig. 7"].direction_reversals >= 1
    assert by["Fig. 3"].direction_reversals == 0 and min(by["Fig. 5"].wheel_reversals) >= 1
    assert min(by["Fig. 3"].wheel_reversals) == 0  # the original law turns: one wheel only
    assert by["Fig. 5"].max_abs_u < by["Fig. 3"].max_abs_u  # robust torques smaller
    assert isinstance(by["Fig. 3"], RunMetrics)


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "mkrobot", *args], capture_output=True, text=True,
                          timeout=300)


def test_simulate_cli_outputs(tmp_path):
    proc = run_cli("simulate", "--trajectory", "wide_ellipse", "--law", "robust", "--t-end", "2",
                   "--json", str(tmp_path / "r.json"), "--csv", str(tmp_path / "r.csv"),
                   "--plot", str(tmp_path / "r.png"))
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "r.json").read_text())
    for key in ("completed", "t_end", "failure", "final_error", "max_error", "sim_wall_s"):
        assert key in data
    assert data["completed"] and math.isclose(data["t_end"], 2.0)
    lines = (tmp_path / "r.csv").read_text().splitlines()
    assert lines[0] == "t,x,y,phi1,phi2,alpha,eta1,eta2,eta3,q,u1,u2,x_d,y_d,theta"
    assert lines[1].split(",")[:3] == ["s", "m", "m"] and len(lines[1].split(",")) == 15
    assert len(lines) == 2003
    assert (tmp_path / "r.png").stat().st_size > 10000


@pytest.mark.parametrize("args,fragment", [
    (["--trajectory", "circle", "--law", "robust"], "choose from 'wide_ellipse'"),
    (["--trajectory", "line", "--law", "pid"], "choose from 'original', 'robust'"),
    (["--trajectory", "line", "--law", "original", "--eps", "0.1", "0.1"], "robust law only"),
    (["--trajectory", "line", "--law", "robust", "--initial-state", "1", "2"], "initial-state"),
])
def test_simulate_cli_bad_input(args, fragment):
    proc = run_cli("simulate", *args)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], proc.stderr


def test_simulate_cli_failed_run_exit_1():
    proc = run_cli("simulate", "--trajectory", "line", "--law", "original")
    assert proc.returncode == 1 and "MK_ERR_SINGULAR" in proc.stdout


def test_other_params_simulate_through_their_own_c():
    params = RobotParams(mc=9.0, l=0.15)
    options = SimulationOptions("wide_ellipse", "robust", t_end=3.0)
    c = simulate(options, params)
    py = simulate(dataclasses.replace(options, backend="casadi"), params)
    paper = simulate(options)
    np.testing.assert_allclose(c.states, py.states, atol=1e-9)
    assert np.abs(c.u - paper.u).max() > 1e-3
