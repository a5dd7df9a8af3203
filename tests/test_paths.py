"""Paths layer: PATH.toml, the planned spline (continuity, waypoints, stops), the limits and
the refusal, the C reference against the host's, --path through simulate and a study, and
the example paths on the rigid plant."""
import ctypes
import json
import math
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mkrobot.model.mechanics import DerivedModel, load_robot
from mkrobot.paths import PathError, load_path, path_from_dict, path_to_dict, path_toml
from mkrobot.paths import c_reference
from mkrobot.paths.limits import Limits, kinematic_peaks
from mkrobot.paths.planner import InfeasibleError, plan
from mkrobot.paths.polynomial import make_path
from mkrobot.paths.spline import fit, stop_directions
from mkrobot.paths.waypoints import Waypoints, load_waypoints
from mkrobot.simulation.options import SimulationOptions
from mkrobot.simulation.simulate import simulate

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples" / "paths"
ROBOT = ROOT / "examples" / "robots" / "paper.toml"
WAYPOINTS = Waypoints((0.0, 1.0, 2.0, 2.0, 1.0), (0.0, 0.0, 0.5, 1.5, 2.0),
                      stops=(True, False, True, False, True), name="test")


@pytest.fixture(scope="module")
def rigid():
    return DerivedModel(load_robot(ROBOT))


def knot_jumps(path, order=3):
    """Per interior knot, the largest jump of the value and the first ``order`` derivatives
    between the segment before (at its end) and the one after (at its start)."""
    jumps = []
    for i in range(path.segments - 1):
        for axis in (path.x, path.y):
            left, right = np.polynomial.Polynomial(axis[i]), np.polynomial.Polynomial(axis[i + 1])
            for n in range(order + 1):
                a, b = left.deriv(n)(path.durations[i]), right.deriv(n)(0.0)
                jumps.append(abs(a - b) / (1 + abs(a)))
    return max(jumps, default=0.0)


# ---- the planned spline -------------------------------------------------------------------

def test_planned_path_is_continuous_passes_the_waypoints_and_rests_at_stops():
    path = plan(WAYPOINTS, Limits()).path
    assert path.degree == 9 and path.segments == 4
    assert knot_jumps(path) < 1e-9
    ref = path.sample(path.knots())
    assert np.allclose(ref[:, 0], WAYPOINTS.x, atol=1e-9)
    assert np.allclose(ref[:, 1], WAYPOINTS.y, atol=1e-9)
    stops = [i for i, s in enumerate(WAYPOINTS.stops) if s]
    assert np.abs(ref[stops, 2:]).max() < 1e-9          # velocity, acceleration, jerk 0
    moving = [i for i, s in enumerate(WAYPOINTS.stops) if not s]
    assert np.hypot(ref[moving, 2], ref[moving, 3]).min() > 1e-3


def test_continuity_check_finds_a_broken_coefficient():
    path = plan(WAYPOINTS, Limits()).path
    broken = [list(row) for row in path.x]
    broken[1][3] += 1e-4                                # a jerk jump at knot 1
    bad = make_path("bad", path.starts, path.durations, broken, path.y, path.degree)
    assert knot_jumps(bad) > 1e-6


def test_heading_is_continuous_through_a_stop():
    """Near a stop the velocity is r4 tau^3 / 6: arriving and leaving along the stop's
    direction (here a turn, so one direction both ways)."""
    path = fit(WAYPOINTS, plan(WAYPOINTS, Limits()).path.knots())
    x, y = np.asarray(WAYPOINTS.x), np.asarray(WAYPOINTS.y)
    into, out = stop_directions(x, y, 2)
    t = path.knots()[2]
    before, after = path.sample(np.array([t - 1e-3, t + 1e-3]))[:, 2:4]
    unit = lambda v: v / np.linalg.norm(v)  # noqa: E731
    assert unit(before) @ into > 0.999 and unit(after) @ out > 0.999
    assert np.allclose(into, out)


def test_a_reversal_leaves_backwards_along_the_line_it_came_in_on():
    w = load_waypoints(EXAMPLES / "aisle.toml")
    path = plan(w, Limits()).path
    t = path.knots()[4]
    before, after = path.sample(np.array([t - 1e-2, t + 1e-2]))
    assert before[2] > 0 and after[2] < 0 and abs(before[3]) + abs(after[3]) < 1e-9


@settings(max_examples=15, deadline=None)
@given(st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3)), min_size=2, max_size=6,
                unique=True), st.integers(0, 2**16))
def test_any_waypoints_give_a_continuous_path_through_them(points, seed):
    x, y = map(tuple, zip(*points))
    if min(np.hypot(np.diff(x), np.diff(y))) < 1e-2:
        return
    stops = tuple(bool(b) for b in np.random.default_rng(seed).integers(0, 2, len(x)))
    w = Waypoints(x, y, stops=stops)
    path = plan(w, Limits(speed=0.5, acceleration=1.0)).path
    assert knot_jumps(path) < 1e-7
    ref = path.sample(path.knots())
    assert np.allclose(ref[:, 0], x, atol=1e-7) and np.allclose(ref[:, 1], y, atol=1e-7)


# ---- limits and refusal -------------------------------------------------------------------

def test_kinematic_limits_hold_along_the_path_on_a_dense_grid():
    limits = Limits(speed=0.25, acceleration=0.2)
    path = plan(WAYPOINTS, limits).path
    ref = path.sample(np.linspace(0, path.duration, 200001))
    assert np.hypot(ref[:, 2], ref[:, 3]).max() <= 0.25 * (1 + 1e-9)
    assert np.hypot(ref[:, 4], ref[:, 5]).max() <= 0.2 * (1 + 1e-9)
    # the exact peaks are the grid's maxima, not looser
    assert kinematic_peaks(path, 1).max() == pytest.approx(np.hypot(ref[:, 2], ref[:, 3]).max(),
                                                           rel=1e-6)


def test_predicted_torque_and_swing_hold_in_a_run_of_the_robot(rigid):
    limits = Limits(speed=0.5, acceleration=1.0, torque=1.0, swing=0.1)
    result = plan(WAYPOINTS, limits, rigid)
    assert result.peak("torque") <= 1.0 and result.peak("swing") <= 0.1
    path = result.path
    run = simulate(SimulationOptions(trajectory=path, law="robust", sample_time=1e-3,
                                     t_end=math.ceil(path.duration) + 1.0), model=rigid)
    assert run.completed
    assert np.abs(run.u).max() <= 1.0 and np.abs(run.states[:, 4]).max() <= 0.1


def test_given_times_that_break_a_limit_are_refused_naming_the_segment():
    timed = Waypoints(WAYPOINTS.x, WAYPOINTS.y, (0.0, 10.0, 20.0, 22.0, 32.0), WAYPOINTS.stops,
                      name="timed")
    with pytest.raises(InfeasibleError, match=r"segment [0-9]+ \(waypoint .*: speed .* above "
                                              r"the limit 0.3 m/s"):
        plan(timed, Limits())
    slow = Waypoints(WAYPOINTS.x, WAYPOINTS.y, tuple(np.arange(5) * 60.0), WAYPOINTS.stops)
    assert plan(slow, Limits()).rounds == 1


def test_cli_refuses_an_infeasible_request_in_one_line(tmp_path):
    (tmp_path / "w.csv").write_text("x,y,t\nm,m,s\n0,0,0\n1,0,1\n")
    proc = subprocess.run([sys.executable, "-m", "mkrobot", "--quiet", "path", "plan",
                           str(tmp_path / "w.csv"), "--out", str(tmp_path / "p.toml")],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and not (tmp_path / "p.toml").exists()
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "segment 0 (waypoint 0 to 1" in lines[0] and "speed" in lines[0]


@pytest.mark.parametrize("text, message", [
    ("x,y\n0,0\n", "needs at least 2 points"),
    ("x,z\n0,0\n1,1\n", "header must name x, y"),
    ("x,y\n0,0\n0,0\n", "repeats point 0"),
    ("x,y,t\n0,0,0\n1,0,0\n", "must increase"),
    ("x,y\n0,0\n1,nan\n", "finite"),
])
def test_bad_waypoints_are_refused_with_a_clear_line(tmp_path, text, message):
    (tmp_path / "w.csv").write_text(text)
    with pytest.raises(PathError, match=message):
        load_waypoints(tmp_path / "w.csv")


# ---- the file -----------------------------------------------------------------------------

def test_path_file_round_trips_exactly(tmp_path):
    path = plan(WAYPOINTS, Limits()).path
    (tmp_path / "p.toml").write_text(path_toml(path, "a comment"))
    again = load_path(tmp_path / "p.toml")
    assert again == path and path_from_dict(path_to_dict(path)) == path
    t = np.linspace(-1, path.duration + 1, 101)
    assert np.array_equal(again.sample(t), path.sample(t))


@pytest.mark.parametrize("change, message", [
    (lambda d: d.update(format="other"), "format must be"),
    (lambda d: d.update(degree=2), "degree must be"),
    (lambda d: d["segments"][1].update(start=99.0), r"segments\[1\].start: must be"),
    (lambda d: d["segments"][0].update(duration=0.0), "must be positive"),
    (lambda d: d["segments"][0]["x"].pop(), "degree \\+ 1"),
    (lambda d: d.update(extra=1), "unknown key"),
])
def test_a_broken_path_file_is_refused(change, message):
    data = path_to_dict(plan(WAYPOINTS, Limits()).path)
    change(data)
    with pytest.raises(PathError, match=message):
        path_from_dict(data)


def test_holds_before_and_after_and_repeats_when_periodic():
    path = plan(WAYPOINTS, Limits()).path
    ref = path.sample(np.array([-5.0, path.duration, path.duration + 7.0]))
    assert np.allclose(ref[0], [0, 0, 0, 0, 0, 0, 0, 0])
    assert np.allclose(ref[1:, :2], [[1.0, 2.0]] * 2) and not ref[1:, 2:].any()
    loop = plan(load_waypoints(EXAMPLES / "figure_eight.toml"), Limits()).path
    t = np.array([1.3, 2.9])
    assert np.allclose(loop.sample(t + 3 * loop.duration), loop.sample(t), atol=1e-9)


def test_casadi_expression_is_the_numpy_evaluation():
    """The Python reference loop's expression and the C loop's table agree."""
    for path in (plan(WAYPOINTS, Limits()).path,
                 plan(load_waypoints(EXAMPLES / "figure_eight.toml"), Limits()).path):
        t = np.linspace(-1, 2.5 * path.duration, 301)
        fn = path.reference_function().map(t.size)
        assert np.abs(np.array(fn(t.reshape(1, -1))).T - path.sample(t)).max() < 1e-9


# ---- the C reference ------------------------------------------------------------------------

def _library(folder: Path, tmp: Path):
    lib = tmp / "ref.so"
    subprocess.run(["gcc", "-std=c99", "-O2", "-shared", "-fPIC", f"-I{folder}",
                    str(folder / "mk_reference_f32.c"), str(folder / "mk_reference_f64.c"),
                    "-o", str(lib)], check=True)
    return ctypes.CDLL(str(lib))


def c_difference(lib, path, precision: str, times: np.ndarray) -> float:
    """The largest |C - host| over ``times`` (rounded to ``precision`` first)."""
    ctype, dtype = ((ctypes.c_float, np.float32) if precision == "f32"
                    else (ctypes.c_double, np.float64))
    fn = getattr(lib, f"mk_reference_{precision}")
    table = ctypes.addressof(ctypes.c_char.in_dll(lib, f"mk_path_table_{precision}"))
    out = (ctype * 8)()
    t = times.astype(dtype).astype(float)
    host = path.sample(t)
    worst = 0.0
    for i, ti in enumerate(t):
        assert fn(ctypes.c_void_p(table), ctype(ti), out) == 0
        worst = max(worst, float(np.abs(np.array(out[:]) - host[i]).max()))
    return worst


@pytest.fixture(scope="module")
def generated_path(tmp_path_factory, rigid):
    from mkrobot.emission.generate import generate

    folder = tmp_path_factory.mktemp("gen")
    path = plan(load_waypoints(EXAMPLES / "rounded_rectangle.toml"), Limits(speed=0.2)).path
    generate(rigid, folder / "g", path=path)
    return folder / "g", path


def test_c_reference_equals_the_hosts(generated_path, tmp_path):
    folder, path = generated_path
    lib = _library(folder, tmp_path)
    rng = np.random.default_rng(7)
    t = np.concatenate([rng.uniform(-1, path.duration + 2, 4000), path.knots(),
                        path.knots() - 1e-4])
    assert c_difference(lib, path, "f32", t) <= 1e-6
    assert c_difference(lib, path, "f64", t) <= 1e-12


def test_the_c_check_finds_a_wrong_table(generated_path, tmp_path):
    folder, path = generated_path
    text = (folder / "mk_reference_f64.c").read_text()
    broken = tmp_path / "b"
    broken.mkdir()
    for name in ("mk_reference.h", "mk_controller.h", "mk_reference_f32.c"):
        (broken / name).write_text((folder / name).read_text())
    marker = "static const double mk_path_coefficients_f64["
    head, tail = text.split(marker)
    first = tail.index("{\n    ") + 6
    value_end = tail.index(",", first)
    tail = tail[:first] + repr(float(tail[first:value_end]) + 1e-6) + tail[value_end:]
    (broken / "mk_reference_f64.c").write_text(head + marker + tail)
    lib = _library(broken, tmp_path)
    assert c_difference(lib, path, "f64", np.linspace(0, path.durations[0], 50)) > 1e-12


def test_c_reference_errors(generated_path, tmp_path):
    lib = _library(generated_path[0], tmp_path)
    table = ctypes.addressof(ctypes.c_char.in_dll(lib, "mk_path_table_f64"))
    out = (ctypes.c_double * 8)(*([7.0] * 8))
    assert lib.mk_reference_f64(ctypes.c_void_p(table), ctypes.c_double(math.nan), out) == 1
    assert not any(out)
    assert lib.mk_reference_f64(None, ctypes.c_double(1.0), out) == 5


def test_generate_without_path_writes_no_reference_and_the_search_bound(generated_path):
    folder, path = generated_path
    header = (folder / "mk_reference.h").read_text()
    assert f"#define MK_PATH_SEARCH_STEPS {math.ceil(math.log2(path.segments))}u" in header
    assert "mk_reference_f32.c" in (folder / "mk_controller.mk").read_text()
    assert "mk_reference_f32.c" in (folder / "CMakeLists.txt").read_text()
    assert not (ROOT / "generated" / "mk_reference.h").exists()
    assert "mk_reference" not in (ROOT / "generated" / "mk_controller.mk").read_text()


@pytest.mark.parametrize("opt", ["-O0", "-O2"])
def test_f32_reference_on_cortex_m4f_needs_nothing_from_outside(generated_path, tmp_path, opt):
    import shutil

    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("needs arm-none-eabi-gcc (apt: gcc-arm-none-eabi)")
    folder = generated_path[0]
    obj = tmp_path / "r.o"
    subprocess.run(["arm-none-eabi-gcc", "-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16",
                    "-mfloat-abi=hard", opt, "-std=c99", "-Wall", "-Wextra", "-Werror",
                    "-Wdouble-promotion", "-Wfloat-conversion", f"-I{folder}", "-c",
                    str(folder / "mk_reference_f32.c"), "-o", str(obj)], check=True)
    undefined = subprocess.run(["arm-none-eabi-nm", "-u", str(obj)], capture_output=True,
                               text=True, check=True).stdout.split()
    assert undefined == [], undefined


@pytest.mark.parametrize("compiler, flags", [
    ("gcc", ["-Wfloat-equal", "-Wconversion", "-Wshadow", "-Wundef", "-Wcast-qual"]),
    ("clang", ["-Weverything"])])
def test_reference_sources_are_warning_free(generated_path, tmp_path, compiler, flags):
    import shutil

    if shutil.which(compiler) is None:
        pytest.skip(f"{compiler} not installed")
    folder = generated_path[0]
    for name in c_reference.SOURCES:
        extra = ["-Wfloat-conversion", "-Wdouble-promotion"] if "f32" in name else []
        subprocess.run([compiler, "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror",
                        *flags, *extra, "-O2", f"-I{folder}", "-c", str(folder / name), "-o",
                        str(tmp_path / "x.o")], check=True)


def test_reference_sources_have_misra_findings_only_of_unused_macros(generated_path):
    import shutil

    from mkrobot.reports import misra

    if shutil.which("cppcheck") is None:
        pytest.skip("cppcheck not installed")
    folder = generated_path[0]
    files = [folder / name for name in c_reference.SOURCES]
    rules = {f.rule for f in misra.misra_findings(files, (folder,))}
    assert rules <= {"2.5"}, rules    # advisory: a header's macros a file does not use


# ---- --path through simulate and a study --------------------------------------------------

def test_simulate_takes_a_path_and_repeats_it_from_json(tmp_path):
    path = plan(WAYPOINTS, Limits()).path
    (tmp_path / "p.toml").write_text(path_toml(path))
    run = [sys.executable, "-m", "mkrobot", "--quiet", "simulate", "--path",
           str(tmp_path / "p.toml"), "--law", "robust", "--t-end", "5", "--sample-time",
           "0.001"]
    first = subprocess.run(run + ["--json", str(tmp_path / "a.json")], capture_output=True,
                           text=True)
    assert first.returncode == 0, first.stderr
    record = json.loads((tmp_path / "a.json").read_text())
    assert record["run"]["trajectory"] == {"path": path_to_dict(path)}
    (tmp_path / "p.toml").unlink()                  # the record carries the content
    again = subprocess.run([sys.executable, "-m", "mkrobot", "--quiet", "simulate",
                            "--from-json", str(tmp_path / "a.json")], capture_output=True,
                           text=True)
    timeless = lambda out: out.split(" sim_wall_s=")[0]  # noqa: E731
    assert again.returncode == 0 and timeless(again.stdout) == timeless(first.stdout)
    bad = subprocess.run(run[:6] + [str(tmp_path / "missing.toml"), "--law", "robust"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "--path" in bad.stderr and "cannot read" in bad.stderr


def test_a_study_takes_a_path_relative_to_its_spec(tmp_path):
    from mkrobot.studies.spec import load_spec

    path = plan(WAYPOINTS, Limits()).path
    (tmp_path / "paths").mkdir()
    (tmp_path / "paths" / "p.toml").write_text(path_toml(path))
    (tmp_path / "spec.toml").write_text(
        'runs = 2\nseed = 1\nsurvival_max_error = 0.1\nsurvival_after = 2.0\n'
        '[scenario]\ntrajectory = {path = "paths/p.toml"}\nlaw = "robust"\nt_end = 3.0\n'
        'sample_time = 0.001\n[plant.relative_uniform]\nmc = 0.05\n')
    spec = load_spec(tmp_path / "spec.toml")
    options = spec.run(0).options(spec.params)
    assert options.trajectory == path
    assert tuple(options.start[:2]) == (0.0, 0.0) and not options.start[4:].any()
    proc = subprocess.run([sys.executable, "-m", "mkrobot", "--quiet", "study",
                           str(tmp_path / "spec.toml"), "--out", str(tmp_path / "out"),
                           "--workers", "1"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert "survival" in json.dumps(summary)
    text = (tmp_path / "spec.toml").read_text()
    # the spec's own key: path = "file.toml" is the same trajectory, in a grid too
    (tmp_path / "key.toml").write_text(text.replace('trajectory = {path = "paths/p.toml"}',
                                                    'path = "paths/p.toml"'))
    assert load_spec(tmp_path / "key.toml").run(0).options(spec.params).trajectory == path
    (tmp_path / "grid.toml").write_text(text.replace('trajectory = {path = "paths/p.toml"}\n', "")
                                        + '[grid]\npath = ["paths/p.toml"]\n')
    assert load_spec(tmp_path / "grid.toml").run(0).options(spec.params).trajectory == path
    (tmp_path / "both.toml").write_text(text.replace('trajectory = {path = "paths/p.toml"}',
                                                     'path = "paths/p.toml"\ntrajectory = "line"'))
    with pytest.raises(ValueError, match="scenario.path: and trajectory"):
        load_spec(tmp_path / "both.toml")
    (tmp_path / "spec.toml").write_text(text.replace("paths/p.toml", "nope.toml"))
    with pytest.raises(ValueError, match="scenario.trajectory.*cannot read"):
        load_spec(tmp_path / "spec.toml")


# ---- the examples on the rigid plant ------------------------------------------------------

#: Each example and the limits it is planned with (examples/paths/README.md).
EXAMPLE_LIMITS = {"figure_eight": Limits(torque=2.0), "aisle": Limits(torque=2.0),
                  "rounded_rectangle": Limits(speed=0.2, torque=2.0),
                  "paper_ellipse": Limits(torque=3.0)}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(EXAMPLE_LIMITS))
def test_example_paths_run_on_the_rigid_plant(name, rigid):
    """Planned for the rigid robot and run with its own controller at 1 kHz from the path's
    start: completes, error after 5 s <= 3 cm (but the paper's ellipse, below), |u| within
    the limit, |alpha| <= 0.4 rad."""
    limits = EXAMPLE_LIMITS[name]
    path = plan(load_waypoints(EXAMPLES / f"{name}.toml"), limits, rigid).path
    run = simulate(SimulationOptions(trajectory=path, law="robust", sample_time=1e-3,
                                     t_end=math.ceil(path.duration) + 1.0, metrics_after=5.0),
                   model=rigid)
    assert run.completed
    if name != "paper_ellipse":
        assert run.outcome.max_error_after <= 0.03
    # the paper's ellipse keeps the paper's times: it misses the 3 cm (3.68 cm after 5 s, at
    # the turnarounds, as the analytic ellipse does on this plant: the robust law's damping
    # there), which the test below holds it to reproducing, not to beating
    assert run.outcome.peak_torque <= limits.torque
    assert run.outcome.max_abs_alpha <= 0.4


@pytest.mark.parametrize("robot", [True, False])
def test_the_papers_ellipse_as_waypoints_reproduces_its_tracking(robot, rigid):
    """Planned through 24 timed waypoints, the wide ellipse gives the analytic reference's
    tracking errors within 5 % (the printed model with the paper's controller, and the rigid
    plant with its own), from the paper's start state."""
    path = plan(load_waypoints(EXAMPLES / "paper_ellipse.toml"), Limits()).path
    model = {"model": rigid} if robot else {}
    start = (0.0, 0.0, -1.0, 1.0, 0.0, 0.05, 0.05, 0.0)
    runs = [simulate(SimulationOptions(trajectory=t, law="robust", initial_state=start),
                     **model).outcome for t in (path, "wide_ellipse")]
    for metric in ("max_error_after", "rms_error_after", "final_error"):
        planned, analytic = getattr(runs[0], metric), getattr(runs[1], metric)
        assert abs(planned - analytic) <= 0.05 * analytic, (metric, planned, analytic)
    ref = path.sample(np.linspace(0, 24, 1001))
    w = math.pi / 12
    exact = np.column_stack([np.cos(w * np.linspace(0, 24, 1001)) / 20,
                             np.sin(w * np.linspace(0, 24, 1001))])
    assert np.abs(ref[:, :2] - exact).max() < 1e-6


def test_reproduction_check_sees_a_wrong_ellipse():
    """The control: a 10 % larger ellipse's tracking is not within 5 %."""
    w = load_waypoints(EXAMPLES / "paper_ellipse.toml")
    big = Waypoints(tuple(1.1 * v for v in w.x), tuple(1.1 * v for v in w.y), w.times,
                    w.stops, True)
    path = plan(big, Limits()).path
    start = (0.0, 0.0, -1.0, 1.0, 0.0, 0.05, 0.05, 0.0)
    runs = [simulate(SimulationOptions(trajectory=t, law="robust", initial_state=start)
                     ).outcome for t in (path, "wide_ellipse")]
    assert abs(runs[0].max_error_after - runs[1].max_error_after) > 0.05 * runs[1].max_error_after


def test_casadi_backend_runs_a_path(rigid):
    path = plan(WAYPOINTS, Limits()).path
    a, b = (simulate(SimulationOptions(trajectory=path, law="robust", t_end=2.0, backend=k),
                     model=rigid) for k in ("c", "casadi"))
    assert np.abs(a.states - b.states).max() < 1e-9
    assert isinstance(path.reference_expression(ca.SX.sym("t")), ca.SX)
