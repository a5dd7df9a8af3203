"""Simulation layer: trajectories, the closed loop in C and in CasADi, CVODES reference,
failure detection, figures."""
import dataclasses
import json
import math
import re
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
@pytest.mark.slow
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


def test_paper_figures_and_metrics():
    rows, images = paper_figures()
    assert set(images) == {f"{s.stem}.png" for s in PAPER_SCENARIOS}
    assert all(data[:8] == b"\x89PNG\r\n\x1a\n" for data in images.values())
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


# ---- the plant is not the controller; conditions of a real robot --------------------------

import ctypes  # noqa: E402

from mkrobot.model import MKModel  # noqa: E402
from mkrobot.runtime import loop as loop_module  # noqa: E402
from mkrobot.runtime.compiled import load_controller  # noqa: E402
from mkrobot.runtime.plant_source import PLANT_HEADER, PLANT_SOURCE, plant_header, plant_source  # noqa: E402
from mkrobot.simulation import simulate as simulate_module  # noqa: E402
from mkrobot.simulation.conditions import Conditions  # noqa: E402
from mkrobot.simulation.options import OptionError  # noqa: E402
from mkrobot.simulation.outcome import outcome_from_rows  # noqa: E402
from mkrobot.simulation.plant import PAPER_FAMILY, generalized_disturbance  # noqa: E402
from mkrobot.simulation.reference_loop import Xoshiro  # noqa: E402

SHORT = dict(trajectory="narrow_ellipse", law="robust", t_end=3.0)


def same_run(a, b):
    return (a.failure_code == b.failure_code and np.array_equal(a.states, b.states)
            and np.array_equal(a.u, b.u) and np.array_equal(a.q, b.q))


def test_plant_sources_are_current():
    """The checked-in plant kernel is what the plant families emit today."""
    assert PLANT_SOURCE.read_text() == plant_source()
    assert PLANT_HEADER.read_text() == plant_header()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_plant_kernel_is_the_model(seed):
    """The emitted family (parameters as inputs, LDL^T solve) equals MKModel.dynamics (ca.solve)
    for random parameters and states."""
    rng = np.random.default_rng(seed)
    fn = PAPER_FAMILY.function()
    for _ in range(20):
        params = RobotParams(**{k: v * rng.uniform(0.5, 1.5) for k, v in RobotParams().as_dict().items()})
        model = MKModel(params)
        s, u = ca.SX.sym("s", 8), ca.SX.sym("u", 2)
        ref = ca.Function("f", [s, u], [model.dynamics(s, u)])
        S, U = rng.uniform(-3, 3, 8), rng.uniform(-5, 5, 2)
        got = np.array(fn(S, U, PAPER_FAMILY.vector(params), np.zeros(3))).ravel()
        want = np.array(ref(S, U)).ravel()
        np.testing.assert_allclose(got, want, rtol=1e-11, atol=1e-11)


def test_disturbance_enters_by_virtual_power():
    """Derived from the kinematics and B: a body torque acts on alpha' = eta3/R, a wheel torque
    against the ground on phi_i' + alpha'; in the model's scaling B = d^2 d(phi')/d(eta)."""
    p = RobotParams()
    s, w = ca.SX.sym("s", 8), ca.SX.sym("w", 3)
    force = ca.Function("F", [s, w], [generalized_disturbance(MKModel(p), s, w)])
    tb, t1, t2 = 0.3, -0.7, 1.1
    got = np.array(force(np.zeros(8), [tb, t1, t2])).ravel()
    hand = p.d**2 * np.array([2 * t1 / p.R, 2 * t2 / p.R, (tb + t1 + t2) / p.R])
    np.testing.assert_allclose(got, hand, rtol=1e-14)
    # the same map applied to wheel torques against the body is B u (no alpha' term)
    B = np.array(MKModel(p).input_matrix())
    np.testing.assert_allclose(B @ [t1, t2], hand - p.d**2 * (tb + t1 + t2) / p.R * np.eye(3)[2],
                               rtol=1e-14, atol=1e-16)


@pytest.mark.parametrize("trajectory", ["wide_ellipse", "narrow_ellipse"])
def test_plant_equal_to_controller_reproduces_the_run(trajectory):
    """The plant kernel with the controller's own parameters gives the run of the controller's
    mk_dynamics_f64 to rounding (different solves of the same M)."""
    base = SimulationOptions(trajectory, "robust")
    a, b = simulate(base), simulate(dataclasses.replace(base, plant=RobotParams()))
    assert a.completed and b.completed
    assert np.abs(a.states - b.states).max() < 1e-12
    assert np.abs(a.u - b.u).max() < 1e-12 * (1 + np.abs(a.u).max())


def test_mismatched_plant_changes_the_run_and_matches_the_reference():
    options = SimulationOptions(**SHORT, plant=RobotParams(mc=8.0, l=0.1))
    c = simulate(options)
    py = simulate(dataclasses.replace(options, backend="casadi"))
    assert np.abs(c.states - py.states).max() < 1e-9
    assert np.abs(c.u - simulate(SimulationOptions(**SHORT)).u).max() > 1e-3


CONDITIONS = {
    "torque limit": dict(conditions=Conditions(torque_limit=2.0)),
    "torque limit, sampled": dict(sample_time=0.005, conditions=Conditions(torque_limit=2.0)),
    "rate limit": dict(sample_time=0.01, conditions=Conditions(torque_rate_limit=20.0)),
    "noise": dict(sample_time=0.005, conditions=Conditions(noise_std=(1e-3, 1e-3, 1e-2),
                                                            noise_seed=5)),
    "encoders": dict(sample_time=0.005, conditions=Conditions(encoder_counts=512)),
    "delay": dict(sample_time=0.01, conditions=Conditions(delay_samples=2)),
    "disturbance step": dict(conditions=Conditions(disturbance=(0.5, 0.2, -0.1),
                                                   disturbance_start=1.0)),
    "all, sampled": dict(sample_time=0.004, step=0.002, plant=RobotParams(mk=2.2),
                         conditions=Conditions(torque_limit=3.0, torque_rate_limit=50.0,
                                               noise_std=(1e-4, 1e-4, 1e-3), noise_seed=9,
                                               encoder_counts=2048, delay_samples=1,
                                               disturbance=(0.1, 0.0, 0.05))),
}


@pytest.mark.parametrize("name", CONDITIONS)
def test_c_conditions_match_the_python_reference(name):
    """Each condition in the C loop equals its independent Python implementation."""
    options = SimulationOptions(**{**SHORT, "t_end": 2.0}, **CONDITIONS[name])
    c = simulate(options)
    py = simulate(dataclasses.replace(options, backend="casadi"))
    assert c.failure_code == py.failure_code and len(c.t) == len(py.t)
    assert np.abs(c.states - py.states).max() < 1e-9
    assert np.abs(c.u - py.u).max() < 1e-9
    assert abs(c.outcome.peak_torque - py.outcome.peak_torque) < 1e-9
    assert not same_run(c, simulate(dataclasses.replace(options, conditions=Conditions(),
                                                        plant=None)))


def test_saturation_caps_the_torque():
    free = simulate(SimulationOptions("narrow_ellipse", "original"))
    assert free.outcome.peak_torque > 10
    for limit in (10.0, 2.0):
        r = simulate(SimulationOptions("narrow_ellipse", "original",
                                       conditions=Conditions(torque_limit=limit)))
        assert np.abs(r.u).max() <= limit and r.outcome.peak_torque == np.abs(r.u).max()


def test_rate_limit_bounds_each_change():
    ts, rate = 0.01, 20.0
    r = simulate(SimulationOptions(**SHORT, sample_time=ts,
                                   conditions=Conditions(torque_rate_limit=rate)))
    steps = np.abs(np.diff(np.vstack([np.zeros(2), r.u]), axis=0))
    assert steps.max() <= rate * ts * (1 + 1e-12)
    assert steps.max() > 0.99 * rate * ts          # the limit is active


def test_zero_noise_is_no_noise_and_delay_zero_is_the_zoh():
    base = SimulationOptions(**SHORT, sample_time=0.005)
    zoh = simulate(base)
    for conditions in (Conditions(noise_std=(0.0, 0.0, 0.0), noise_seed=123),
                       Conditions(delay_samples=0, encoder_counts=None)):
        assert same_run(zoh, simulate(dataclasses.replace(base, conditions=conditions)))


def test_delay_applies_the_first_command_k_samples_late():
    base = SimulationOptions(**SHORT, sample_time=0.01)
    zoh = simulate(base)
    for k in (1, 3):
        late = simulate(dataclasses.replace(base, conditions=Conditions(delay_samples=k)))
        assert np.all(late.u[:k] == 0.0)
        assert np.array_equal(late.u[k], zoh.u[0])      # same measurement at t = 0
        assert not same_run(late, zoh)


def test_noise_is_seeded_and_grows_the_error():
    base = SimulationOptions("wide_ellipse", "robust", t_end=15.0, sample_time=0.001)
    runs = {}
    for std, seed in ((1e-4, 1), (1e-4, 1), (1e-4, 2), (1e-3, 1)):
        runs.setdefault((std, seed), []).append(simulate(dataclasses.replace(
            base, conditions=Conditions(noise_std=(std, std, 10 * std), noise_seed=seed))))
    assert same_run(*runs[(1e-4, 1)])
    assert not same_run(runs[(1e-4, 1)][0], runs[(1e-4, 2)][0])
    quiet = simulate(base)
    torque_spread = {key: np.std(np.diff(r[0].u[:, 0])) for key, r in runs.items()}
    assert torque_spread[(1e-3, 1)] > 3 * torque_spread[(1e-4, 1)] > 3 * np.std(np.diff(quiet.u[:, 0]))


def test_encoder_quantization_converges_to_exact():
    base = SimulationOptions(**SHORT, sample_time=0.005)
    exact = simulate(base)
    deviation = {}
    for counts in (64, 4096, 2**22):
        r = simulate(dataclasses.replace(base, conditions=Conditions(encoder_counts=counts)))
        deviation[counts] = np.abs(r.states[:, :2] - exact.states[:, :2]).max()
    assert deviation[64] > deviation[4096] > deviation[2**22]
    assert deviation[2**22] < 1e-5


def test_body_disturbance_shifts_the_swing():
    """A constant torque tau on the body moves the swing by asin(tau / (mc g l)): on the line
    (no turning, w = 0) with the motion tracked in both runs, row 3 of M eta' + N = F keeps
    only the gravity term, mc g l d^2/R sin(alpha) = d^2/R tau."""
    p = RobotParams()
    base = SimulationOptions("line", "robust")
    nominal = simulate(base)
    late = nominal.t > 15
    for tau in (-0.1, 0.1):
        r = simulate(dataclasses.replace(base, conditions=Conditions(disturbance=(tau, 0, 0))))
        assert r.completed
        shift = np.mean(r.states[late, 4] - nominal.states[late, 4])
        expected = np.arcsin(tau / (p.mc * p.gravity * p.l))
        assert abs(shift - expected) < 0.05 * abs(expected)


def test_disturbance_step_starts_at_its_time():
    base = SimulationOptions(**SHORT, plant=RobotParams())      # both through the plant kernel
    nominal = simulate(base)
    r = simulate(dataclasses.replace(base, conditions=Conditions(disturbance=(0, 0.3, 0.3),
                                                                 disturbance_start=1.5)))
    # the last RK4 stage of the step ending at 1.5 s already feels it
    before, after = r.t < 1.4995, r.t > 1.6
    assert np.array_equal(r.states[before], nominal.states[before])
    assert np.abs(r.states[after] - nominal.states[after]).max() > 1e-4


def test_c_metrics_equal_metrics_of_the_rows():
    for options in (SimulationOptions("wide_ellipse", "robust", t_end=14.0),
                    SimulationOptions("wide_ellipse", "original", sample_time=0.01, t_end=12.0),
                    SimulationOptions("line", "original")):
        r = simulate(options)
        rows = outcome_from_rows(r.failure_code, r.t, r.states, r.u, r.ref, options.metrics_after,
                                 r.sim_wall_s)
        # sums: C adds in order, numpy pairwise
        exact = dict(sim_wall_s=0, rms_error_after=0, rms_torque=0)
        assert dataclasses.replace(rows, **exact) == dataclasses.replace(r.outcome, **exact)
        for name in ("rms_error_after", "rms_torque"):
            if getattr(rows, name) is not None:
                assert math.isclose(getattr(rows, name), getattr(r.outcome, name),
                                    rel_tol=1e-12), name


def test_record_every_keeps_rows_and_metrics():
    full = simulate(SimulationOptions(**SHORT))
    sparse = simulate(SimulationOptions(**SHORT, record_every=7))
    keep = np.r_[np.arange(0, len(full.t), 7), len(full.t) - 1]
    keep = np.unique(keep)
    assert np.array_equal(sparse.t, full.t[keep]) and np.array_equal(sparse.states, full.states[keep])
    assert dataclasses.replace(sparse.outcome, sim_wall_s=0) == dataclasses.replace(full.outcome, sim_wall_s=0)


def test_chunked_run_is_the_whole_run(monkeypatch):
    """A run fed its reference in chunks (long runs) equals the run fed at once."""
    options = SimulationOptions(**SHORT, sample_time=0.004, conditions=Conditions(
        noise_std=(1e-4, 1e-4, 1e-3), delay_samples=2, torque_rate_limit=40.0))
    whole = simulate(options)
    monkeypatch.setattr(loop_module, "CHUNK_STEPS", 97)
    monkeypatch.setattr(simulate_module, "CHUNK_STEPS", 97)
    chunked = simulate(options)
    assert same_run(whole, chunked) and np.array_equal(whole.ref, chunked.ref)


def test_prng_streams_agree_and_are_standard_normal():
    library = load_controller().library
    fill = library.mk_rng_fill_normal
    fill.restype, fill.argtypes = None, [ctypes.c_uint64, ctypes.c_int64,
                                         ctypes.POINTER(ctypes.c_double)]
    for seed in (0, 1, 2**64 - 1):
        out = np.zeros(100_000)
        fill(seed, out.size, out.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
        rng = Xoshiro(seed)
        assert np.array_equal(out[:2000], [rng.normal() for _ in range(2000)])
        # 100 000 draws: the mean's standard error is 0.0032, the variance's 0.0045
        assert abs(out.mean()) < 0.02 and abs(out.var() - 1) < 0.03
        assert abs(np.mean(np.abs(out) < 1.0) - 0.6827) < 0.01


# ---- issue 9: run length, memory, sane bounds; issue 10: vectors, JSON, CSV -----------------

def test_options_accept_vectors_and_validate_at_construction():
    a = SimulationOptions(eps=(0.05, 0.05), initial_state=np.array(COMMON_INITIAL_STATE),
                          gains=[7, 20, 20, 7, 20, 20],
                          conditions=dict(noise_std=np.array([0, 0, 0.0])))
    assert a.eps == Damping(0.05, 0.05) and a.initial_state == COMMON_INITIAL_STATE
    assert isinstance(a.conditions, Conditions)
    for bad, key in ((dict(eps=(-1, 1)), "eps"), (dict(eps=[0.1]), "eps"),
                     (dict(initial_state=np.zeros(7)), "initial_state"),
                     (dict(gains=(1, 2)), "gains"), (dict(t_end=10, sample_time=3), "t_end"),
                     (dict(sample_time=1e300), "sample_time"), (dict(record_every=0), "record_every"),
                     (dict(conditions=dict(noise_std=(1, 1, 1))), "noise_std"),
                     (dict(sample_time=0.01, conditions=dict(delay_samples=65)), "delay_samples")):
        with pytest.raises(OptionError) as info:
            SimulationOptions(**bad)
        assert info.value.key == key


def test_run_length_is_what_was_asked():
    for t_end, sample_time in ((3.0, 1.0), (2.0, None), (0.9, 0.3)):
        r = simulate(SimulationOptions("wide_ellipse", "robust", t_end=t_end,
                                       sample_time=sample_time))
        assert r.completed and math.isclose(r.t[-1], t_end) and r.outcome.t_end == r.t[-1]
    # the combination, refused at 10 s, runs at 9 s and is not "completed"
    unstable = simulate(SimulationOptions("wide_ellipse", "robust", t_end=9.0, sample_time=3.0))
    assert not unstable.completed and unstable.outcome.t_fail < 9.0
    assert unstable.outcome.failure_kind in ("MK_SIM_LOST_TRACK", "MK_SIM_DIVERGED")


def test_error_limit_fails_a_run_that_lost_the_path():
    r = simulate(SimulationOptions("narrow_ellipse", "robust", error_limit=0.1))
    free = simulate(SimulationOptions("narrow_ellipse", "robust"))
    assert free.completed and free.outcome.max_error > 0.1
    assert not r.completed and r.outcome.failure_kind == "MK_SIM_LOST_TRACK"
    first = free.t[np.argmax(free.error > 0.1)]
    assert r.outcome.t_fail == first and r.outcome.max_error > 0.1


def test_failure_at_t0_reports_the_error_at_t0():
    start = (0.3, -0.4, -1, 1, 0, 0, 0, 0)
    for sample_time in (None, 0.01):
        r = simulate(SimulationOptions("line", "original", initial_state=start,
                                       sample_time=sample_time))
        assert r.outcome.t_fail == 0.0 and r.outcome.failure_kind == "MK_ERR_SINGULAR"
        assert math.isclose(r.outcome.final_error, 0.5) and math.isclose(r.outcome.max_error, 0.5)


@pytest.mark.parametrize("args,fragment", [
    (["--sample-time", "1e300"], "--sample-time 1e+300: longer than the run"),
    (["--sample-time", "100"], "--sample-time 100: longer than the run"),
    (["--t-end", "10", "--sample-time", "3"], "--t-end 10: must be a whole number of --sample-time"),
    (["--step", "1e-6"], "--step 1e-06: 25000002 rows"),
    (["--step", "1e-9"], "--record-every >= "),
    (["--noise-std", "1", "1", "1"], "--noise-std 1 1 1: needs --sample-time"),
    (["--torque-limit", "-2"], "--torque-limit -2: must be positive"),
    (["--sample-time", "0.01", "--delay-samples", "99"], "--delay-samples 99: must be in 0..64"),
    (["--record-every", "0"], "--record-every 0: must be >= 1"),
    (["--plant-params", "/nonexistent.toml"], "--plant-params /nonexistent.toml: cannot read"),
])
def test_simulate_cli_bad_run_options(args, fragment):
    proc = run_cli("simulate", "--trajectory", "wide_ellipse", "--law", "robust", *args)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and fragment in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr


def test_simulate_cli_failed_run_is_exit_1(tmp_path):
    proc = run_cli("simulate", "--trajectory", "wide_ellipse", "--law", "robust", "--t-end", "9",
                   "--sample-time", "3", "--json", str(tmp_path / "r.json"))
    data = json.loads((tmp_path / "r.json").read_text())
    assert proc.returncode == 1 and not data["completed"] and data["t_fail"] < 9
    assert data["failure_kind"] in ("MK_SIM_LOST_TRACK", "MK_SIM_DIVERGED")


def test_long_fine_run_records_every_kth(tmp_path):
    proc = run_cli("simulate", "--trajectory", "wide_ellipse", "--law", "robust", "--t-end", "2",
                   "--step", "1e-5", "--record-every", "1000", "--csv", str(tmp_path / "r.csv"))
    assert proc.returncode == 0, proc.stderr
    rows = (tmp_path / "r.csv").read_text().splitlines()[2:]
    assert len(rows) == 201 and math.isclose(float(rows[-1].split(",")[0]), 2.0)


def test_run_repeats_from_its_json_bitwise(tmp_path):
    plant = tmp_path / "plant.toml"
    plant.write_text("mc = 7.5\nk1 = 0.06\n")
    first = ["simulate", "--trajectory", "narrow_ellipse", "--law", "robust", "--eps", "0.02",
             "0.03", "--t-end", "3", "--sample-time", "0.005", "--noise-std", "1e-4", "1e-4",
             "1e-3", "--noise-seed", "77", "--torque-limit", "4", "--delay-samples", "1",
             "--encoder-counts", "4096", "--disturbance", "0.1", "0", "0", "--plant-params",
             str(plant)]
    a = run_cli(*first, "--json", str(tmp_path / "a.json"), "--csv", str(tmp_path / "a.csv"))
    b = run_cli("simulate", "--from-json", str(tmp_path / "a.json"), "--json",
                str(tmp_path / "b.json"), "--csv", str(tmp_path / "b.csv"))
    assert a.returncode == b.returncode == 0, a.stderr + b.stderr
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    ja, jb = (json.loads((tmp_path / f).read_text()) for f in ("a.json", "b.json"))
    ja.pop("sim_wall_s"), jb.pop("sim_wall_s")
    assert ja == jb
    run = ja["run"]
    assert run["plant_params"]["mc"] == 7.5 and run["plant_params"]["k1"] == 0.06
    assert run["plant_params"]["R"] == RobotParams().R and run["noise_seed"] == 77
    assert run["params"] == RobotParams().as_dict() and ja["mkrobot_version"]
    # the summary line is rounded
    for token in a.stdout.split("\n")[0].split():
        value = token.split("=")[1]
        if re.fullmatch(r"[-+.0-9e]+", value):
            digits = re.sub(r"e.*", "", value).replace(".", "").replace("-", "").lstrip("0")
            assert len(digits) <= 3, token


def test_from_json_overrides_and_bad_files(tmp_path):
    a = run_cli("simulate", "--trajectory", "wide_ellipse", "--law", "robust", "--t-end", "1",
                "--json", str(tmp_path / "a.json"))
    assert a.returncode == 0
    b = run_cli("simulate", "--from-json", str(tmp_path / "a.json"), "--t-end", "0.5", "--json", "-")
    assert b.returncode == 0 and json.loads(b.stdout)["t_end"] == 0.5
    (tmp_path / "bad.json").write_text("{}")
    c = run_cli("simulate", "--from-json", str(tmp_path / "bad.json"))
    assert c.returncode == 2 and "no 'run' record" in c.stderr
    d = run_cli("simulate", "--law", "robust")
    assert d.returncode == 2 and "--trajectory" in d.stderr


def test_reference_loop_refuses_the_input_map_singularity_as_the_c_api_does():
    """Near alpha* (M33 = M13) both backends' controllers answer MK_ERR_INPUT_MAP_SINGULAR.

    (Exactly at alpha* with q = 0 the plain derivation of the reference has the removable
    0 * inf that the emitted C avoids; a run never lands there.)"""
    from mkrobot.emission.singularity import singular_angles
    from mkrobot.runtime.compiled import load_controller
    from mkrobot.simulation.reference_loop import _Loop

    model = MKModel()
    loop = _Loop(SimulationOptions("narrow_ellipse", "robust"), model)
    c = load_controller(precision="f64")
    ref = np.zeros(8)
    gains = np.array(loop.gains)
    for alpha_star in singular_angles(model):
        for offset, q in ((0.0, 0.3), (1e-9, -0.2), (0.05, 0.3), (0.05, 0.0)):
            s = np.array([0.1, 0.2, -1, 1, alpha_star + offset, 0.05, 0.07, 0.02])
            _, _, code = loop.control(s, q, ref)
            c_code, _ = c.control(s, q, ref, gains, loop.eps)
            assert code == c_code, (alpha_star, offset, q, code, c_code)
            assert (code == 6) == (offset < 1e-3)
