"""Studies layer: specs, reproducibility across executors, resume, results, summaries."""
import json
import math
import os
import shutil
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


def mkrobot(*args, timeout=600, **kwargs):
    return subprocess.run([sys.executable, "-m", "mkrobot", *args], capture_output=True, text=True,
                          timeout=timeout, **kwargs)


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


ROBOT_SPECS = __import__("pathlib").Path(__file__).resolve().parent.parent / "examples"


def _rigid_spec(runs: int, seed: int = 1):
    """examples/studies/rigid_monte_carlo.toml with ``runs`` per case (and ``seed``)."""
    import tomllib

    path = ROBOT_SPECS / "studies" / "rigid_monte_carlo.toml"
    data = tomllib.loads(path.read_text())
    data.update(runs=runs, seed=seed)
    return spec_from_toml(data, path.parent)


@pytest.mark.parametrize("seed", [1, 2])
def test_rigid_monte_carlo_survives(tmp_path, seed):
    """100 runs per case of the +-10 % study on the rigid plant, the controller at nominal
    (the 1000-run one is in mkrobot bench and docs/outputs.md: 100 %): at least 99 % survive,
    with and without the observer."""
    from mkrobot.studies.run import run_study

    spec = _rigid_spec(100, seed)
    assert spec.robot and set(spec.plant_names) >= {"m_body", "z_body", "mc", "l"}
    report = run_study(spec, tmp_path / "study", 2, plots=False)
    groups = {g["point"]["case"]: g for g in report.summary["groups"]}
    assert set(groups) == {"robust", "robust + observer"}
    for g in groups.values():
        assert g["runs"] == 100 and g["survived"] >= 99, g
    table = pq.read_table(tmp_path / "study" / "runs.parquet").to_pydict()
    factors = np.array(table["factor.m_body"])
    assert factors.min() >= 0.9 and factors.max() <= 1.1 and factors.std() > 0.03
    assert np.allclose(np.array(table["plant.m_body"]), 7.0 * factors)


def test_spec_runs_on_a_robot_through_its_aliases(tmp_path):
    """study SPEC --robot F.toml: a spec in the paper's names (monte_carlo.toml) runs on the
    description: mc scales m_body, l scales z_body; an alias in absolute plant_params is
    refused in one line."""
    robot = ROBOT_SPECS / "robots" / "paper.toml"
    spec = load_spec(ROBOT_SPECS / "studies" / "monte_carlo.toml", robot)
    assert spec.robot and spec.quantity("mc") == "m_body" and spec.quantity("l") == "z_body"
    inputs = spec.run(0)
    plant = inputs.plant(spec.controller)
    values = plant.quantity_values()
    assert values["m_body"] == pytest.approx(7.0 * inputs.drawn["factor"]["mc"], rel=1e-12)
    assert values["z_body"] == pytest.approx(-0.12 * inputs.drawn["factor"]["l"], rel=1e-12)
    row = run_row(spec, 0)
    assert row["plant.mc"] == pytest.approx(values["m_body"], rel=1e-12)
    bad = tmp_path / "bad.toml"
    bad.write_text(f'robot = "{robot}"\nruns = 1\nseed = 1\nsurvival_max_error = 0.1\n'
                   '[scenario]\ntrajectory = "line"\nplant_params = {mc = 7.5}\n')
    proc = subprocess.run([sys.executable, "-m", "mkrobot", "study", str(bad), "--out",
                           str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "an alias takes factors only" in proc.stderr


# ---- a study folder's links, hangs, tampered manifests and chunks (issue 23) -------------

TINY = """
runs = 2
seed = 5
survival_max_error = 0.5
survival_after = 0.0
chunk_size = 1
[scenario]
trajectory = "line"
t_end = 0.2
[initial_state.additive_uniform]
x = 0.01
"""


def one_line_exit_2(proc, fragment):
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert fragment in lines[0] and "Traceback" not in proc.stderr, lines[0]
    return lines[0]


def folder_tree(folder):
    """Every entry under ``folder``: links as their target, files as their bytes."""
    out = {}
    for path in sorted(folder.rglob("*")):
        rel = str(path.relative_to(folder))
        out[rel] = (("link", os.readlink(path)) if path.is_symlink() else
                    ("file", path.read_bytes()) if path.is_file() else ("dir",))
    return out


@pytest.mark.parametrize("when,name", [
    ("new", "summary.json"), ("new", "chunks"), ("new", "study.json"), ("resume", "summary.md"),
    ("resume", "runs.parquet"), ("resume", "plots"), ("resume", "chunks/chunk-0000001.parquet")])
def test_links_in_a_study_folder_are_refused(tmp_path, when, name):
    """A link planted in DIR under a name the study writes (dangling, to an outside file or
    folder) is refused in one line before any work; nothing outside DIR is created or
    written, DIR is left as it was."""
    spec = write_spec(tmp_path, TINY)
    out = tmp_path / "out"
    if when == "resume":
        assert mkrobot("study", str(spec), "--out", str(out), "--workers", "1").returncode == 0
    else:
        out.mkdir()
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "mine.txt").write_text("the user's")
    target = outside / "mine.txt" if name.endswith((".md", ".json", ".parquet")) else outside
    dangling = outside / "created-through-the-link"
    if when == "new" and name in ("summary.json", "runs.parquet"):
        target = dangling
    path = out / name
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists():
        path.unlink()
    path.parent.mkdir(exist_ok=True)
    path.symlink_to(target)
    before, outside_before = folder_tree(out), folder_tree(outside)
    proc = mkrobot("study", str(spec), "--out", str(out), "--workers", "1")
    one_line_exit_2(proc, "symbolic link")
    assert folder_tree(out) == before and folder_tree(outside) == outside_before
    assert not dangling.exists()


@pytest.mark.parametrize("text,fragment", [
    ("runs = 1000000000000000000\n", "runs"),
    ("runs = 9223372036854775807\n", "runs"),
    ("runs = 1\n[grid]\n" + "".join(f"{k} = [{', '.join(str(1 + v) for v in range(10))}]\n"
                                    for k in ("torque_limit", "error_limit", "divergence_limit",
                                              "disturbance_start", "q0", "noise_seed", "step",
                                              "t_end", "record_every", "encoder_counts")),
     "grid"),
    ("runs = 2\n[scenario]\nt_end = 1e7\n", "rows"),
    ("runs = 2\n[[cases]]\nname = 'a'\nruns = 9223372036854775807\n", "runs"),
])
def test_huge_studies_are_refused_at_once(tmp_path, text, fragment):
    """A study whose runs, grid or rows cannot fit is refused before any work, in well under
    a second (they hung: each still ran after 60 s)."""
    from mkrobot.studies.spec import SpecError

    head = "seed = 1\nsurvival_max_error = 0.1\n"
    path = write_spec(tmp_path, head + text)
    start = time.perf_counter()
    with pytest.raises(SpecError, match=fragment):
        load_spec(path)
    assert time.perf_counter() - start < 1.0
    proc = mkrobot("study", str(path), "--out", str(tmp_path / "out"), timeout=60)
    one_line_exit_2(proc, fragment)
    assert not (tmp_path / "out").exists()


def test_the_size_limit_counts_every_column_and_admits_a_million_runs():
    """The limit's column count is the table's, and the documented 1e6-run Monte Carlo
    (docs/robustness.md: 3 laws) fits where 3e6 runs do not."""
    import re
    import tomllib
    from pathlib import Path

    from mkrobot.studies.results import row_schema
    from mkrobot.studies.spec import SpecError

    folder = Path(__file__).resolve().parent.parent / "examples" / "studies"
    for path in sorted(folder.glob("*.toml")):
        spec = load_spec(path)
        assert spec.columns == len(row_schema(spec)), path
    text = (folder / "monte_carlo.toml").read_text()

    def with_runs(runs):
        changed = re.sub(r"^runs = 1000\b", f"runs = {runs}", text, flags=re.M)
        assert changed != text
        return spec_from_toml(tomllib.loads(changed), folder)

    assert with_runs(333_334).total_runs == 1_000_002
    with pytest.raises(SpecError, match="split the study"):
        with_runs(1_000_000)


@pytest.mark.parametrize("value", ["-3", "0", '"x"', "true", "2.5", None, "[]", "deep"])
def test_tampered_study_manifest_is_refused(tmp_path, value):
    """study.json with a chunk_size that is not a positive integer (or missing, or the file
    not an object, or nested too deeply) is refused in one line; nothing is written (a
    chunk_size of -3 gave an empty runs.parquet and exit 0)."""
    spec = write_spec(tmp_path, TINY)
    out = tmp_path / "out"
    assert mkrobot("study", str(spec), "--out", str(out), "--workers", "1",
                   "--no-plots").returncode == 0
    manifest = out / "study.json"
    data = json.loads(manifest.read_text())
    if value == "[]":
        manifest.write_text("[]\n")
    elif value == "deep":
        manifest.write_text("[" * 100000 + "]" * 100000)
    else:
        if value is None:
            del data["chunk_size"]
        else:
            data["chunk_size"] = json.loads(value)
        manifest.write_text(json.dumps(data))
    before = folder_tree(out)
    proc = mkrobot("study", str(spec), "--out", str(out), "--workers", "1", "--no-plots")
    one_line_exit_2(proc, "study.json")
    assert folder_tree(out) == before


def test_chunks_of_other_runs_or_another_spec_are_recomputed(tmp_path):
    """On resume a chunk is kept only when it holds the run ids it should and the spec's
    digest: a chunk copied over another, or one of another spec with the same run ids (it
    was accepted), is computed again; the results equal an uninterrupted study's."""
    spec = write_spec(tmp_path, TINY.replace("runs = 2", "runs = 3"))
    other = write_spec(tmp_path, TINY.replace("runs = 2", "runs = 3").replace("seed = 5",
                                                                            "seed = 6"),
                       "other.toml")
    for name, path in (("out", spec), ("other", other), ("whole", spec)):
        proc = mkrobot("study", str(path), "--out", str(tmp_path / name), "--workers", "1",
                       "--no-plots")
        assert proc.returncode == 0, proc.stderr
    chunks_dir = tmp_path / "out" / "chunks"
    shutil.copy(chunks_dir / "chunk-0000000.parquet", chunks_dir / "chunk-0000001.parquet")
    shutil.copy(tmp_path / "other" / "chunks" / "chunk-0000002.parquet",
                chunks_dir / "chunk-0000002.parquet")
    kept = (chunks_dir / "chunk-0000000.parquet").stat().st_mtime_ns
    proc = mkrobot("study", str(spec), "--out", str(tmp_path / "out"), "--workers", "1",
                   "--no-plots")
    assert proc.returncode == 0, proc.stderr
    assert "resuming, 1 of 3 runs" in proc.stderr and "2 computed" in proc.stdout
    assert (chunks_dir / "chunk-0000000.parquet").stat().st_mtime_ns == kept
    assert runs_table(tmp_path / "out").equals(runs_table(tmp_path / "whole"))
    assert not runs_table(tmp_path / "other").equals(runs_table(tmp_path / "whole"))


def _children(pid):
    """Processes whose parent is ``pid`` (from /proc)."""
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                fields = open(f"/proc/{entry}/stat").read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(entry))
    return out


def _alive(pid):
    try:
        state = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="needs /proc")
def test_killed_study_leaves_no_worker_processes(tmp_path):
    """kill -9 of a --workers 2 study: its pool workers and multiprocessing's resource
    tracker exit too (they stayed alive, orphaned)."""
    text = TINY.replace("runs = 2", "runs = 200").replace("t_end = 0.2", "t_end = 5.0")
    spec = write_spec(tmp_path, text)
    proc = subprocess.Popen([sys.executable, "-m", "mkrobot", "study", str(spec), "--out",
                             str(tmp_path / "out"), "--workers", "2", "--no-plots"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    children = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            children = _children(proc.pid)
            if len(children) >= 3 and list((tmp_path / "out" / "chunks").glob("*.parquet")):
                break
            time.sleep(0.05)
        assert len(children) >= 3, children     # two workers and the resource tracker
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(_alive(c) for c in children):
            time.sleep(0.05)
        assert not [c for c in children if _alive(c)]
    finally:
        for child in children:    # only what this test started, by pid
            if _alive(child):
                os.kill(child, signal.SIGKILL)
        if proc.poll() is None:
            proc.kill()


def test_scatter_plots_draw_a_bounded_number_of_runs(monkeypatch):
    """The draws and trade-off figures of a study larger than PLOT_ROWS draw every k-th run
    (their memory stays bounded for a 1e6-run study) and say so in the title."""
    import pyarrow as pa

    from mkrobot.studies import plots

    monkeypatch.setattr(plots, "PLOT_ROWS", 10)
    table = pa.table({"point": list(range(35)), "x": [float(i) for i in range(35)]})
    columns = plots._columns(table, ["x"])
    assert plots._every(table) == 4 and columns["x"].tolist() == [0, 4, 8, 12, 16, 20, 24, 28, 32]
    assert plots._sampled(table) == "; every 4th of 35 runs"
    assert plots._sampled(table.slice(0, 10)) == ""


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
    assert description_from_dict(json.loads(manifest["spec"]["robot"])) == load_robot(
        robots / "paper_printed.toml")


@pytest.mark.parametrize("addition,fragment", [
    ("params = {mc = 8.0}\n", "params: given with --robot"),
    ("[plant.relative_uniform]\nm_nothing = 0.1\n", "plant.relative_uniform.m_nothing"),
    ("[[cases]]\nname = 'heavy'\nplant_params = {mc = 8.0}\n", "an alias takes factors only"),
    ("[[cases]]\nname = 'heavy'\nplant_params = {m_nothing = 8.0}\n", "m_nothing"),
])
def test_study_robot_refuses_what_the_robot_does_not_have(tmp_path, addition, fragment):
    """With --robot the plant names are the description's quantities (and its [aliases] for
    factors): a spec with params, a name the robot lacks, or an alias given a value is
    refused in one line before any work (exit 2, nothing written)."""
    from pathlib import Path

    robot = Path(__file__).resolve().parent.parent / "examples" / "robots" / "paper.toml"
    text = addition + ROBOT_SPEC if addition.startswith("params") else ROBOT_SPEC + addition
    proc = mkrobot("study", str(write_spec(tmp_path, text)), "--out", str(tmp_path / "o"),
                   "--robot", str(robot))
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and fragment in lines[0], proc.stderr
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


# ---- combined stresses and paired comparisons (issue "What a real robot measures") ----------

@pytest.mark.parametrize("only_a,only_b", [(0, 0), (1, 0), (0, 7), (29, 0), (12, 9), (3, 40)])
def test_mcnemar_p_is_the_exact_binomial_test(only_a, only_b):
    """McNemar's exact p: the two-sided binomial test of the discordant pairs at 1/2
    (scipy's binomtest, an independent implementation); 1 without discordant pairs."""
    from scipy.stats import binomtest
    from mkrobot.studies.pairs import mcnemar_p

    n = only_a + only_b
    want = 1.0 if n == 0 else binomtest(min(only_a, only_b), n, 0.5).pvalue
    assert mcnemar_p(only_a, only_b) == pytest.approx(want, rel=1e-12)


def _example_spec(name: str, **changes):
    import tomllib

    path = ROBOT_SPECS / "studies" / f"{name}.toml"
    data = tomllib.loads(path.read_text())
    for key, value in changes.items():
        if isinstance(value, dict):
            data[key] = {**data.get(key, {}), **value}
        else:
            data[key] = value
    return spec_from_toml(data, path.parent)


def _pairs_from_table(table, a, b):
    """Runs only ``a`` survives and only ``b`` survives, from runs.parquet's columns."""
    rows = {}
    for case, run, survived in zip(table["point.case"], table["replicate"], table["survived"]):
        rows.setdefault(run, {})[case] = survived
    only_a = sum(1 for r in rows.values() if r[a] and not r[b])
    only_b = sum(1 for r in rows.values() if r[b] and not r[a])
    return only_a, only_b


def test_real_robot_study_small(tmp_path):
    """examples/studies/real_robot.toml with 10 runs per case (the 1000-run study is in
    docs/robustness.md): the robust law alone and with the observer survive every run; the
    summary's paired comparisons are those counted from runs.parquet here."""
    from mkrobot.studies.run import run_study

    spec = _example_spec("real_robot", runs=10)
    report = run_study(spec, tmp_path / "study", 2, plots=False)
    groups = {g["point"]["case"]: g for g in report.summary["groups"]}
    for case in ("robust", "robust + observer"):
        assert groups[case]["runs"] == 10 and groups[case]["survived"] == 10, groups[case]
        assert groups[case]["rms_torque_median"] > 0
    table = pq.read_table(tmp_path / "study" / "runs.parquet").to_pydict()
    pairs = report.summary["pairs"]
    assert len(pairs) == 3
    for p in pairs:
        a, b = p["a"]["case"], p["b"]["case"]
        assert (p["only_a"], p["only_b"]) == _pairs_from_table(table, a, b)


def test_stress_grid_cell_at_10_ms_observer_no_worse(tmp_path):
    """The stress grid's hardest cell for the observer (typical sensors, 6 N m, 10 ms, a
    sample of delay), 16 robots: the observer survives every run the robust law survives
    (with a bandwidth not bounded by the dead time, 67 of 100 survived here)."""
    from mkrobot.studies.run import run_study

    spec = _example_spec("stress_grid", runs=16, grid={"sensor_noise_scale": [1.0],
                                                       "torque_limit": [6.0],
                                                       "sample_time": [0.01]})
    report = run_study(spec, tmp_path / "study", 2, plots=False)
    groups = {g["point"]["case"]: g for g in report.summary["groups"]}
    assert groups["robust"]["survived"] == 16
    assert groups["robust + observer"]["survived"] == 16, groups["robust + observer"]
    (pair,) = report.summary["pairs"]
    assert pair["only_a"] == pair["only_b"] == 0 and pair["p"] == 1.0
