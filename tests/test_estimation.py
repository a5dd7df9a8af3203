"""The estimation layer: the estimator's design (gain, bound), its C (mk_est_*) against its
CasADi reference and under the API's contract, and the closed loop: from a wrong start it
converges, and its error stays within its stated bound on a robot that is its model."""
import ctypes
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from mkrobot.estimation import filter as est
from mkrobot.estimation.design import _l1_gain, design_estimator
from mkrobot.model import MKModel
from mkrobot.model.mechanics import DerivedModel, load_robot
from mkrobot.runtime.compiled import generated_for, load_controller
from mkrobot.sensors.description import load_sensors
from mkrobot.simulation.options import SimulationOptions
from mkrobot.simulation.simulate import loop_config, reference_table, resolved, simulate

ROOT = Path(__file__).resolve().parent.parent
TYPICAL = load_sensors(ROOT / "examples" / "sensors" / "typical.toml")
RIGID = DerivedModel(load_robot(ROOT / "examples" / "robots" / "paper.toml"))
MODELS = pytest.mark.parametrize("model", [MKModel(), RIGID], ids=["printed", "rigid"])
TS = 1e-3


# --- design ---------------------------------------------------------------------------------

@MODELS
@pytest.mark.parametrize("ts", [1e-3, 1e-2])
def test_design_is_stable_and_states_a_bound(model, ts):
    d = design_estimator(model, TYPICAL, ts)
    K = d.gain_matrix()
    assert K.shape == (9, 8) and np.all(np.isfinite(K))
    assert all(b > 0 for b in d.bound)
    # the swing's offset is the accelerometer's forward bias read as tilt
    assert abs(d.offset[2]) == pytest.approx(TYPICAL.accelerometer.bias[0] / 9.81, rel=0.1)
    # the wheel angles' rounding bound is about one count, never less than half
    q = TYPICAL.encoders.quantum
    assert q / 2 <= d.quantization[0] <= 2 * q


def test_l1_gain_is_reached_by_the_worst_input():
    """``sum_j |A^j B|`` is the most |e_i| takes from inputs bounded by 1: the input
    ``v_j = sign((A^(n - j) B)_i)`` reaches it (up to the tail beyond n)."""
    rng = np.random.default_rng(3)
    A = rng.normal(size=(4, 4))
    A *= 0.9 / np.abs(np.linalg.eigvals(A)).max()
    B = rng.normal(size=(4, 2))
    bound = _l1_gain(A, B)
    n = 400
    powers = [np.linalg.matrix_power(A, j) @ B for j in range(n)]
    for i in range(4):
        e = np.zeros(4)
        for j in reversed(range(n)):
            e = A @ e + B @ np.sign(powers[j][i])
        assert e[i] == pytest.approx(bound[i], rel=1e-6)


def test_an_ideal_description_has_no_estimator():
    with pytest.raises(ValueError, match="ideal"):
        design_estimator(MKModel(), load_sensors(ROOT / "examples" / "sensors" / "ideal.toml"),
                         TS)


# --- the C API --------------------------------------------------------------------------------

class EstState(ctypes.Structure):
    _fields_ = [("s", ctypes.c_double * 8), ("gyro_bias", ctypes.c_double * 3)]


class EstConfig(ctypes.Structure):
    _fields_ = [("gains", ctypes.c_double * 72), ("counts_per_turn", ctypes.c_double),
                ("imu_position", ctypes.c_double * 3)]


class EstState32(ctypes.Structure):
    _fields_ = [("s", ctypes.c_float * 8), ("gyro_bias", ctypes.c_float * 3)]


class EstConfig32(ctypes.Structure):
    _fields_ = [("gains", ctypes.c_float * 72), ("counts_per_turn", ctypes.c_float),
                ("imu_position", ctypes.c_float * 3)]


def api(model, precision="f64"):
    lib = load_controller(generated_for(model), precision).library
    real = ctypes.c_double if precision == "f64" else ctypes.c_float
    St, Cf = (EstState, EstConfig) if precision == "f64" else (EstState32, EstConfig32)
    P = ctypes.POINTER(real)
    step = getattr(lib, f"mk_est_step_{precision}")
    step.argtypes = [ctypes.POINTER(St), P, P, P, P, ctypes.POINTER(Cf), real, P]
    init = getattr(lib, f"mk_est_init_{precision}")
    init.argtypes = [ctypes.POINTER(St), P, P, P, ctypes.POINTER(Cf)]
    predict = getattr(lib, f"mk_est_predict_{precision}")
    predict.argtypes = [P, P, real, P]
    for f in (step, init, predict):
        f.restype = ctypes.c_int
    return init, step, predict, St, Cf, real


def arr(values, real):
    return (real * len(values))(*values)


def config(design, Cf, real):
    c = Cf()
    c.gains[:] = list(design.gains)
    c.counts_per_turn = design.config[0]
    c.imu_position[:] = list(design.config[1:])
    return c


@MODELS
@pytest.mark.parametrize("precision,bound", [("f64", 1e-11), ("f32", 2e-4)])
def test_c_estimator_equals_its_reference(model, precision, bound):
    """mk_est_init, mk_est_step and mk_est_predict against the CasADi functions they are
    emitted from, at random readings and states (relative to the values' size)."""
    init, step, predict, St, Cf, real = api(model, precision)
    design = design_estimator(model, TYPICAL, TS)
    fns = est.functions(model)
    cfg = config(design, Cf, real)
    rng = np.random.default_rng(8)
    for _ in range(40):
        s = np.r_[rng.uniform(-1, 1, 4), rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5, 3)]
        x = np.r_[s, rng.uniform(-0.01, 0.01, 3)]
        counts = np.floor(rng.uniform(-3000, 3000, 2))
        gyro, acc, u = rng.uniform(-1, 1, 3), rng.normal([0, 0, 9.8], 1.0), rng.uniform(-3, 3, 2)
        st = St()
        st.s[:], st.gyro_bias[:] = list(x[:8]), list(x[8:])
        out = arr([0.0] * 8, real)
        code = step(ctypes.byref(st), arr(counts, real), arr(gyro, real), arr(acc, real),
                    arr(u, real), ctypes.byref(cfg), TS, out)
        want = np.array(fns["est_step"](x, counts, gyro, acc, u, TS, design.gains,
                                        design.config)).ravel()
        got = np.r_[list(st.s), list(st.gyro_bias)]
        assert code == 0 and np.allclose(list(out), got[:8])
        assert np.abs(got - want).max() <= bound * (1 + np.abs(want).max())
        code = init(ctypes.byref(st), arr(s[:2], real), arr(counts, real), arr(acc, real),
                    ctypes.byref(cfg))
        want = np.array(fns["est_init"](s[:2], counts, acc, design.config)).ravel()
        got = np.r_[list(st.s), list(st.gyro_bias)]
        assert code == 0 and np.abs(got - want).max() <= bound * (1 + np.abs(want).max())
        ahead = arr([0.0] * 8, real)
        code = predict(arr(s, real), arr(u, real), TS, ahead)
        want = np.array(fns["est_predict"](s, u, TS)).ravel()
        assert code == 0 and np.abs(np.array(list(ahead)) - want).max() <= bound * (
            1 + np.abs(want).max())


def test_c_estimator_keeps_the_contract():
    """NULL, a non-finite input, counts_per_turn <= 0: the code, every output zero and the
    state unchanged; ts <= 0 leaves the state and returns its estimate."""
    init, step, predict, St, Cf, real = api(MKModel())
    design = design_estimator(MKModel(), TYPICAL, TS)
    cfg = config(design, Cf, real)
    st = St()
    st.s[:] = [0.1, 0.2, 0.3, 0.4, 0.05, 0.1, 0.1, 0.0]
    before = bytes(st)
    ok = lambda: [arr([1.0, 2.0], real), arr([0, 0, 0], real), arr([0, 0, 9.81], real),  # noqa: E731
                  arr([0.1, -0.1], real)]
    out = arr([7.0] * 8, real)
    assert step(None, *ok(), ctypes.byref(cfg), TS, out) == 5 and list(out) == [0.0] * 8
    counts, gyro, acc, u = ok()
    gyro[1] = math.nan
    out = arr([7.0] * 8, real)
    assert step(ctypes.byref(st), counts, gyro, acc, u, ctypes.byref(cfg), TS, out) == 1
    assert list(out) == [0.0] * 8 and bytes(st) == before
    bad = config(design, Cf, real)
    bad.counts_per_turn = 0.0
    assert step(ctypes.byref(st), *ok(), ctypes.byref(bad), TS, out) == 7
    assert bytes(st) == before
    bad.counts_per_turn = math.inf
    assert step(ctypes.byref(st), *ok(), ctypes.byref(bad), TS, out) == 1
    for ts in (0.0, -1.0):
        assert step(ctypes.byref(st), *ok(), ctypes.byref(cfg), ts, out) == 0
        assert bytes(st) == before and list(out) == list(st.s)
    assert step(ctypes.byref(st), *ok(), ctypes.byref(cfg), TS, out) == 0
    assert bytes(st) != before
    ahead = arr([7.0] * 8, real)
    assert predict(arr([0.0] * 7 + [math.inf], real), arr([0, 0], real), TS, ahead) == 1
    assert list(ahead) == [0.0] * 8
    assert init(ctypes.byref(st), arr([0, 0], real), arr([0, 0], real), arr([0, 0, 9.81], real),
                ctypes.byref(bad)) == 1 and list(st.s) == [0.0] * 8


def build_estimator_fuzz(folder, generated, sanitize=False):
    """tests/c/fuzz_api_est.c against ``generated``'s estimator, -Werror (or sanitized)."""
    import subprocess

    flags = (["-O1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all"]
             if sanitize else ["-O2", "-Wall", "-Wextra", "-Wpedantic", "-Werror"])
    exe = folder / ("fuzz_est_sanitized" if sanitize else "fuzz_est")
    proc = subprocess.run(["gcc", "-std=c99", *flags, f"-I{generated}",
                           str(ROOT / "tests" / "c" / "fuzz_api_est.c"),
                           str(generated / "mk_estimator_f32.c"),
                           str(generated / "mk_estimator_f64.c"), "-o", str(exe), "-lm"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return exe


def run_estimator_fuzz(exe, calls, seed):
    import subprocess

    proc = subprocess.run([str(exe), f"seed={seed}", f"calls={calls}"], capture_output=True,
                          text=True, timeout=600)
    codes, violations = {}, None
    for line in proc.stdout.splitlines():
        words = line.split()
        if words[0] == "calls":
            codes[words[1]] = {int(c): int(n) for c, n in (w.split(":") for w in words[4:])}
        elif words[0] == "violations":
            violations = int(words[1])
    return proc.returncode, violations, codes, proc.stderr


@pytest.mark.parametrize("sanitize", [False, True], ids=["plain", "asan-ubsan"])
def test_estimator_fuzz_finds_no_violation(tmp_path, sanitize):
    """Adversarial calls of all eight mk_est_* functions (2e4 each, 1e4 under the
    sanitizers): the contract holds on every call, and every documented code occurs."""
    from mkrobot.runtime.compiled import DEFAULT_GENERATED

    exe = build_estimator_fuzz(tmp_path, DEFAULT_GENERATED, sanitize)
    code, violations, codes, stderr = run_estimator_fuzz(exe, 40_000 if sanitize else 80_000,
                                                         seed=3)
    assert code == 0 and violations == 0, stderr
    assert "runtime error" not in stderr and "Sanitizer" not in stderr
    assert len(codes) == 8
    for name, seen in codes.items():
        wanted = {0, 1, 5} | ({7} if "predict" not in name else set())
        assert wanted <= set(seen), (name, seen)


def test_estimator_fuzz_sees_a_broken_contract(tmp_path):
    """The control: an estimator whose step no longer refuses counts_per_turn <= 0, or whose
    readings no longer zero their outputs on an error, is caught."""
    import shutil
    from mkrobot.runtime.compiled import DEFAULT_GENERATED

    for edit in (("} else if (!(config->counts_per_turn > 0.0)) {\n    code = MK_ERR_INVALID_CONFIG;",
                  "} else if (0) {\n    code = MK_ERR_INVALID_CONFIG;"),
                 ("  if (gyro != NULL) {\n    gyro[0] = 0.0;", "  if (gyro != NULL) {\n    gyro[0] = 1.0;")):
        copy = tmp_path / f"g{len(list(tmp_path.iterdir()))}"
        shutil.copytree(DEFAULT_GENERATED, copy)
        path = copy / "mk_estimator_f64.c"
        text = path.read_text()
        assert edit[0] in text, edit[0]
        path.write_text(text.replace(edit[0], edit[1]))
        code, violations, _, _ = run_estimator_fuzz(build_estimator_fuzz(copy, copy), 8_000, 3)
        assert code == 1 and violations > 0, edit


# --- in the closed loop -----------------------------------------------------------------------

def _run(model, trajectory, sensors=TYPICAL, **changes):
    return simulate(SimulationOptions(trajectory, "robust", sample_time=TS, sensors=sensors,
                                      t_end=20.0, **changes), model=model)


CONVERGED = 2.0    # s


@MODELS
@pytest.mark.parametrize("trajectory", ["wide_ellipse", "line"])
def test_estimator_converges_from_a_wrong_start_and_stays_within_its_bound(model, trajectory):
    """The estimator starts at rest (it cannot know the speed) while the robot moves at
    eta = (0.05, 0.05, 0) on the ellipses: that error, beyond its bound, is gone after
    2 s, and from there on every corrected state (the wheel angles, the swing, the speeds)
    stays within the design's bound, on a robot that is the controller's model."""
    result = _run(model, trajectory, conditions={"noise_seed": 3})
    design = design_estimator(model, TYPICAL, TS)
    error = np.abs(result.seen - result.states)[:, 2:8]
    bound = np.array(design.bound[:6])
    late = result.t > CONVERGED
    if trajectory != "line":
        assert error[0, 3:5].max() > 3 * bound[3:5].max()
    assert np.all(error[late] <= bound), (error[late].max(axis=0), bound)
    assert result.completed


def test_without_its_gain_the_estimator_leaves_its_bound():
    """The same run with the correction switched off (K = 0, prediction only): the wrong
    start never goes away and the bound is broken (the test above would fail)."""
    from mkrobot.runtime.loop import loop_for

    options = resolved(SimulationOptions("wide_ellipse", "robust", sample_time=TS,
                                         sensors=TYPICAL, t_end=20.0), MKModel())
    cfg = loop_config(options, MKModel())
    for i in range(72):
        cfg.est_gains[i] = 0.0
    loop = loop_for(generated_for(MKModel()))
    _, rows, _ = loop.run(cfg, lambda k0, n: reference_table(options, k0, n),
                          options.recorded_rows())
    t = rows.k * TS
    error = np.abs(rows.seen - rows.s)[:, 2:8][t > CONVERGED]
    bound = np.array(design_estimator(MKModel(), TYPICAL, TS).bound[:6])
    assert not np.all(error <= bound)
