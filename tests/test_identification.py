"""Identification (docs/identification.md): the regressor against the model's equations, the
base parameters, recovery from simulated logs, the files identify writes, and the command
line's refusals."""
from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from mkrobot.cli import main
from mkrobot.identification.base import base_parameters, random_states
from mkrobot.identification.identify import identify
from mkrobot.identification.log import parse_log, read_log
from mkrobot.identification.record import log_of_run
from mkrobot.identification.regressor import RegressorError, regressor_of
from mkrobot.model import MKModel
from mkrobot.model.mechanics import DerivedModel, load_robot
from mkrobot.paths import load_path, start_state
from mkrobot.simulation.options import SimulationOptions
from mkrobot.simulation.simulate import simulate

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "examples" / "robots" / "paper.toml"
EXAMPLE = ROOT / "examples" / "identify"
#: The plant of the example: every quantity off by up to 30 % (examples/identify/plant.toml).
PLANT = tomllib.loads((EXAMPLE / "plant.toml").read_text())


@pytest.fixture(scope="module")
def rigid():
    return DerivedModel(load_robot(PAPER))


def equation_error(model, regressor, standard, seed: int = 3, samples: int = 50) -> float:
    """The largest relative difference between ``M eta' + N`` of ``model`` and ``Y pi + Y0``
    of ``regressor`` at random states."""
    alpha, eta, etadot = random_states(samples, seed)
    Y, Y0 = regressor.pointwise(alpha, eta, etadot)
    lhs = (Y @ standard + Y0).reshape(samples, 3)
    worst = 0.0
    for k in range(samples):
        M = np.asarray(model.inertia(alpha[k]), dtype=float)
        N = np.asarray(model.coriolis(alpha[k], eta[k]), dtype=float).ravel()
        direct = M @ etadot[k] + N
        worst = max(worst, float(np.max(np.abs(direct - lhs[k])) / (1 + np.abs(direct).max())))
    return worst


# --- the regressor and its base parameters ---------------------------------------------------

def test_regressor_reproduces_the_printed_model():
    model = MKModel()
    reg = regressor_of(model)
    assert equation_error(model, reg, reg.standard_values()) < 1e-12
    # at other parameters: the printed model's own functions at those parameters
    import dataclasses

    from mkrobot.params import RobotParams

    values = {"mc": 9.1, "l": 0.09, "lc": 0.2, "rc": 0.05, "mo": 0.6, "mk": 1.5, "k1": 0.07,
              "k2": 0.03}
    other = MKModel(dataclasses.replace(RobotParams(), **values))
    assert equation_error(other, reg, reg.standard_values(values)) < 1e-12


def test_regressor_reproduces_the_derived_model_off_nominal(rigid):
    reg = regressor_of(rigid)
    assert equation_error(rigid, reg, reg.standard_values()) < 1e-12
    plant = rigid.with_quantities(PLANT)
    assert equation_error(plant, reg, reg.standard_values(PLANT)) < 1e-12
    # a wrong parameter vector is seen: the check is not vacuous
    wrong = reg.standard_values(PLANT) * 1.01
    assert equation_error(plant, reg, wrong) > 1e-4


def _fake(columns):
    """A regressor whose columns are ``columns(alpha, eta, etadot)`` (3 n, p)."""
    p = columns(*random_states(2, 0)).shape[1]
    return SimpleNamespace(names=tuple(f"p{j}" for j in range(p)), standard=tuple(range(p)),
                           pointwise=lambda a, e, ed: (columns(a, e, ed), None))


def _stack(*parts):
    return lambda a, e, ed: np.column_stack([f(a, e, ed) for f in parts])


def test_base_set_of_a_model_known_by_hand():
    # columns f, g, f + 2 g, h: rank 3, the third is pi3 folded into the first two
    f = lambda a, e, ed: np.repeat(np.sin(a), 3) * ed.ravel()      # noqa: E731
    g = lambda a, e, ed: np.repeat(np.cos(a), 3) * e.ravel()       # noqa: E731
    h = lambda a, e, ed: e.ravel() ** 2                            # noqa: E731
    base = base_parameters(_fake(_stack(f, g, lambda *s: f(*s) + 2 * g(*s), h)))
    assert base.rank == 3 and base.independent == (0, 1, 3) and base.dependent == (2,)
    assert np.array_equal(base.matrix, [[1, 0, 1, 0], [0, 1, 2, 0], [0, 0, 0, 1]])


def test_base_set_of_the_printed_model():
    reg = regressor_of(MKModel())
    base = base_parameters(reg)
    assert len(reg.standard) == 9 and base.rank == 7
    assert {reg.names[j] for j in base.dependent} == {"mk", "lc^2*mc"}
    # every motion: Y pi = Y_I beta, for any pi (new states, another seed)
    alpha, eta, etadot = random_states(40, 11)
    Y, _ = reg.pointwise(alpha, eta, etadot)
    pi = np.random.default_rng(5).uniform(0.5, 2.0, 9)
    assert np.allclose(Y @ pi, base.columns(Y) @ base.values(pi), rtol=0, atol=1e-10)
    # the friction and the first moment are base parameters of their own
    assert {"k1", "k2", "l*mc"} <= set(base.combinations())


def test_a_broken_regressor_is_detected():
    f = lambda a, e, ed: np.repeat(np.sin(a), 3) * ed.ravel()      # noqa: E731
    with pytest.raises(RegressorError, match="p1: not in the equations"):
        base_parameters(_fake(_stack(f, lambda a, e, ed: 0 * f(a, e, ed))))
    near = lambda a, e, ed: f(a, e, ed) + 3e-9 * e.ravel()         # noqa: E731
    with pytest.raises(RegressorError, match="neither independent nor an exact combination"):
        base_parameters(_fake(_stack(f, near)))


# --- recovery from simulated logs -------------------------------------------------------------

def _log(model, plant, path, t_end=60.0, conditions=None):
    options = SimulationOptions(trajectory=path, law="robust", t_end=t_end, sample_time=1e-3,
                                initial_state=start_state(path, model), plant=plant,
                                conditions=conditions or {}, error_limit=1.0)
    return log_of_run(simulate(options, model=model))


def test_exact_parameters_of_the_printed_model_from_a_noise_free_log():
    """The printed model as its own plant on the designed experiment, no noise: the base
    parameters to 1e-8."""
    model = MKModel()
    path = load_path(EXAMPLE / "experiment.toml")
    ident = identify(_log(model, None, path), model)
    truth = ident.nominal_base
    error = np.abs(ident.estimate.values - truth) / np.abs(truth)
    assert error.max() < 1e-8, error


@pytest.fixture(scope="module")
def noise_free(rigid):
    path = load_path(EXAMPLE / "experiment.toml")
    return identify(_log(rigid, rigid.with_quantities(PLANT), path), rigid)


def _errors(ident):
    truth = ident.true_base(PLANT)
    return dict(zip(ident.base.combinations(),
                    np.abs(ident.estimate.values - truth) / np.abs(truth)))


def test_a_robot_off_by_30_percent_from_a_noise_free_log(noise_free):
    """Every base parameter to 1e-8 (the issue's targets, 3 % and friction 15 %, with room)."""
    errors = _errors(noise_free)
    assert max(errors.values()) < 1e-8, errors
    fit = noise_free.fit.value_map
    assert abs(fit["k1"] / PLANT["k1"] - 1) < 0.15 and abs(fit["k2"] / PLANT["k2"] - 1) < 0.15
    # the identified model predicts the held-out torque better than the described one
    v = noise_free.validation
    assert v.identified.prediction_error < 0.2 * v.nominal.prediction_error


@pytest.mark.slow
def test_a_robot_off_by_30_percent_with_realistic_sensors(rigid):
    ident = _noisy_identification(rigid, 1)
    errors = _errors(ident)
    assert errors["k1"] < 0.15 and errors["k2"] < 0.15
    dominant = {k: e for k, e in errors.items() if k != "m_body*r_body^2"}
    assert max(dominant.values()) < 0.03, errors


def test_the_constrained_fit_of_a_noise_free_log(rigid):
    """A noise-free log's covariance is singular to rounding; the fit still converges, to
    the described robot (its own plant)."""
    options = SimulationOptions(trajectory="line", law="robust", t_end=60.0, sample_time=1e-3)
    ident = identify(log_of_run(simulate(options, model=rigid)), rigid)
    fit, described = ident.fit.value_map, rigid.quantity_values()
    assert all(abs(fit[n] / described[n] - 1) < 1e-6 for n in ident.fit.determined), fit


def _noisy_identification(rigid, seed: int):
    path = load_path(EXAMPLE / "experiment.toml")
    sensors = {"noise_std": (1e-3, 1e-3, 1e-2), "encoder_counts": 2048, "noise_seed": seed}
    return identify(_log(rigid, rigid.with_quantities(PLANT), path, conditions=sensors), rigid)


@pytest.mark.slow
def test_intervals_cover_the_truth_over_repeated_noisy_logs(rigid):
    """20 logs with independent noise: the fraction of 95 % intervals (7 per log) holding the
    true base parameter. At a true rate of 0.95, 140 intervals fall below 0.90 with
    probability about 0.4 % (if independent)."""
    covered = []
    for seed in range(20):
        ident = _noisy_identification(rigid, seed)
        low, high = ident.estimate.intervals.T
        truth = ident.true_base(PLANT)
        covered.append((low <= truth) & (truth <= high))
    rate = float(np.mean(covered))
    assert rate >= 0.90, (rate, np.mean(covered, axis=0))


# --- the log format -----------------------------------------------------------------------------

def test_log_round_trip_and_refusals():
    from mkrobot.identification.log import LogError

    model = MKModel()
    options = SimulationOptions(trajectory="line", law="robust", t_end=0.02, sample_time=1e-3,
                                conditions={"noise_std": (1e-3, 1e-3, 1e-2), "noise_seed": 2})
    log = log_of_run(simulate(options, model=model))
    back = parse_log(log.csv())
    assert np.allclose(back.measured, log.measured, rtol=1e-11, atol=1e-14)
    assert np.allclose(back.u, log.u, rtol=1e-11, atol=1e-14)
    assert not np.allclose(log.measured, log.true)          # the noise is in the log
    lines = log.csv().splitlines()
    assert lines[1].split(",")[:3] == ["s", "N m", "N m"]
    bad_unit = "\n".join([lines[0], lines[1].replace("N m", "N", 1), *lines[2:]])
    with pytest.raises(LogError, match="u1"):
        parse_log(bad_unit, "bad.csv")
    renamed = "\n".join([lines[0].replace("eta3", "eta4", 1), *lines[1:]])
    with pytest.raises(LogError, match="eta3"):
        parse_log(renamed, "missing.csv")


# --- the command line ---------------------------------------------------------------------------

def _main(capsys, *argv):
    code = main(["--quiet", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def line_log(tmp_path_factory):
    """A noise-free log of the printed model on the line: 60 s (and its first 20 s)."""
    folder = tmp_path_factory.mktemp("logs")
    model = MKModel()
    options = SimulationOptions(trajectory="line", law="robust", t_end=60.0, sample_time=1e-3)
    log = log_of_run(simulate(options, model=model))
    (folder / "line.csv").write_text(log.csv())
    (folder / "short.csv").write_text(log.part(0.0, 20.0).csv())
    return folder


def test_cli_refuses_a_short_or_unexciting_log_in_one_line(capsys, line_log, tmp_path):
    out = tmp_path / "id.toml"
    code, _, err = _main(capsys, "identify", line_log / "short.csv", "--out", out)
    assert code == 2 and err.count("\n") == 1
    assert "too short" in err and "condition number" in err and not out.exists()
    code, _, err = _main(capsys, "identify", line_log / "line.csv", "--out", out,
                         "--max-condition", "100")
    assert code == 2 and err.count("\n") == 1
    assert "not exciting enough" in err and re.search(r"condition number is \d", err)
    assert not out.exists()
    # a robot at rest for 60 s: nothing excited, refused at the default threshold
    from mkrobot.identification.log import ExperimentLog

    t = np.arange(60001) * 1e-3
    rest = ExperimentLog(t, np.zeros((len(t), 2)), np.zeros((len(t), 8)))
    (tmp_path / "rest.csv").write_text(rest.csv())
    code, _, err = _main(capsys, "identify", tmp_path / "rest.csv", "--out", out)
    assert code == 2 and err.count("\n") == 1
    assert "not exciting enough: the base regressor's condition number is inf" in err


def test_cli_writes_params_json_and_study(capsys, line_log, tmp_path):
    out, js, study = tmp_path / "id.toml", tmp_path / "id.json", tmp_path / "study.toml"
    code, stdout, _ = _main(capsys, "identify", line_log / "line.csv", "--out", out,
                            "--json", js, "--study-out", study)
    assert code == 0 and "7 base parameters" in stdout
    data = json.loads(js.read_text())
    assert len(data["base_parameters"]) == 7
    assert set(data["base_parameters"][0]) >= {"expression", "value", "stderr", "interval"}
    assert data["condition_number"] > 1 and "validation" in data
    from mkrobot.params import load_params
    from mkrobot.studies.spec import load_spec

    params = load_params(out)
    assert abs(params.mc - 7.0) < 1e-6 and abs(params.k1 - 0.05) < 1e-8
    spec = load_spec(study)
    assert spec.runs == 1000 and spec.draws.plant_uniform
    # a parameter file's [controller] table is the controller's configuration: carried over
    source = tmp_path / "mine.toml"
    source.write_text('mc = 7.0\n\n[controller]\noutput = "axle"\n')
    code, _, err = _main(capsys, "identify", line_log / "line.csv", "--params", source,
                         "--out", out)
    assert code == 0, err
    assert tomllib.loads(out.read_text())["controller"] == {"output": "axle"}
    assert abs(load_params(out).mc - 7.0) < 1e-6


@pytest.mark.parametrize("argv, message", [
    (["identify", "missing.csv", "--out", "o.toml"], "cannot read"),
    (["identify", "log.csv", "--out", "o.toml", "--duration", "30"], "not an option"),
    (["identify", "design", "--out", "p.toml", "--json", "x.json"], "not an option"),
    (["identify", "design", "--out", "p.toml", "--duration", "5"], "--duration"),
    (["identify", "design", "--out", "p.txt"], "extension"),
    (["simulate", "--trajectory", "line", "--law", "robust", "--log", "l.csv"],
     "needs --sample-time"),
])
def test_cli_bad_input_exits_2_in_one_line(capsys, tmp_path, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "log.csv").write_text("t\n")
    code, _, err = _main(capsys, *argv)
    assert code == 2 and err.count("\n") == 1 and message in err, err
    assert not any(p.suffix == ".toml" for p in tmp_path.iterdir())


def test_the_identified_description_reads_back(rigid, tmp_path):
    from mkrobot.identification.writing import description_toml, description_with

    robot = description_with(rigid.robot, PLANT)
    path = tmp_path / "r.toml"
    path.write_text(description_toml(robot, "a comment"))
    again = DerivedModel(load_robot(path)).quantity_values()
    want = rigid.with_quantities(PLANT).quantity_values()
    assert all(abs(again[k] - want[k]) <= 1e-15 * abs(want[k]) for k in want)
    with pytest.raises(ValueError, match="not a quantity"):
        description_with(rigid.robot, {"m_nothing": 1.0})


@pytest.mark.slow
def test_the_loop_simulate_log_identify_generate_simulate(capsys, tmp_path, monkeypatch):
    """examples/identify/README.md's loop through the command line."""
    monkeypatch.chdir(tmp_path)
    code, _, err = _main(capsys, "simulate", "--robot", PAPER, "--plant-params",
                         EXAMPLE / "plant.toml", "--path", EXAMPLE / "experiment.toml",
                         "--law", "robust", "--t-end", "60", "--sample-time", "0.001",
                         "--noise-std", "1e-3", "1e-3", "1e-2", "--encoder-counts", "2048",
                         "--error-limit", "1", "--log", "log.csv")
    assert code == 0, err
    assert read_log("log.csv").duration == 60.0
    code, out, err = _main(capsys, "identify", "log.csv", "--robot", PAPER, "--out",
                           "identified.toml", "--json", "id.json", "--plot", "id.png",
                           "--study-out", "study.toml", "--study-runs", "200")
    assert code == 0, err
    assert Path("id.png").stat().st_size > 10_000
    code, _, err = _main(capsys, "study", "study.toml", "--out", "study")
    assert code == 0, err
    group, = json.loads(Path("study/summary.json").read_text())["groups"]
    assert group["runs"] == 200 and group["survival"] >= 0.99
    code, _, err = _main(capsys, "generate", "--robot", "identified.toml", "--out", "gen")
    assert code == 0 and Path("gen/mk_controller.h").is_file(), err
    code, out, err = _main(capsys, "simulate", "--robot", "identified.toml", "--plant-params",
                           EXAMPLE / "plant.toml", "--path", EXAMPLE / "experiment.toml",
                           "--law", "robust", "--t-end", "60", "--sample-time", "0.001")
    assert code == 0 and "completed=True" in out, err


def test_a_log_with_sensors_carries_the_estimate_and_the_raw_readings(rigid, tmp_path):
    """With sensors the log's measured state is the estimator's (the state the controller
    saw, as the C loop recorded it), the raw encoder counts and IMU readings ride beside it,
    and the reader ignores them by name."""
    from mkrobot.identification.log import RAW_COLUMNS
    from mkrobot.sensors.description import load_sensors

    sensors = load_sensors(ROOT / "examples" / "sensors" / "typical.toml")
    path = load_path(EXAMPLE / "experiment.toml")
    options = SimulationOptions(trajectory=path, law="robust", t_end=3.0, sample_time=1e-3,
                                sensors=sensors, error_limit=1.0,
                                initial_state=start_state(path, rigid))
    result = simulate(options, model=rigid)
    log = log_of_run(result)
    assert np.array_equal(log.measured, result.seen) and np.array_equal(log.raw, result.raw)
    assert not np.array_equal(log.measured, log.true)          # an estimate, not the truth
    counts = log.raw[:, :2]
    assert np.array_equal(counts, np.round(counts)) and np.any(counts != 0)
    file = tmp_path / "log.csv"
    file.write_text(log.csv())
    back = read_log(file)
    assert set(back.ignored) == {name for name, _ in RAW_COLUMNS}
    assert np.allclose(back.measured, log.measured, rtol=1e-11, atol=1e-13)
