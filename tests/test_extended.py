"""The extended law (docs/extended-law.md): gains by rule, the C API (mk_ext_*) against the
CasADi reference and its error contract, the closed loop in C and in its Python twin,
disturbance rejection, the nominal model, the CLI and study keys, the firmware build."""
import ctypes
import dataclasses
import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from codegen.build import run_compiler
from codegen.interpret import evaluate as interpret
from codegen.rounding import RoundingModel, error_bound
from mkrobot.cli import main
from mkrobot.control import extended as law
from mkrobot.control.trajectories import Trajectory
from mkrobot.emission import extended
from mkrobot.emission.capi import SOURCES, UNIT_ROUNDOFF, input_map_tolerances, rounding_model
from mkrobot.emission.singularity import band_half_width, denominator_function, singular_angles
from mkrobot.model import MKModel
from mkrobot.params import RobotParams
from mkrobot.reports.figures import PAPER_SCENARIOS
from mkrobot.runtime.compiled import DEFAULT_GENERATED, load_controller
from mkrobot.simulation.options import OptionError, SimulationOptions
from mkrobot.simulation.simulate import simulate
from mkrobot.studies.spec import SpecError, spec_from_toml

ROOT = Path(__file__).resolve().parent.parent
HERE = Path(__file__).resolve().parent
DTYPE = {"f64": np.float64, "f32": np.float32}
U_LONG = float(np.finfo(np.longdouble).eps / 2)
BIG = {"f64": float(np.finfo(np.float64).max), "f32": float(np.finfo(np.float32).max)}
LIGHTER = RobotParams(mc=5.6, mo=0.4, mk=1.6)     # masses x 0.8
HEAVIER = RobotParams(mc=8.4, mo=0.6, mk=2.4)     # masses x 1.2
STRESS_TRAJECTORIES = ("wide_ellipse", "narrow_ellipse", {"ellipse": [0.01, 1.0]}, "line")


# ---- the C API through ctypes ------------------------------------------------------------

class ExtAPI:
    """``mk_ext_init/step/rate_<precision>`` of a loaded library, on numpy values."""

    def __init__(self, library, precision):
        T = ctypes.c_float if precision == "f32" else ctypes.c_double
        self.T, self.precision = T, precision

        class State(ctypes.Structure):
            _fields_ = [(name, T * size if size > 1 else T)
                        for name, size, _ in extended.STATE_FIELDS]

        class Config(ctypes.Structure):
            _fields_ = [(name, T * size if size > 1 else T)
                        for name, size, _ in extended.CONFIG_FIELDS]

        self.State, self.Config = State, Config
        P, arr = ctypes.POINTER, ctypes.POINTER(T)
        self._init = getattr(library, f"mk_ext_init_{precision}")
        self._init.restype, self._init.argtypes = ctypes.c_int, [P(State), arr, T]
        self._step = getattr(library, f"mk_ext_step_{precision}")
        self._step.restype = ctypes.c_int
        self._step.argtypes = [P(State), arr, arr, P(Config), T, arr]
        self._rate = getattr(library, f"mk_ext_rate_{precision}")
        self._rate.restype = ctypes.c_int
        self._rate.argtypes = [P(State), arr, arr, P(Config), arr, P(State)]

    def state(self, x):
        st = self.State()
        ctypes.memmove(ctypes.byref(st), (self.T * law.STATE_SIZE)(*map(float, x)),
                       ctypes.sizeof(st))
        return st

    def values(self, st):
        return np.array((self.T * law.STATE_SIZE).from_buffer_copy(st)[:], dtype=float)

    def config(self, gains, eps, bandwidth, torque_limit, residual, delay=0):
        c = self.Config()
        c.gains[:], c.eps[:] = list(map(float, gains)), list(map(float, eps))
        c.observer_bandwidth[:] = list(map(float, bandwidth))
        c.torque_limit, c.antiwindup_residual = float(torque_limit), float(residual)
        c.one_sample_delay = float(delay)
        return c

    def vec(self, x, n):
        return (self.T * n)(*map(float, x)) if x is not None else None

    def init(self, s, q0, state=None):
        st = self.State() if state is None else state
        code = self._init(ctypes.byref(st), self.vec(s, 8), float(q0))
        return code, st

    def step(self, st, s, ref, config, ts):
        u = (self.T * 2)()
        code = self._step(st, self.vec(s, 8), self.vec(ref, 8), config, float(ts), u)
        return code, np.array(u[:], dtype=float)

    def rate(self, st, s, ref, config):
        u, rate = (self.T * 2)(), self.State()
        code = self._rate(st, self.vec(s, 8), self.vec(ref, 8), config, u, ctypes.byref(rate))
        return code, np.array(u[:], dtype=float), self.values(rate)


@pytest.fixture(scope="module", params=["f64", "f32"])
def api(request):
    return ExtAPI(load_controller(precision=request.param).library, request.param)


@pytest.fixture(scope="module")
def reference(model):
    return extended.reference_functions(model)


@pytest.fixture(scope="module")
def kernels(model):
    return {k.name: k.function for k in extended.kernels(model)}


# ---- gains by rule ---------------------------------------------------------------------

def test_integral_gains_are_the_paper_cubic_times_s_plus_p():
    cubic = (7.0, 20.0, 20.0)
    pole = law.default_integral_pole(cubic)
    roots = np.roots([1, 20, 20, 7])
    assert pole == pytest.approx(-roots.real.max()) == pytest.approx(0.5175591671906838)
    k0, k1, k2, k3 = law.integral_gains(cubic, pole)
    np.testing.assert_allclose([1, k3, k2, k1, k0], np.polymul([1, 20, 20, 7], [1, pole]))
    assert law.integral_gains(cubic, 0.0) == (0.0, 7.0, 20.0, 20.0)
    assert law.default_bandwidth(cubic) == pytest.approx(4 * np.abs(roots).max())
    assert law.default_bandwidth((k0, k1, k2, k3)) == pytest.approx(75.85952666247451)


@pytest.mark.parametrize("b,ts", [(75.86, 1e-3), (75.86, 0.02), (5.0, 0.01), (300.0, 0.02)])
def test_sampled_observer_poles_are_the_image_of_the_continuous_ones(b, ts):
    """The error matrix A - L C of the sampled observer has the characteristic polynomial
    (z - exp(-b ts))^3 (compared coefficient by coefficient)."""
    bs, tss = ca.SX.sym("b"), ca.SX.sym("ts")
    gains = ca.Function("L", [bs, tss], [ca.vertcat(*law.observer_gains_sampled(bs, tss))])
    L = np.array(gains(b, ts)).ravel()
    A = np.array([[1, ts, ts * ts / 2], [0, 1, ts], [0, 0, 1]]) - np.outer(L, [1, 0, 0])
    z0 = np.exp(-b * ts)
    np.testing.assert_allclose(np.poly(A), np.poly([z0] * 3), atol=1e-12)


# ---- the C API against the reference -----------------------------------------------------

def draws(n, seed, precision, law_kind=None):
    """Random ``(s, xc, ref, gains, eps, bandwidth, settings, ts)`` rows, exactly
    representable in ``precision``. The gates' settings are at their extremes (a torque limit
    of the largest number or 1e-20; a residual of 2, which the damped inverse never passes,
    or 0 for the robust law, which it always does), so rounding cannot flip a gate: the
    gates' thresholds have a test of their own."""
    rng = np.random.default_rng(seed)
    real = DTYPE[precision]
    rows = []
    while len(rows) < n:
        s = np.r_[rng.uniform(-5, 5, 4), rng.uniform(-np.pi, np.pi), rng.uniform(-1.5, 1.5, 3)]
        if abs(s[5:8].sum()) < 0.05:
            continue
        xc = np.r_[rng.uniform(-5, 5), rng.uniform(-1, 1, 2), rng.uniform(-1.5, 1.5, 2),
                   rng.uniform(-5, 5, 2), rng.uniform(-10, 10, 2), rng.uniform(-5, 5, 4)]
        robust = rng.uniform() < 0.5 if law_kind is None else law_kind == "robust"
        eps = rng.uniform(1e-3, 0.1, 2) if robust else np.zeros(2)
        gains = np.array(law.integral_gains((7, 20, 20), 0.5176) * 2) * rng.uniform(0.5, 1.5, 8)
        gains[[0, 4]] *= rng.uniform() < 0.7
        bandwidth = np.where(rng.uniform(size=2) < 0.2, 0.0, rng.uniform(1, 200, 2))
        settings = np.array([BIG[precision] if rng.uniform() < 0.6 else 1e-20,
                             0.0 if robust and rng.uniform() < 0.3 else 2.0,
                             float(rng.uniform() < 0.5)])
        ts = 0.0 if rng.uniform() < 0.1 else rng.uniform(1e-4, 0.05)
        row = (s, xc, rng.uniform(-1, 1, 8), gains, eps, bandwidth, settings, np.array([ts]))
        rows.append(tuple(np.asarray(x, dtype=real).astype(float) for x in row))
    return [np.array(column) for column in zip(*rows)]


def rounding_bound(kernel, reference_fn, args, precision):
    """The first-order rounding bound of the emitted kernel plus that of the long-double
    reference (whose literals are doubles), per output."""
    emitted = error_bound(kernel, args, UNIT_ROUNDOFF[precision], rounding_model(precision))
    ref = error_bound(reference_fn, args, U_LONG,
                      RoundingModel(constant=UNIT_ROUNDOFF["f64"] / U_LONG), as_emitted=False)
    return [e + r for e, r in zip(emitted, ref)]


def error(got, want):
    """``|got - want|``, the difference taken in long double (rounding the reference to
    double first would add half an ulp that the bound does not count)."""
    return np.asarray(np.abs(np.asarray(got, dtype=np.longdouble) - want), dtype=float)


def guard_refuses(model, alpha, q, precision):
    """Where the C must refuse with code 6 (q != 0 and |M33 - M13| below the tolerance), as
    ``(surely, possibly)`` given the rounding of M33 - M13."""
    den = denominator_function(model)
    exact = np.abs(np.asarray(interpret(den, [alpha], np.longdouble)[0], dtype=float).ravel())
    slack = error_bound(den, [alpha], UNIT_ROUNDOFF[precision], RoundingModel())[0].ravel()
    tol = input_map_tolerances(model)[precision]
    return (q != 0) & (exact < tol - slack), (q != 0) & (exact < tol + slack)


def call_c(api, rows):
    """u, rate and next state from mk_ext_rate and mk_ext_step for every row, and the codes."""
    S, XC, REF, G, EPS, B, SET, TS = rows
    n = len(S)
    out = {"u": np.zeros((n, 2)), "u_rate": np.zeros((n, 2)), "rate": np.zeros((n, 13)),
           "next": np.zeros((n, 13))}
    codes = np.zeros((n, 2), dtype=int)
    for i in range(n):
        config = api.config(G[i], EPS[i], B[i], SET[i, 0], SET[i, 1], SET[i, 2])
        codes[i, 0], out["u_rate"][i], out["rate"][i] = api.rate(api.state(XC[i]), S[i],
                                                                 REF[i], config)
        st = api.state(XC[i])
        codes[i, 1], out["u"][i] = api.step(ctypes.byref(st), S[i], REF[i], config, TS[i, 0])
        out["next"][i] = api.values(st)
    return out, codes


def as_called(args, sampled):
    """``args`` with the settings' last entry, ``sampled``, as mk_ext_step (1) or
    mk_ext_rate (0) passes it to the kernel."""
    settings = np.c_[args[6], np.full(len(args[6]), float(sampled))]
    return args[:6] + (settings,) + args[7:]


def test_step_and_rate_match_the_reference_within_the_rounding_bound(api, reference, kernels,
                                                                    model):
    """1000 random robot and controller states, both laws, every gate state: u, the rate and
    the next state of the C within their first-order rounding bound of the plain derivation
    evaluated in long double (a step of ts = 0, a tenth of them, leaves the state exactly
    as it was); code 6 exactly where the input map's guard must refuse."""
    rows = draws(1000, seed=21, precision=api.precision)
    got, codes = call_c(api, rows)
    still = rows[7][:, 0] <= 0
    assert 50 < still.sum() < 200
    assert np.array_equal(got["next"][still], rows[1][still])   # exactly, jerks included
    surely, possibly = guard_refuses(model, rows[0][:, 4], rows[1][:, 0], api.precision)
    refused = codes[:, 1] == 6
    assert np.array_equal(codes[:, 0], codes[:, 1])
    assert np.all(refused[surely]) and not np.any(refused & ~possibly)
    assert np.all(codes[~refused] == 0), np.unique(codes)
    keep = ~refused
    args = tuple(a[keep] for a in rows)
    moving = ~still[keep]
    # mk_ext_step: u and the next state of the sampled law; mk_ext_rate: u and the rate of
    # the continuous one (they differ where an observer is on and q is not the acting q)
    for sampled, names in ((1, ("u", None, "next")), (0, ("u_rate", "rate", None))):
        called = as_called(args, sampled)
        want = interpret(reference["ext_control"], called, np.longdouble)
        bound = rounding_bound(kernels["ext_control"], reference["ext_control"], called,
                               api.precision)
        for name, w, b in zip(names, want, bound):
            if name is None:
                continue
            err = error(got[name][keep], w)
            ratio = np.where(err > 0, err / np.where(b > 0, b, np.inf), 0.0)
            ratio = ratio[moving] if name == "next" else ratio
            assert ratio.max() <= 1.0, (name, ratio.max())
    # the two differ somewhere: the sampled regulator's shift is exercised
    assert np.any(got["u"][keep] != got["u_rate"][keep])
    # every gate state occurred: integrating or frozen, the estimate frozen or not
    integrating = np.abs(np.asarray(want[1], dtype=float)[:, 1:3]).sum(axis=1) > 0
    assert 100 < integrating.sum() < keep.sum() - 100


def test_init_matches_the_reference_within_the_rounding_bound(api, reference, kernels):
    S, XC = draws(1000, seed=22, precision=api.precision)[:2]
    got = np.zeros((len(S), 13))
    for i in range(len(S)):
        code, st = api.init(S[i], XC[i, 0])
        assert code == 0
        got[i] = api.values(st)
    args = (S, XC[:, 0])
    want = interpret(reference["ext_init"], args, np.longdouble)[0]
    bound = rounding_bound(kernels["ext_init"], reference["ext_init"], args, api.precision)[0]
    assert np.all(error(got, want) <= bound)


def test_the_accuracy_check_catches_a_wrong_constant(tmp_path, reference, kernels):
    """The same check fails on C whose observer gain 3 b is off by 1e-5 relative (f32)."""
    from mkrobot.emission.generate import generate

    generate(MKModel(), tmp_path / "g")
    path = tmp_path / "g" / "mk_extended_f32.c"
    text = path.read_text()
    kernel = text[text.index("static void mk_ext_kernel_control_f32"):]
    assert kernel.count("w0 = 3.0f;") + kernel.count(" = 3.0f;") >= 1
    path.write_text(text.replace(kernel, kernel.replace(" = 3.0f;", " = 3.00003f;", 1)))
    broken = ExtAPI(load_controller(tmp_path / "g", "f32").library, "f32")
    rows = draws(200, seed=23, precision="f32")
    rows[5][:] = 50.0                       # every observer on
    got, codes = call_c(broken, rows)
    keep = codes[:, 1] == 0
    args = as_called(tuple(a[keep] for a in rows), 1)
    want = interpret(reference["ext_control"], args, np.longdouble)
    bound = rounding_bound(kernels["ext_control"], reference["ext_control"], args, "f32")
    worst = max(np.where(b > 0, error(got[n][keep], w) / np.where(b > 0, b, 1), 0).max()
                for n, w, b in zip(("u", None, "next"), want, bound) if n is not None)
    assert worst > 10


# ---- the gates -------------------------------------------------------------------------

def regulator_numpy(terms, s, xc, ref, gains, bandwidth):
    """w and the damped inverse's relative residual, from the derivation's terms in numpy
    (independent of the emitted expressions)."""
    yd1, a_model = (np.array(f(s, *a)).ravel() for f, a in
                    ((terms.output_velocity, ()), (terms.output_acceleration, (xc[0],))))
    g = np.array(terms.drift(s, xc[0])).ravel()
    D = np.array(terms.decoupling_matrix(s))
    w = np.zeros(2)
    for i in range(2):
        k0, k1, k2, k3 = gains[4 * i: 4 * i + 4]
        accel = xc[5 + i] if bandwidth[i] > 0 else a_model[i]
        w[i] = (ref[6 + i] - k3 * (accel - ref[4 + i]) - k2 * (yd1[i] - ref[2 + i])
                - k1 * (s[i] - ref[i]) - k0 * xc[1 + i] - xc[7 + i])
    return w, g, D


def test_the_gates_freeze_at_their_thresholds(api, terms):
    """The integral runs while max |u_i| < torque_limit and the relative residual of the
    damped inverse is at most r; each threshold moved by 1e-3 relative flips it. The residual
    is computed here from the derivation's terms in numpy."""
    rows = draws(40, seed=24, precision=api.precision, law_kind="robust")
    flips = 0
    for S, XC, REF, G, EPS, B in zip(*rows[:6]):
        G = G.copy()
        G[[0, 4]] = 3.0
        w, g, D = regulator_numpy(terms, S, XC, REF, G, B)
        r = w - g
        z = np.linalg.solve(D @ D.T + np.diag(EPS), r)
        rho = np.linalg.norm(D @ (D.T @ z) - r) / np.linalg.norm(r)
        if api.precision == "f32" and not 0.02 < rho < 0.98:
            continue                     # a residual f32 cannot resolve to 1e-3
        big = BIG[api.precision]
        code, u, rate = api.rate(api.state(XC), S, REF, api.config(G, EPS, B, big, 2.0))
        assert code == 0 and np.all(rate[1:3] == (S[:2] - REF[:2]).astype(DTYPE[api.precision]))
        top = np.abs(u).max()
        for limit, runs in ((top * 1.001, True), (top * 0.999, False)):
            rate = api.rate(api.state(XC), S, REF, api.config(G, EPS, B, limit, 2.0))[2]
            assert np.any(rate[1:3] != 0) == runs
            assert np.any(rate[7:9] != 0) == (runs and np.any(B > 0))
        for residual, runs in ((rho * 1.001, True), (rho * 0.999, False)):
            rate = api.rate(api.state(XC), S, REF, api.config(G, EPS, B, big, residual))[2]
            assert np.any(rate[1:3] != 0) == runs, (rho, residual)
        flips += 1
    assert flips >= 10


# ---- the error contract ------------------------------------------------------------------

def contract_case(api):
    s = np.array([0.1, -0.2, -1.0, 1.0, 0.2, 0.3, 0.2, 0.1])
    x = np.r_[0.3, 0.01, -0.02, 0.1, 0.2, 0.05, -0.04, 0.5, -0.3, 0, 0, 0, 0]
    ref = np.linspace(-0.5, 0.5, 8)
    gains = law.integral_gains((7, 20, 20), 0.5176) * 2
    return s, x, ref, gains


def assert_refused(api, code, want, st, x, u, rate=None):
    assert code == want
    assert np.array_equal(u, [0, 0]) and not np.any(np.signbit(u))
    assert np.array_equal(api.values(st), x.astype(DTYPE[api.precision]))
    if rate is not None:
        assert np.array_equal(rate, np.zeros(13))


def test_error_contract(api, model):
    """Each error code of mk_ext_step and mk_ext_rate: u (and the rate) zero, the state
    unchanged; mk_ext_init zeroes the state on an error."""
    s, x, ref, gains = contract_case(api)
    big = BIG[api.precision]
    ok = api.config(gains, (0.01, 0.01), (76.0, 76.0), big, 0.5)
    st = api.state(x)
    assert api.step(ctypes.byref(st), s, ref, ok, 0.001)[0] == 0
    assert not np.array_equal(api.values(st), x.astype(DTYPE[api.precision]))
    alpha_star = singular_angles(model)[0]
    cases = {
        1: [(s * [1, 1, 1, 1, 1, np.nan, 1, 1], x, ok, 0.001), (s, x * np.r_[[1] * 7, np.inf,
            [1] * 5], ok, 0.001), (s, x, api.config(gains, (0.01, 0.01), (np.nan, 1), big,
                                                    0.5), 0.001), (s, x, ok, np.inf),
            (s, x, api.config(gains, (0.01, 0.01), (1, 1), np.inf, 0.5), 0.001)],
        3: [(s, x, api.config(gains, (0.01, 0.0), (1, 1), big, 0.5), 0.001),
            (s, x, api.config(gains, (-0.01, 0.01), (1, 1), big, 0.5), 0.001)],
        2: [(np.r_[s[:5], 0.1, 0.2, -0.3], x, api.config(gains, (0, 0), (1, 1), big, 0.5), 0.001)],
        6: [(np.r_[s[:4], alpha_star, s[5:]], x, ok, 0.001)],
        # the original law at eta123 = 1e-3 on a reference jerk of a quarter of the range
        4: [(np.r_[s[:5], 0.1, 0.2, -0.299], x, api.config(gains, (0, 0), (1, 1), big, 0.5),
             0.001)],
    }
    for want, calls in cases.items():
        for S, X, config, ts in calls:
            ref = np.r_[contract_case(api)[2][:6], [big / 4] * 2] if want == 4 else ref
            st = api.state(X)
            code, u = api.step(ctypes.byref(st), S, ref, config, ts)
            assert_refused(api, code, want, st, X, u)
            if np.isfinite(ts):          # mk_ext_rate takes no sample time
                st = api.state(X)
                code, u, rate = api.rate(ctypes.byref(st), S, ref, config)
                assert_refused(api, code, want, st, X, u, rate)
    # NULL pointers: MK_ERR_NULL, u zero, state unchanged
    st = api.state(x)
    u = (api.T * 2)(1.0, 1.0)
    assert api._step(st, api.vec(s, 8), None, ok, 0.001, u) == 5 and u[:] == [0.0, 0.0]
    assert np.array_equal(api.values(st), x.astype(DTYPE[api.precision]))
    assert api._step(st, api.vec(s, 8), api.vec(ref, 8), None, 0.001, None) == 5
    assert api._rate(None, api.vec(s, 8), api.vec(ref, 8), ok, u, None) == 5
    # mk_ext_init: zeroed on an error, NULL refused
    st = api.state(x)
    assert api.init(s * [1, 1, 1, 1, 1, 1, 1, np.inf], 0.0, st)[0] == 1
    assert np.array_equal(api.values(st), np.zeros(13))
    st = api.state(x)
    assert api._init(st, None, 0.0) == 5 and np.array_equal(api.values(st), np.zeros(13))
    assert api._init(None, api.vec(s, 8), 0.0) == 5


@pytest.mark.parametrize("ts", [0.0, -0.0, -0.001, -np.inf], ids=["0", "-0", "negative", "-inf"])
def test_a_step_of_ts_at_most_zero_leaves_the_state_exactly(api, ts):
    """The header: ts <= 0 leaves the state as it is: every byte, including the last
    command's jerk (which a step of ts > 0 records), and -0.0 staying -0.0; u is still the
    law's (MK_OK), or for ts = -inf MK_ERR_NONFINITE_INPUT."""
    s, x, ref, gains = contract_case(api)
    x = x.copy()
    x[0] = -0.0
    config = api.config(gains, (0.01, 0.01), (76.0, 76.0), BIG[api.precision], 0.5, delay=1)
    moved = api.state(x)
    code, u_moved = api.step(ctypes.byref(moved), s, ref, config, 0.001)
    assert code == 0 and not np.array_equal(api.values(moved)[9:], x[9:])  # jerks recorded
    st = api.state(x)
    before = bytes(st)
    code, u = api.step(ctypes.byref(st), s, ref, config, ts)
    assert bytes(st) == before
    if np.isfinite(ts):
        assert code == 0 and np.array_equal(u, u_moved)
    else:
        assert code == 1 and not np.any(u)


def build_fuzz(folder, generated=DEFAULT_GENERATED, strict=True, sanitize=False):
    flags = (["-O1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all"]
             if sanitize else ["-O2" if strict else "-O1"])
    exe = folder / ("fuzz_ext_sanitized" if sanitize else "fuzz_ext")
    run_compiler(["gcc", "-std=c99", *(["-Wall", "-Wextra", "-Wpedantic", "-Werror"]
                                        if strict else []), *flags, "-pthread",
                  f"-I{generated}", str(HERE / "c" / "fuzz_api_ext.c"),
                  *[str(generated / s) for s in SOURCES], "-o", str(exe), "-lm"])
    return exe


def run_fuzz(exe, calls, threads=2, seed=1, model=MKModel()):
    tolerances = input_map_tolerances(model)
    angles = ",".join(repr(a) for a in singular_angles(model))
    bands = [f"band_{p}={band_half_width(model, tolerances[p])!r}" for p in ("f64", "f32")]
    proc = subprocess.run([str(exe), f"seed={seed}", f"calls={calls}", f"threads={threads}",
                           f"alpha={angles}", *bands], capture_output=True, text=True,
                          timeout=600)
    report = {"returncode": proc.returncode, "stderr": proc.stderr, "codes": {}}
    for line in proc.stdout.splitlines():
        words = line.split()
        if words[0] == "calls":
            report["codes"][words[1]] = {int(c): int(n) for c, n in
                                         (w.split(":") for w in words[4:])}
        elif words[0] == "violations":
            report["violations"] = int(words[1])
        elif words[0] == "threads":
            report["identical"] = words[3] == "1"
    return report


@pytest.mark.parametrize("sanitize", [False, True], ids=["plain", "asan-ubsan"])
def test_fuzz_harness_finds_no_violation(tmp_path, sanitize):
    """1e5 adversarial calls per function and precision (4e4 under the sanitizers), and as
    many with a NULL pointer; every code reached; threads give the single-threaded bits."""
    calls = 40_000 if sanitize else 100_000
    report = run_fuzz(build_fuzz(tmp_path, sanitize=sanitize), calls)
    assert report["returncode"] == 0, report["stderr"]
    assert "runtime error" not in report["stderr"] and "Sanitizer" not in report["stderr"]
    assert report["violations"] == 0 and report["identical"]
    for name, codes in report["codes"].items():
        documented = {0, 1, 4} if "init" in name else {0, 1, 2, 3, 4, 6}
        assert {c for c, n in codes.items() if n} == documented, (name, codes)
        assert codes[0] > 0.3 * calls


BREAKAGES = {
    "state written on error": (
        "    if ((code == MK_OK) && (ts > 0.0)) {\n      /* ts <= 0 leaves the state as it is, "
        "every byte */\n      state->q = next[0];",
        "    state->q = (code == MK_OK) ? next[0] : (state->q + 1.0);\n"
        "    if ((code == MK_OK) && (ts > 0.0)) {",
        "an error changed the state"),
    "state written for ts <= 0": ("    if ((code == MK_OK) && (ts > 0.0)) {",
                                  "    if (code == MK_OK) {", "ts <= 0 changed the state"),
    "no finite check of the state": ("+ (x[0] - x[0]) + (x[1] - x[1]) + (x[2] - x[2]) + (x[3] - x[3])",
                                     "", "non-finite input misreported"),
    "guard removed": ("((den < MK_INPUT_MAP_TOL_F64) && (den > -MK_INPUT_MAP_TOL_F64)) "
                      "&& ((x[0] < 0.0) || (x[0] > 0.0))", "0",
                      "not refused inside the guard band"),
}


@pytest.mark.parametrize("breakage", BREAKAGES)
def test_fuzz_harness_catches_a_broken_api(tmp_path, breakage):
    old, new, message = BREAKAGES[breakage]
    shutil.copytree(DEFAULT_GENERATED, tmp_path / "g")
    path = tmp_path / "g" / "mk_extended_f64.c"
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new))
    report = run_fuzz(build_fuzz(tmp_path, tmp_path / "g", strict=False), 20_000, threads=0)
    assert report["returncode"] == 1 and message in report["stderr"], report["stderr"][:400]


# ---- the closed loop ---------------------------------------------------------------------

@pytest.mark.parametrize("kwargs", [
    dict(observer=True),
    dict(integral=True, observer=True, plant=LIGHTER, conditions=dict(torque_limit=2.0)),
    dict(integral=True, observer=True, sample_time=0.01,
         conditions=dict(noise_std=(1e-4, 1e-4, 1e-3), delay_samples=1, noise_seed=3)),
    dict(integral=True, law="original", sample_time=0.005, plant=HEAVIER),
    dict(observer=True, trajectory="line", sample_time=0.02,
         conditions=dict(delay_samples=1, disturbance=(0.1, 0.2, -0.1))),
], ids=["observer", "both-lighter-limit", "sampled-noise-delay", "original-integral",
        "line-delay-disturbance"])
@pytest.mark.slow
def test_c_loop_agrees_with_its_python_twin(kwargs):
    kwargs = {"trajectory": "wide_ellipse", "t_end": 2.0, **kwargs}
    c = simulate(SimulationOptions(**kwargs))
    twin = simulate(SimulationOptions(**kwargs, backend="casadi"))
    assert c.completed and twin.completed
    assert np.abs(c.states - twin.states).max() < 1e-9
    assert np.abs(c.u - twin.u).max() < 1e-9 and np.abs(c.q - twin.q).max() < 1e-9


@pytest.mark.parametrize("trajectory", ["wide_ellipse", "narrow_ellipse", "line"])
def test_zero_mismatch_gives_the_robust_law(trajectory):
    """On the model itself the observer sees no disturbance: in continuous time the run is
    the robust law's to integration error; sampled at 1 ms, within 1e-4 m of it."""
    for sample_time, tol in ((None, 1e-7), (0.001, 1e-4)):
        robust = simulate(SimulationOptions(trajectory, sample_time=sample_time))
        ext = simulate(SimulationOptions(trajectory, sample_time=sample_time, observer=True))
        assert np.abs(ext.states[:, :2] - robust.states[:, :2]).max() < tol
        assert abs(ext.outcome.final_error - robust.outcome.final_error) < tol


@pytest.mark.slow
def test_an_observer_error_decays_to_the_robust_law(model):
    """The firmware's loop (mk_ext_step at 1 ms, the plant by RK4 through mk_dynamics) started
    with a wrong disturbance estimate: the difference from the robust law's run grows to
    about 1 mm, then decays below 1e-4 m; without the error it stays below 1e-4 m."""
    controller = load_controller(precision="f64")
    api = ExtAPI(controller.library, "f64")
    ts, n = 1e-3, 20000
    options = SimulationOptions(observer=True)
    config = api.config(options.extended_gains, (0.01, 0.01), options.observer_bandwidths,
                        BIG["f64"], 0.5)
    refs = options.trajectory.sample(np.arange(n + 1) * ts)

    def plant(s, u):
        f = lambda x: controller.dynamics(x, u)[1]["sdot"]  # noqa: E731
        k1 = f(s)
        k2 = f(s + ts / 2 * k1)
        k3 = f(s + ts / 2 * k2)
        return s + ts / 6 * (k1 + 2 * k2 + 2 * k3 + f(s + ts * k3))

    s0 = options.start
    paths = {}
    for offset in (None, 0.0, 0.5):
        s, q, path = s0.copy(), 0.0, []
        if offset is not None:
            st = api.init(s0, 0.0)[1]
            x = api.values(st)
            x[7:9] += offset
            st = api.state(x)
        for k in range(n):
            if offset is None:
                code, out = controller.control(s, q, refs[k], np.array(options.effective_gains.as_tuple()),
                                               np.array([0.01, 0.01]))
                u, q = out["u"], q + ts * float(out["qdot"])
            else:
                code, u = api.step(ctypes.byref(st), s, refs[k], config, ts)
            assert code == 0
            s = plant(s, u)
            path.append(s[:2])
        paths[offset] = np.array(path)
    exact = np.linalg.norm(paths[0.0] - paths[None], axis=1)
    wrong = np.linalg.norm(paths[0.5] - paths[None], axis=1)
    assert exact.max() < 1e-4
    assert wrong[:3000].max() > 5e-4 and wrong[-1000:].max() < 1e-4


STRAIGHT = Trajectory("straight", lambda t: (0 * t, 0.3 * t))
#: Moving along y at 0.3 m/s: theta = pi/2 needs phi2 - phi1 = pi d / R.
STRAIGHT_START = (0.0, 0.0, -np.pi * 0.225 / 0.254 / 2, np.pi * 0.225 / 0.254 / 2, 0.0, 0.15,
                  0.15, 0.0)


def disturbed(**kwargs):
    return simulate(SimulationOptions(STRAIGHT, initial_state=STRAIGHT_START, t_end=60.0,
                                      conditions=dict(disturbance=(0.0, 0.3, 0.0),
                                                      disturbance_start=5.0), **kwargs))


def test_a_constant_disturbance_torque_is_rejected():
    """0.3 N m on wheel 1 from t = 5 s on a straight line at 0.3 m/s: the robust law keeps a
    0.35 m offset; integral action (with the robust law) and the observer (with the original
    law, whose inverse is exact) bring the error to zero, up to the body's lightly damped
    swing that the step excites (a few um); the observer with the robust law leaves the
    damping's share of the disturbance (about 2 mm)."""
    robust = disturbed()
    assert robust.completed and robust.error[-1] > 0.3
    for run in (disturbed(integral=True), disturbed(law="original", observer=True)):
        assert run.completed and run.error[-1] < 1e-5
        assert run.error[run.t > 40].max() < 1e-4
    observed = disturbed(observer=True)
    assert observed.error.max() < 0.01 and observed.error[-1] < robust.error[-1] / 100


@pytest.mark.parametrize("mechanism", [dict(observer=True), dict(integral=True),
                                       dict(integral=True, observer=True)],
                         ids=["observer", "integral", "both"])
def test_the_line_from_rest_still_starts_stops_and_reverses(mechanism):
    r = simulate(SimulationOptions("line", **mechanism))
    speed = r.states[:, 5:8].sum(axis=1)
    assert r.completed and r.states[:, 1].max() > 0.95 and r.states[:, 1].min() < -0.95
    assert speed.max() > 0.2 and speed.min() < -0.2 and abs(speed[0]) == 0
    assert r.outcome.max_error_after < 0.02


@pytest.mark.parametrize("plant", [LIGHTER, HEAVIER], ids=["masses-0.8", "masses-1.2"])
@pytest.mark.parametrize("trajectory", STRESS_TRAJECTORIES, ids=lambda t: str(t)[:14])
def test_the_observer_holds_the_mass_targets(plant, trajectory):
    """The issue's target on masses x 0.8 and x 1.2: max error after 10 s below 0.1 m on each
    stress trajectory, with the swing reported beside it in docs/robustness.md."""
    r = simulate(SimulationOptions(trajectory, plant=plant, observer=True))
    assert r.completed and r.outcome.max_error_after < 0.1


@pytest.mark.parametrize("scenario", PAPER_SCENARIOS, ids=lambda s: s.stem)
def test_nominal_model_no_regression(scenario):
    """On each paper scenario (both laws): with the observer the run ends as the paper's law
    does, its final error no worse (to 1e-9 m) and its peak torque at most 1.5 times."""
    base = simulate(scenario.options).outcome
    ext = simulate(dataclasses.replace(scenario.options, observer=True)).outcome
    assert ext.failure_kind == base.failure_kind
    assert ext.final_error <= base.final_error + 1e-9
    assert ext.peak_torque <= 1.5 * base.peak_torque


# ---- options, CLI and study keys ---------------------------------------------------------

@pytest.mark.parametrize("values,key,rule", [
    (dict(integral_pole=0.3), "integral_pole", "needs integral"),
    (dict(integral=True, integral_pole=-1.0), "integral_pole", "must be positive"),
    (dict(observer=True, observer_bandwidth=0.0), "observer_bandwidth", "must be positive"),
    (dict(antiwindup_residual=0.2), "antiwindup_residual", "needs integral"),
    (dict(integral=1), "integral", "must be true or false"),
    (dict(observer=True, sample_time=0.01, conditions=dict(delay_samples=2)), "delay_samples",
     "at most 1 sample"),
])
def test_bad_options_name_the_key(values, key, rule):
    with pytest.raises(OptionError) as info:
        SimulationOptions(**values)
    assert info.value.key == key and rule in str(info.value)


@pytest.mark.parametrize("argv,fragment", [
    (["--integral-pole", "0.3"], "--integral-pole 0.3: needs --integral"),
    (["--integral", "--integral-pole", "nan"], "--integral-pole"),
    (["--observer", "--observer-bandwidth", "-5"], "--observer-bandwidth -5: must be positive"),
    (["--antiwindup-residual", "0.1"], "--antiwindup-residual 0.1: needs --integral"),
    (["--observer", "--sample-time", "0.01", "--delay-samples", "2"], "--delay-samples 2"),
    (["--observer=yes"], "--observer"),
])
def test_cli_bad_values_exit_2_in_one_line(argv, fragment, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code = main(["simulate", "--trajectory", "line", "--law", "robust", *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and fragment in err[0], err
    assert list(tmp_path.iterdir()) == []


def test_cli_records_and_repeats_the_extended_law(tmp_path, capsys):
    first = tmp_path / "a.json"
    argv = ["simulate", "--trajectory", "wide_ellipse", "--law", "robust", "--integral",
            "--integral-pole", "0.3", "--observer", "--t-end", "12", "--plant-params"]
    (tmp_path / "plant.toml").write_text("mc = 8.4\n")
    assert main([*argv, str(tmp_path / "plant.toml"), "--json", str(first)]) == 0
    record = json.loads(first.read_text())
    assert record["run"]["integral"] is True and record["run"]["integral_pole"] == 0.3
    assert record["extended"]["gains"][:4] == pytest.approx(law.integral_gains((7, 20, 20), 0.3))
    assert record["extended"]["observer_bandwidth"] == [pytest.approx(4 * 18.96488, rel=1e-5)] * 2
    again = tmp_path / "b.json"
    assert main(["simulate", "--from-json", str(first), "--json", str(again)]) == 0
    repeated = json.loads(again.read_text())
    assert repeated["max_error_after"] == record["max_error_after"]
    off = tmp_path / "c.json"
    assert main(["simulate", "--from-json", str(first), "--no-observer", "--json", str(off)]) == 0
    assert json.loads(off.read_text())["extended"]["observer"] is False
    assert json.loads(off.read_text())["max_error_after"] != record["max_error_after"]
    capsys.readouterr()


def test_study_spec_takes_the_extended_keys():
    base = "runs = 1\nseed = 1\nsurvival_max_error = 0.1\n"
    spec = spec_from_toml(__import__("tomllib").loads(
        base + "[scenario]\nobserver = true\n[grid]\nintegral = [false, true]\n"))
    options = [spec.run(p.first_run).options(spec.params) for p in spec.points]
    assert [o.integral for o in options] == [False, True] and all(o.observer for o in options)
    for text, fragment in (("[scenario]\nintegral = 1\n", "integral 1: must be true or false"),
                           ("[scenario]\nobserver_bandwidth = 30.0\n", "needs observer")):
        with pytest.raises(SpecError, match=re.escape(fragment)):
            spec_from_toml(__import__("tomllib").loads(base + text))


# ---- the firmware ------------------------------------------------------------------------

FIRMWARE = ROOT / "examples" / "firmware"
needs_arm = pytest.mark.skipif(
    shutil.which("arm-none-eabi-gcc") is None or shutil.which("qemu-system-arm") is None,
    reason="needs arm-none-eabi-gcc, libnewlib-arm-none-eabi and qemu-system-arm (apt)")
RESULT = re.compile(r"final_error=(\S+) max_error=(\S+) steps=(\d+)")


def make(target, build, *extra):
    proc = subprocess.run(["make", "-s", "-C", str(FIRMWARE), f"BUILD={build}", "LAW=extended",
                           target, *extra], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout


@pytest.fixture(scope="module")
def firmware(tmp_path_factory):
    build = tmp_path_factory.mktemp("fw-extended")
    return build, make("qemu", build)


@needs_arm
def test_firmware_runs_the_extended_law_and_agrees_with_the_host(firmware, tmp_path):
    """make qemu LAW=extended: mk_ext_step_f32 on the emulated M4F, 25 s at 1 kHz; the same
    main.c on the host and mkrobot simulate (f32 controller, double plant) agree."""
    build, out = firmware
    final, worst, steps = (float(v) for v in RESULT.search(out).groups())
    host = [float(v) for v in RESULT.search(make("host", tmp_path)).groups()[:2]]
    sim = subprocess.run([sys.executable, "-m", "mkrobot", "simulate", "--trajectory",
                          "narrow_ellipse", "--law", "robust", "--integral", "--observer",
                          "--precision", "f32", "--sample-time", "0.001"],
                         capture_output=True, text=True, timeout=300)
    values = dict(kv.split("=") for kv in sim.stdout.split() if "=" in kv)
    simulated = (float(values["final_error"]), float(values["max_error"]))
    assert steps == 25000 and 0 < final < worst < 0.2
    # the stack of a step, painted and measured on the M4F, libm's frames included
    assert 0 < int(re.search(r"stack_bytes_per_control_step=(\d+)", out).group(1)) <= 512
    for other in (host, simulated):
        for a, b in zip((final, worst), other):
            assert abs(a - b) <= max(1e-4, 0.01 * abs(b)), ((final, worst), other)
    names = subprocess.run(["arm-none-eabi-nm", str(build / "firmware.elf")],
                           capture_output=True, text=True, check=True).stdout.split()
    assert "mk_ext_step_f32" in names and "mk_control_f32" not in names
    assert not [n for n in names if re.fullmatch(r"__aeabi_(d\w+|f2d|l2d|i2d|ui2d)|sin|cos|exp",
                                                 n)]


@needs_arm
@pytest.mark.slow
def test_firmware_report_is_inside_the_budget(firmware):
    """Controller code linked into the extended firmware <= 8 KiB; the step's frames (step
    and the evaluation it calls) <= 512 B; instructions per step reported."""
    build, _ = firmware
    out = make("report", build)
    linked = int(re.search(r"controller_text_linked=(\d+)", out).group(1))
    frames = {m.group(1): int(m.group(2)) for m in re.finditer(r":(mk_\w+)\s+(\d+)\s+static", out)}
    assert 0 < linked <= 8192
    assert frames["mk_ext_step_f32"] + frames["mk_ext_evaluate_f32"] <= 512
    assert int(re.search(r"instructions_per_control_step=(\d+)", out).group(1)) > 500


def test_firmware_law_must_be_known():
    proc = subprocess.run(["make", "-s", "-C", str(FIRMWARE), "LAW=fancy", "all"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0 and "LAW=fancy: must be robust or extended" in proc.stderr


# ---- saturation and delays (issue "What a real robot measures") -----------------------------

def _saturated_run(limit: float, told: bool, t_end: float = 12.0, ts: float = 0.01):
    """A sampled closed loop in Python on the reference kernels (printed model, narrow
    ellipse, robust law with the observer): the plant gets the command clipped to ``limit``;
    the law is told the limit (``told``) or not (it then books the unclipped command).
    Returns the largest ``|a - y''|`` after 1 s (the observer's acceleration against the
    plant's, under the torque that acted) and the final tracking error."""
    from mkrobot.control.trajectories import get_trajectory, initial_state
    from mkrobot.params import Gains

    model = MKModel()
    fns = extended.reference_functions(model)
    s_, u_ = ca.SX.sym("s", 8), ca.SX.sym("u", 2)
    sdot = model.dynamics(s_, u_)
    speed, heading = s_[5] + s_[6] + s_[7], model.heading(s_)
    turn = (s_[6] - s_[5]) / model.params.d
    forward = sdot[5] + sdot[6] + sdot[7]
    acc = ca.Function("acc", [s_, u_], [ca.vertcat(
        forward * ca.cos(heading) - speed * turn * ca.sin(heading),
        forward * ca.sin(heading) + speed * turn * ca.cos(heading))])
    dyn = ca.Function("dyn", [s_, u_], [sdot])
    ref = get_trajectory("narrow_ellipse").reference_function()
    cubic = Gains().as_tuple()
    gains = np.array([k for i in range(2) for k in law.integral_gains(cubic[3 * i:3 * i + 3], 0)])
    bandwidth = np.array([law.default_bandwidth(gains[4 * i + 1:4 * i + 4]) for i in range(2)])
    settings = np.array([limit if told else BIG["f64"], 0.5, 0.0, 1.0])
    s = np.array(initial_state("narrow_ellipse"), float)
    xc = np.array(fns["ext_init"](s, 0.0)).ravel()
    acting, worst, h = np.zeros(2), 0.0, ts / 10
    for k in range(round(t_end / ts)):
        if k * ts > 1.0:
            worst = max(worst, np.abs(xc[5:7] - np.array(acc(s, acting)).ravel()).max())
        u, _, xc = (np.array(x).ravel() for x in fns["ext_control"](
            s, xc, np.array(ref(k * ts)).ravel(), gains, np.array([0.01, 0.01]), bandwidth,
            settings, ts))
        acting = np.clip(u, -limit, limit)
        for _ in range(10):
            k1 = np.array(dyn(s, acting)).ravel()
            k2 = np.array(dyn(s + h / 2 * k1, acting)).ravel()
            k3 = np.array(dyn(s + h / 2 * k2, acting)).ravel()
            k4 = np.array(dyn(s + h * k3, acting)).ravel()
            s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if not np.all(np.abs(s) < 1e3):
            return np.inf, np.inf
    return worst, float(np.hypot(*(s[:2] - np.array(ref(t_end)).ravel()[:2])))


def test_the_sampled_observer_books_the_torque_as_applied():
    """With the torque limit binding (0.5 N m against the robust law's 3.7 N m peak), the
    observer told the limit keeps its acceleration within 0.01 m/s^2 of the plant's (the
    acceleration under the torque that acted); fed the unclipped command instead, it is off
    by more than 0.1 m/s^2 (0.52 measured)."""
    told, _ = _saturated_run(0.5, True)
    untold, _ = _saturated_run(0.5, False)
    assert told < 0.01 and untold > 0.1


def test_the_c_loop_tells_the_law_its_limit():
    """The same in the C loop: at 10 ms, a 0.3 N m limit and the robust law with the
    observer, the run completes (the observer books the clipped torque), and its Python
    twin agrees."""
    o = SimulationOptions("narrow_ellipse", "robust", observer=True, sample_time=0.01,
                          t_end=12.0, conditions={"torque_limit": 0.3})
    c, py = simulate(o), simulate(dataclasses.replace(o, backend="casadi"))
    assert c.completed and c.outcome.peak_torque == pytest.approx(0.3)
    assert np.abs(c.states - py.states).max() < 1e-8


@pytest.mark.parametrize("mechanisms", [{}, {"observer": True}, {"integral": True},
                                        {"integral": True, "observer": True}],
                         ids=["paper", "observer", "integral", "both"])
@pytest.mark.parametrize("law_name", ["original", "robust"])
def test_a_delay_of_three_samples_with_every_law(law_name, mechanisms):
    """Three samples of delay at 5 ms (15 ms): every law runs with the predictor and tracks
    the narrow ellipse within 2 cm after 10 s (its error without delay is 1.6 cm for the
    robust law); the extended law without the predictor is refused in one line."""
    o = SimulationOptions("narrow_ellipse", law_name, sample_time=0.005, predict_delay=True,
                          conditions={"delay_samples": 3}, **mechanisms)
    result = simulate(o)
    assert result.completed and result.outcome.max_error_after < 0.02
    if mechanisms:
        with pytest.raises(OptionError, match="predict_delay"):
            dataclasses.replace(o, predict_delay=False)


def test_observer_bandwidth_is_bounded_by_the_dead_time():
    """With a sample time, each bandwidth is at most 20 degrees / (3 tau) with the dead time
    tau = (delay + 1/2) ts: on the rigid robot at 10 ms and a sample of delay the rule's
    15.5 rad/s is lowered to that bound (the dead time's phase at 3 b is then 20 degrees);
    at 1 ms it is the rule's; with the predictor only the hold counts; a bandwidth given is
    kept."""
    from mkrobot.model.mechanics import DerivedModel, load_robot
    from mkrobot.simulation.observer_sizing import observer_bandwidths
    from mkrobot.simulation.options import Conditions, SimulationOptions
    from mkrobot.simulation.simulate import resolved

    root = Path(__file__).resolve().parent.parent
    model = DerivedModel(load_robot(root / "examples" / "robots" / "paper.toml"))

    def bands(ts, delay, **changes):
        o = resolved(SimulationOptions("narrow_ellipse", "robust", eps=(0.01, 0.01),
                                       sample_time=ts, observer=True,
                                       conditions=Conditions(delay_samples=delay), **changes),
                     model)
        return o.observer_bandwidths, observer_bandwidths(o, model)

    rule, got = bands(0.01, 1)
    tau = 1.5 * 0.01
    assert rule[0] > 10 and np.allclose(got, np.deg2rad(20.0) / (3 * tau))
    assert math.isclose(3 * got[0] * tau, math.radians(20.0))
    rule, got = bands(0.001, 1)
    assert got == rule
    # with the predictor the delay is its: only the hold's half sample is dead time (a
    # bound of 23.3 rad/s, above the rule's; three samples counted would give 3.3 rad/s)
    rule, got = bands(0.01, 3, predict_delay=True)
    assert got == rule and np.deg2rad(20.0) / (3 * 0.5 * 0.01) > rule[0]
    _, got = bands(0.01, 1, observer_bandwidth=30.0)
    assert got == (30.0, 30.0)
