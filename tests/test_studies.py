"""Studies layer: specs, reproducibility across executors, resume, results, summaries."""
import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pyarrow.parquet as pq
import pytest

from mkrobot.studies.execute import chunks, run_row
from mkrobot.studies.results import wilson_interval
from mkrobot.studies.spec import load_spec, spec_from_dict, spec_from_toml

SPEC = """
title = "small"
runs = 3
seed = 11
survival_max_error = 0.1
survival_after = 1.0
chunk_size = 2
[scenario]
trajectory = "narrow_ellipse"
t_end = 2.0
noise_seed = "random"
sample_time = 0.005
noise_std = [1e-4, 1e-4, 1e-3]
[plant.relative_uniform]
mc = 0.1
l = 0.1
[plant.relative_normal]
k1 = 0.05
[initial_state.additive_uniform]
x = 0.05
alpha = 0.1
[grid]
torque_limit = [2.0, 5.0]
[[cases]]
name = "original"
law = "original"
[[cases]]
name = "robust"
law = "robust"
eps = [0.01, 0.01]
"""


def mkrobot(*args, **kwargs):
    return subprocess.run([sys.executable, "-m", "mkrobot", *args], capture_output=True, text=True,
                          timeout=600, **kwargs)


def write_spec(tmp_path, text=SPEC, name="spec.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def runs_table(folder):
    return pq.read_table(folder / "runs.parquet").drop(["sim_wall_s"])


def test_spec_points_and_draws(tmp_path):
    spec = load_spec(write_spec(tmp_path))
    assert spec.total_runs == 12 and len(spec.points) == 4
    assert [dict(p.values) for p in spec.points][1] == {"case": "original", "torque_limit": 5.0}
    # run i's randomness is default_rng([seed, replicate]) and nothing else
    for run_id in (0, 4, 11):
        inputs = spec.run(run_id)
        rng = np.random.default_rng([11, inputs.replicate])
        l, mc = rng.uniform(0.9, 1.1), rng.uniform(0.9, 1.1)   # in the parameters' order
        k1 = rng.normal(1.0, 0.05)
        x, alpha = rng.uniform(-0.05, 0.05), rng.uniform(-0.1, 0.1)
        assert inputs.drawn["factor"] == {"mc": mc, "l": l, "k1": k1}
        assert inputs.drawn["state"] == {"x": x, "alpha": alpha}
        assert inputs.drawn["noise_seed"] == int(rng.integers(0, 2**63))
        options = inputs.options(spec.params)
        assert options.plant.mc == 7.0 * mc and options.start[0] == x
    # common random numbers: replicate r is the same robot at every grid point
    assert spec.run(1).drawn == spec.run(4).drawn == spec.run(10).drawn
    assert spec_from_dict(json.loads(json.dumps(spec.as_dict()))).digest == spec.digest


def test_rows_do_not_depend_on_order(tmp_path):
    spec = load_spec(write_spec(tmp_path))
    forward = [run_row(spec, i) for i in range(spec.total_runs)]
    backward = [run_row(spec, i) for i in reversed(range(spec.total_runs))][::-1]
    strip = lambda rows: [{k: v for k, v in r.items() if k != "sim_wall_s"} for r in rows]  # noqa: E731
    assert strip(forward) == strip(backward)
    assert sum(len(ids) for _, ids in chunks(spec, 5)) == spec.total_runs


@pytest.mark.parametrize("text,fragment", [
    ("runs = 3\nseed = 1\nsurvival_max_error = 0.1\nbogus = 1\n", "bogus: unknown key"),
    ("runs = 3\nseed = 1\nsurvival_max_error = 0.1\n[scenario]\nwheels = 3\n",
     "scenario.wheels: unknown key"),
    ("runs = 3\nseed = 1\nsurvival_max_error = 0.1\n[plant.relative_uniform]\nmc = -0.1\n",
     "plant.relative_uniform.mc: must be non-negative"),
    ("runs = 3\nseed = 1\nsurvival_max_error = 0.1\n[plant.relative_uniform]\nmass = 0.1\n",
     "plant.relative_uniform.mass: unknown name"),
    ("runs = 3\nseed = 1\nsurvival_max_error = 0.1\n[initial_state.additive_uniform]\nz = 0.1\n",
     "initial_state.additive_uniform.z: unknown name"),
    ("runs = 3\nseed = 1\nsurvival_max_error = 0.1\n[grid]\ntorque_limit = []\n",
     "grid.torque_limit: empty list"),
    ("runs = 3\nseed = 1\nsurvival_max_error = 0.1\n[grid]\ntorque_limit = 2.0\n",
     "grid.torque_limit: must be a list"),
    ("runs = 3\nseed = 1\nsurvival_max_error = 0.1\n[grid]\ntorque_limit = [2.0, -1.0]\n",
     "grid.torque_limit (torque_limit -1.0): torque_limit -1: must be positive"),
    ('runs = "many"\nseed = 1\nsurvival_max_error = 0.1\n', "runs: must be an integer"),
    ("runs = 3\nsurvival_max_error = 0.1\n", "seed: missing"),
    ("runs = 3\nseed = 1\nsurvival_max_error = 0.1\n[scenario]\nt_end = 10\nsample_time = 3\n",
     "scenario: t_end 10: must be a whole number"),
    ("runs = 3\nseed = 1\nsurvival_max_error = 0.1\n[[cases]]\nlaw = 'robust'\n",
     "cases[0].name: missing"),
    ("runs = 3\nseed = 1\nsurvival_max_error = 0.1\n[scenario]\nplant_scale = {mass = 2}\n",
     "scenario.plant_scale.mass: unknown parameter"),
    ("runs = 3\nseed = 1\nsurvival_max_error = 0.1\n[scenario]\ntrajectory = {ellipse = [0.1]}\n",
     "trajectory"),
    ("runs = 3\nseed = 1\nsurvival_max_error = 0.1\n[scenario\n", "malformed TOML"),
])
def test_bad_specs_exit_2_in_one_line(tmp_path, text, fragment):
    spec = write_spec(tmp_path, text)
    proc = mkrobot("study", str(spec), "--out", str(tmp_path / "out"))
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and fragment in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "out").exists()


def test_serial_local_and_cluster_are_bitwise_equal(tmp_path):
    from distributed import LocalCluster

    spec = write_spec(tmp_path)
    serial = mkrobot("study", str(spec), "--out", str(tmp_path / "serial"), "--workers", "1")
    local = mkrobot("study", str(spec), "--out", str(tmp_path / "local"), "--workers", "2",
                    "--no-plots")
    assert serial.returncode == 0 and local.returncode == 0, serial.stderr + local.stderr
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        dask = mkrobot("study", str(spec), "--out", str(tmp_path / "dask"), "--scheduler",
                       cluster.scheduler_address, "--no-plots")
    assert dask.returncode == 0, dask.stderr
    reference = runs_table(tmp_path / "serial")
    assert reference.num_rows == 12
    assert reference.equals(runs_table(tmp_path / "local"))
    assert reference.equals(runs_table(tmp_path / "dask"))
    s = json.loads((tmp_path / "serial" / "summary.json").read_text())
    d = json.loads((tmp_path / "dask" / "summary.json").read_text())
    assert s["groups"] == d["groups"]


def test_results_layout_and_summary(tmp_path):
    spec_path = write_spec(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    proc = mkrobot("study", str(spec_path), "--out", str(out), "--workers", "1")
    assert proc.returncode == 0, proc.stderr
    assert (out / "notes.txt").read_text() == "mine"
    assert {p.name for p in (out / "plots").iterdir()} >= {
        "survival_vs_case.png", "survival_vs_torque_limit.png", "error_vs_draws.png",
        "peak_torque_vs_error.png"}
    summary = json.loads((out / "summary.json").read_text())
    assert {"groups", "runs", "wall_s", "runs_per_s"} <= set(summary) and summary["runs"] == 12
    table = pq.read_table(out / "runs.parquet").to_pydict()
    for key in ("factor.mc", "plant.mc", "delta.alpha", "s0.x", "noise_seed", "max_error_after",
                "rms_error_after", "peak_torque", "max_abs_alpha", "min_abs_eta123", "t_fail",
                "failure_kind", "survived", "point.case", "point.torque_limit"):
        assert key in table
    for g, point in zip(summary["groups"], load_spec(spec_path).points):
        mine = [i for i, p in enumerate(table["point"]) if p == point.index]
        survived = sum(table["survived"][i] for i in mine)
        assert g["point"] == dict(point.values) and g["runs"] == len(mine) == 3
        assert g["survived"] == survived and g["survival"] == survived / 3
        assert g["survival_interval"] == list(wilson_interval(survived, 3))
        errors = [table["max_error_after"][i] for i in mine if table["completed"][i]]
        if errors:
            assert g["max_error_after_median"] == float(np.median(errors))
        for i in mine:
            after = table["max_error_after"][i]
            assert table["survived"][i] == bool(table["completed"][i] and after is not None
                                                and after < 0.1)
    assert "| case | torque_limit 2.0 | torque_limit 5.0 |" in (out / "summary.md").read_text()


def test_wilson_interval_is_the_score_interval():
    """The interval's ends are the p where |p_hat - p| = z sqrt(p (1 - p) / n) (found by
    bisection here, independently of the closed form)."""
    z = 1.959963984540054

    def root(f, lo, hi):
        for _ in range(200):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if f(lo) * f(mid) > 0 else (lo, mid)
        return (lo + hi) / 2

    for s, n in ((0, 10), (3, 10), (10, 10), (940, 1000), (1, 3)):
        p_hat = s / n
        f = lambda p: (p_hat - p) ** 2 - z * z * p * (1 - p) / n  # noqa: E731
        lo = 0.0 if s == 0 else root(f, 0.0, p_hat - 1e-15)   # f > 0 outside, < 0 inside
        hi = 1.0 if s == n else root(f, p_hat + 1e-15, 1.0)
        got = wilson_interval(s, n)
        assert math.isclose(got[0], lo, abs_tol=1e-12) and math.isclose(got[1], hi, abs_tol=1e-12)


def test_out_folder_is_protected(tmp_path):
    spec = write_spec(tmp_path)
    user = tmp_path / "user"
    user.mkdir()
    (user / "runs.parquet").write_bytes(b"user data")
    proc = mkrobot("study", str(spec), "--out", str(user))
    assert proc.returncode == 2 and "runs.parquet exists" in proc.stderr
    assert (user / "runs.parquet").read_bytes() == b"user data"
    done = tmp_path / "done"
    assert mkrobot("study", str(spec), "--out", str(done), "--workers", "1", "--no-plots").returncode == 0
    other = write_spec(tmp_path, SPEC.replace("seed = 11", "seed = 12"), "other.toml")
    proc = mkrobot("study", str(other), "--out", str(done))
    assert proc.returncode == 2 and "another spec" in proc.stderr
    proc = mkrobot("study", str(spec), "--out", str(tmp_path / "spec.toml"))
    assert proc.returncode == 2 and "is a file" in proc.stderr


@pytest.mark.slow
def test_unreachable_scheduler_is_one_line(tmp_path):
    spec = write_spec(tmp_path)
    proc = mkrobot("study", str(spec), "--out", str(tmp_path / "o"), "--scheduler",
                   "tcp://127.0.0.1:9")
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and "no scheduler answers" in lines[-1] and "Traceback" not in proc.stderr


def test_resume_after_kill_does_not_recompute(tmp_path):
    text = SPEC.replace("runs = 3", "runs = 10").replace("chunk_size = 2", "chunk_size = 1")
    text = text.replace("t_end = 2.0", "t_end = 10.0")
    spec = write_spec(tmp_path, text)
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "mkrobot", "study", str(spec), "--out", str(out),
                             "--workers", "1", "--no-plots"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        written = list((out / "chunks").glob("chunk-*.parquet")) if (out / "chunks").exists() else []
        if len(written) >= 5:
            break
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    before = {p.name: (p.stat().st_mtime_ns, p.read_bytes())
              for p in (out / "chunks").glob("chunk-*.parquet")}
    assert 5 <= len(before) < 40 and not (out / "runs.parquet").exists()
    resumed = mkrobot("study", str(spec), "--out", str(out), "--workers", "1", "--no-plots")
    assert resumed.returncode == 0, resumed.stderr
    assert f"resuming, {len(before)} of 40 runs" in resumed.stderr
    for name, (mtime, data) in before.items():
        path = out / "chunks" / name
        assert path.stat().st_mtime_ns == mtime and path.read_bytes() == data
    whole = mkrobot("study", str(spec), "--out", str(tmp_path / "whole"), "--workers", "2",
                    "--no-plots")
    assert whole.returncode == 0
    assert runs_table(out).equals(runs_table(tmp_path / "whole"))
    again = mkrobot("study", str(spec), "--out", str(out), "--workers", "1", "--no-plots")
    assert "resuming, 40 of 40 runs" in again.stderr and "0 computed" in again.stdout


def test_invalid_draw_is_a_failed_run():
    text = SPEC.replace("[plant.relative_normal]\nk1 = 0.05", "[plant.relative_normal]\nk1 = 5.0")
    spec = spec_from_toml(__import__("tomllib").loads(text))
    rows = [run_row(spec, i) for i in range(3)]
    bad = [r for r in rows if r["failure_kind"] == "MK_STUDY_INVALID_DRAW"]
    for r in rows:
        assert (r["factor.k1"] < 0) == (r in bad)
    assert all(not r["completed"] and not r["survived"] and "k1" in r["failure"] for r in bad)


def test_bench_study_section_runs_small():
    """The bench section on a small study (the targets apply to the 1000-run study only)."""
    from mkrobot.reports import bench_study

    result = bench_study.run(runs=6, t_end=1.0)
    by = result["throughput"]["by_workers"]
    assert set(by) == {"1", "2"} and all(v["wall_s"] > 0 and v["met"] is None for v in by.values())
    per = result["per_run"]
    assert 0 < per["c_loop_s_per_run"] < per["whole_s_per_run"]
    if result["loop_instructions"] is not None:
        ins = result["loop_instructions"]
        assert ins["plant_kernel"] > 1000 and ins["controller_model"] > 1000
    assert any("per run" in line for line in bench_study.format_lines(result))


def test_scheduler_without_the_cluster_extra_is_one_line(tmp_path):
    spec = write_spec(tmp_path)
    code = ("import sys; sys.modules['distributed'] = None; from mkrobot.cli import main; "
            f"sys.exit(main(['study', {str(spec)!r}, '--out', {str(tmp_path / 'o')!r}, "
            "'--scheduler', 'tcp://127.0.0.1:8786']))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "mkrobot[cluster]" in lines[0]


ROBOT_SPEC = """
title = "a described robot"
runs = 2
seed = 5
survival_max_error = 0.5
survival_after = 1.0
[scenario]
law = "robust"
t_end = 2.0
sample_time = 0.01
noise_seed = "random"
noise_std = [1e-3, 1e-3, 1e-3]
[initial_state.additive_uniform]
alpha = 0.05
[grid]
trajectory = ["wide_ellipse", "line"]
"""


def test_study_robot_is_the_printed_model_for_the_prints_description(tmp_path):
    """--robot paper_printed.toml (the print's choices: it reproduces the printed model to
    4e-16) gives the runs of the spec on the printed model with the paper's parameters, to
    the C's agreement of the two (1e-12 relative), draws and noise alike; a study of another
    robot differs."""
    from pathlib import Path

    robots = Path(__file__).resolve().parent.parent / "examples" / "robots"
    spec = write_spec(tmp_path, ROBOT_SPEC)
    runs = {}
    for name, extra in (("paper", ()), ("printed", ("--robot", str(robots / "paper_printed.toml"))),
                        ("text", ("--robot", str(robots / "paper.toml")))):
        proc = mkrobot("study", str(spec), "--out", str(tmp_path / name), "--workers", "1",
                       "--no-plots", *extra)
        assert proc.returncode == 0, proc.stderr
        runs[name] = pq.read_table(tmp_path / name / "runs.parquet").to_pydict()
    a, b, c = (np.array(runs[k]["max_error"]) for k in ("paper", "printed", "text"))
    assert len(a) == 4 and runs["paper"]["delta.alpha"] == runs["printed"]["delta.alpha"]
    assert np.max(np.abs(a - b) / (1 + a)) <= 1e-9
    assert np.max(np.abs(a - c)) > 1e-3
    from mkrobot.model.mechanics import load_robot
    from mkrobot.model.mechanics.description import description_from_dict

    manifest = json.loads((tmp_path / "printed" / "study.json").read_text())
    assert description_from_dict(manifest["spec"]["robot"]) == load_robot(
        robots / "paper_printed.toml")


@pytest.mark.parametrize("addition,fragment", [
    ("params = {mc = 8.0}\n", "params: given with --robot"),
    ("[plant.relative_uniform]\nmc = 0.1\n", "plant: draws plant parameters"),
    ("[[cases]]\nname = 'heavy'\nplant_params = {mc = 8.0}\n", "plant_params"),
    ("[[cases]]\nname = 'pushed'\ndisturbance = [0.1, 0.0, 0.0]\n", "disturbance"),
])
def test_study_robot_refuses_what_needs_another_plant(tmp_path, addition, fragment):
    from pathlib import Path

    robot = Path(__file__).resolve().parent.parent / "examples" / "robots" / "paper.toml"
    text = addition + ROBOT_SPEC if addition.startswith("params") else ROBOT_SPEC + addition
    proc = mkrobot("study", str(write_spec(tmp_path, text)), "--out", str(tmp_path / "o"),
                   "--robot", str(robot))
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and fragment in lines[0], proc.stderr
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())
