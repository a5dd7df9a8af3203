"""Parameter layer: defaults, validation, TOML loading, and the bounds that keep the
derivation and the f32 C meaningful (both sides of each, and laws over valid robots)."""
import math
import re

import casadi as ca
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from mkrobot import params as P
from mkrobot.model import MKModel
from mkrobot.params import (PARAM_KEYS, Damping, ParamsError, RobotParams, load_params,
                            params_from_mapping)


def test_defaults_are_the_papers_values():
    p = RobotParams()
    assert (p.R, p.d, p.l, p.lc, p.rc) == (0.254, 0.225, 0.12, 0.165, 0.035)
    assert (p.mc, p.mo, p.mk, p.k1, p.k2, p.gravity) == (7.0, 0.5, 2.0, 0.05, 0.05, 9.81)


def test_frozen():
    with pytest.raises(AttributeError):
        RobotParams().R = 1.0


def test_partial_file_overrides_defaults(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("R = 0.3\nmc = 9\n")
    p = load_params(f)
    assert p.R == 0.3 and p.mc == 9.0 and p.d == RobotParams().d


@pytest.mark.parametrize("key,value,rule", [
    ("R", 0.0, "positive"), ("d", -1.0, "positive"), ("mc", -7, "positive"),
    ("lc", 0, "positive"), ("k1", -0.01, "non-negative"), ("gravity", -9.81, "non-negative"),
    ("l", math.inf, "finite"), ("mo", math.nan, "finite"), ("mk", True, "number"),
    ("rc", "0.1", "number"),
])
def test_each_rule_names_key_and_rule(key, value, rule):
    with pytest.raises(ParamsError, match=rf"^{key}: .*{rule}"):
        params_from_mapping({key: value})


def test_unknown_key(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("R = 0.3\nradius = 1\n")
    with pytest.raises(ParamsError, match="radius: unknown key"):
        load_params(f)


@pytest.mark.parametrize("text", ["R = = 1", "R = 0.3\nR = 0.4\n", "[table\n"])
def test_malformed_toml(tmp_path, text):
    f = tmp_path / "p.toml"
    f.write_text(text)
    with pytest.raises(ParamsError, match="malformed TOML"):
        load_params(f)


def test_nan_in_toml(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("l = nan\n")
    with pytest.raises(ParamsError, match="l: must be finite"):
        load_params(f)


def test_missing_file(tmp_path):
    with pytest.raises(ParamsError, match="cannot read"):
        load_params(tmp_path / "absent.toml")


@pytest.mark.parametrize("eps", [(-0.01, 0.01), (0.0, 0.01), (math.nan, 0.01), (0.01, math.inf),
                                 (True, True), (10**400, 0.01), ("0.01", 0.01)])
def test_invalid_damping(eps):
    with pytest.raises(ParamsError):
        Damping(*eps)


def test_damping_original_and_robust():
    assert Damping(0, 0).as_tuple() == (0, 0)
    assert Damping().as_tuple() == (0.01, 0.01)


# -- bounds that keep the derivation and the f32 C meaningful ----------------------------


PAPER = RobotParams()
ALPHA = np.linspace(-np.pi, np.pi, P.ALPHA_GRID_POINTS)


def numeric_inertia(p):
    """M(alpha) on the grid from the model's CasADi expression (independent of params.py)."""
    alpha = ca.SX.sym("alpha")
    fn = ca.Function("M", [alpha], [MKModel(p).inertia(alpha)]).map(len(ALPHA))
    return np.array(fn(ALPHA)).reshape(3, len(ALPHA), 3).transpose(1, 0, 2)


def numeric_condition(M):
    """Condition number of diag(M)^-1/2 M diag(M)^-1/2 per alpha, by numpy's eigvalsh."""
    scale = 1 / np.sqrt(np.einsum("kii->ki", M))
    S = M * scale[:, :, None] * scale[:, None, :]
    w = np.linalg.eigvalsh(S)
    return w, w[:, -1] / w[:, 0]


def numeric_pivots(M):
    a, b, c, e = M[:, 0, 0], M[:, 0, 1], M[:, 0, 2], M[:, 2, 2]
    return {"a": a, "e": e, "a - b": a - b, "a + b": a + b,
            "e - 2 c^2 / (a + b)": e - 2 * c * c / (a + b)}


@pytest.mark.parametrize("values,fragment", [
    ({"R": 1e308}, "R: 1e+308 is outside float32's normal range"),
    ({"R": 1e-308}, "R: 1e-308 is outside float32's normal range"),
    ({"mc": 1e308}, "mc: 1e+308 is outside float32's normal range"),
    ({"gravity": 1e308}, "gravity: 1e+308 is outside float32's normal range"),
    ({"R": 99999999999999999999},
     "R: the model's coefficient R^2 = 1e+40 is outside [2^-31, 2^31]"),
    ({"mc": 1e-30, "lc": 1e-30, "rc": 1e-30}, "the model's coefficient"),
    ({"mk": 1e-308}, "mk: 1e-308 is outside float32's normal range"),
    ({"l": 5e-324}, "l: 4.94e-324 is outside float32's normal range"),
    ({"mo": 1e-3, "mk": 1e-3, "rc": 1e-3},
     "condition number 5.56e+04 at alpha = 0 rad, above 16777"),
    ({"R": 10**400}, "R: must fit a float (|x| < 1.8e308), got an integer of about 401 digits"),
])
def test_values_that_break_the_derivation_are_refused(values, fragment):
    with pytest.raises(ParamsError) as err:
        params_from_mapping(values)
    assert fragment in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("line,fragment", [
    ('R = "0.3"', "R: must be a number, got '0.3'"),
    ("R = true", "R: must be a number, got True"),
    ("R = [0.3, 0.4]", "R: must be a number, got [0.3, 0.4]"),
    ("[R]\nvalue = 0.3", "R: must be a number, got {'value': 0.3}"),
    ("R = 1979-05-27", "R: must be a number, got datetime.date(1979, 5, 27)"),
    ("R = " + "9" * 400, "R: must fit a float"),
    ("R = 1e400", "R: must be finite, got inf"),
])
def test_toml_values_of_the_wrong_type(tmp_path, line, fragment):
    f = tmp_path / "p.toml"
    f.write_text(line + "\n")
    with pytest.raises(ParamsError) as err:
        load_params(f)
    assert str(err.value) == f"{f}: {fragment}" or (fragment in str(err.value)
                                                      and "\n" not in str(err.value))


@pytest.mark.parametrize("values", [
    {"mc": 50.0}, {"R": 0.05}, {"R": 0.05, "mc": 50.0}, {"k1": 0, "k2": 0}, {"gravity": 0},
    {"mo": 1e-3, "mk": 1e-3}, {"l": 1e-3}, {"R": 2.0}, {"mc": 1000.0}, {"d": 0.02},
])
def test_legitimately_different_robots_stay_valid(values):
    params_from_mapping(values)


def test_float32_range_of_each_value_both_sides():
    tiny, big = P.FLOAT32_TINY, P.FLOAT32_MAX
    for ok in (tiny, big, 0.0):
        assert P._checked_value("gravity", ok) == ok
    for bad in (np.nextafter(tiny, 0), np.nextafter(big, np.inf)):
        with pytest.raises(ParamsError, match="gravity: .* float32's normal range"):
            P._checked_value("gravity", float(bad))


@pytest.mark.parametrize("key,formula_low,formula_high,coefficient", [
    # coefficient(value) = value * coefficient(1): the thresholds follow by division
    ("gravity", "mc gravity l d^2", "mc gravity l d^2 / R",
     {"mc gravity l d^2": PAPER.mc * PAPER.l * PAPER.d**2,
      "mc gravity l d^2 / R": PAPER.mc * PAPER.l * PAPER.d**2 / PAPER.R}),
    ("k1", "4 d^2 k1 / R^2", "4 d^2 k1 / R^2", {"4 d^2 k1 / R^2": 4 * PAPER.d**2 / PAPER.R**2}),
])
def test_coefficient_range_both_sides(key, formula_low, formula_high, coefficient):
    low, high = P.FLOAT32_FOURTH_ROOT_RANGE
    at_low = low / min(coefficient.values())
    at_high = high / max(coefficient.values())
    params_from_mapping({key: at_low * (1 + 1e-9)})
    params_from_mapping({key: at_high * (1 - 1e-9)})
    params_from_mapping({key: 0.0})
    with pytest.raises(ParamsError, match=rf"coefficient {re.escape(formula_low)} = .* outside"):
        params_from_mapping({key: at_low * (1 - 1e-9)})
    with pytest.raises(ParamsError, match=rf"coefficient {re.escape(formula_high)} = .* outside"):
        params_from_mapping({key: at_high * (1 + 1e-9)})


def test_inertia_pivot_range_both_sides():
    """The R = 2 m robot (scaled condition 1.4e4) with its masses scaled by f: M is linear
    in the masses, so its pivots are f times those at f = 1 (computed here from the model)."""
    base = RobotParams(R=2.0)
    pivots = numeric_pivots(numeric_inertia(base))
    low, high = P.FLOAT32_FOURTH_ROOT_RANGE
    smallest = min(v.min() for v in pivots.values())
    largest = max(v.max() for v in pivots.values())
    assert pivots["e - 2 c^2 / (a + b)"].min() == smallest and pivots["a - b"].max() == largest

    def masses(f):
        return {"R": 2.0, "mc": base.mc * f, "mo": base.mo * f, "mk": base.mk * f}
    f_low, f_high = low / smallest, high / largest
    params_from_mapping(masses(f_low * (1 + 1e-7)))
    params_from_mapping(masses(f_high * (1 - 1e-7)))
    with pytest.raises(ParamsError, match=r"M\(alpha\)'s e - 2 c\^2 / \(a \+ b\) = .* outside"):
        params_from_mapping(masses(f_low * (1 - 1e-7)))
    with pytest.raises(ParamsError, match=r"M\(alpha\)'s a - b = .* outside"):
        params_from_mapping(masses(f_high * (1 + 1e-7)))


def test_condition_bound_both_sides():
    """The wheel radius where M's scaled condition number (numpy's eigenvalues of the
    model's M) reaches 16777, by bisection; just below it is valid, just above it is not."""
    def condition(R):
        unchecked = P._Unchecked(**{**PAPER.as_dict(), "R": R})  # past the bound too
        return numeric_condition(numeric_inertia(unchecked))[1].max()
    lo, hi = 1.0, 4.0
    assert condition(lo) < P.INERTIA_CONDITION_MAX < condition(hi)
    for _ in range(40):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if condition(mid) < P.INERTIA_CONDITION_MAX else (lo, mid)
    RobotParams(R=lo * (1 - 1e-6))
    with pytest.raises(ParamsError, match="condition number 1.68e\\+04 .* above 16777"):
        RobotParams(R=hi * (1 + 1e-6))


@pytest.mark.slow
def test_condition_bound_keeps_the_f32_dynamics_within_1e3(monkeypatch, tmp_path):
    """The bound's reason: near it (R = 2 m, condition 1.4e4) the f32 dynamics stay within
    1e-3 of the f64 ones; far past it (condition 5.8e5, built with validation bypassed) they
    do not. (Measured over seeds 0-24: near 3.1e-4 to 4.6e-4, far 6.4e-3 to 2.0e-2.)"""
    from mkrobot.emission.generate import generate
    from mkrobot.runtime.compiled import load_controller

    rng = np.random.default_rng(7)

    def f32_error(folder, p):
        """Over states with alpha within 0.1 rad of where M is worst conditioned."""
        worst = P.inertia_condition(p)[1]
        states = np.c_[rng.uniform(-5, 5, (300, 4)), worst + rng.uniform(-0.1, 0.1, 300),
                       rng.uniform(-1.5, 1.5, (300, 3))]
        torques = rng.uniform(-2, 2, (300, 2))
        c64, c32 = load_controller(folder, "f64"), load_controller(folder, "f32")
        ref = np.array([c64.dynamics(s, u)[1]["sdot"] for s, u in zip(states, torques)])
        got = np.array([c32.dynamics(s, u)[1]["sdot"] for s, u in zip(states, torques)])
        return (np.abs(got - ref).max(axis=0) / np.abs(ref).max(axis=0)).max()

    near = RobotParams(R=2.0)
    assert 1e4 < P.inertia_condition(near)[0] <= P.INERTIA_CONDITION_MAX
    generate(MKModel(near), tmp_path / "near")
    assert f32_error(tmp_path / "near", near) <= P.F32_ACCURACY
    monkeypatch.setattr(P, "validate", lambda p: None)
    far = RobotParams(mo=1e-4, mk=1e-4, rc=1e-4)
    assert P.inertia_condition(far)[0] > 30 * P.INERTIA_CONDITION_MAX
    generate(MKModel(far), tmp_path / "far")
    assert f32_error(tmp_path / "far", far) > P.F32_ACCURACY


def test_closed_form_blocks_equal_the_models_inertia():
    for p in (PAPER, RobotParams(R=2.0), RobotParams(mo=1e-3, mk=1e-3, l=0.3, rc=0.01)):
        M = numeric_inertia(p)
        blocks = P.InertiaBlocks.of(p)
        np.testing.assert_allclose(blocks.a, M[:, 0, 0], rtol=1e-13)
        np.testing.assert_allclose(blocks.e, M[:, 2, 2], rtol=1e-13)
        np.testing.assert_allclose(blocks.total, M[:, 0, 0] + M[:, 0, 1], rtol=1e-12)
        np.testing.assert_allclose(blocks.difference, M[:, 0, 0] - M[:, 0, 1], rtol=1e-12)
        a, b, c, e = M[:, 0, 0], M[:, 0, 1], M[:, 0, 2], M[:, 2, 2]
        np.testing.assert_allclose(blocks.block_det, (a + b) * e - 2 * c * c,
                                   rtol=1e-12 * ((a + b) * e / blocks.block_det).max())
        np.testing.assert_allclose(blocks.condition(), numeric_condition(M)[1], rtol=1e-8)


_LITERAL = re.compile(r"(?<![\w.])(\d+\.\d*(?:e[+-]?\d+)?|\d+e[+-]?\d+)f?\b")


def emitted_constants(text):
    return [float(x) for x in _LITERAL.findall(text)]


@st.composite
def robots(draw):
    """The paper's robot with each value, and the scale of lengths, masses, friction and
    gravity, moved by large random factors; friction and gravity sometimes exactly 0."""
    values = {k: getattr(PAPER, k) * 10 ** draw(st.floats(-1.5, 1.5)) for k in PARAM_KEYS}
    for group, span in ((("R", "d", "l", "lc", "rc"), 6), (("mc", "mo", "mk"), 10),
                        (("k1", "k2"), 12), (("gravity",), 12)):
        scale = 10 ** draw(st.floats(-span, span))
        for k in group:
            values[k] *= scale
    for k in ("k1", "k2", "gravity"):
        if draw(st.booleans()) and draw(st.booleans()):
            values[k] = 0.0
    return values


@settings(max_examples=60)
@given(robots())
@pytest.mark.slow
def test_every_valid_robot_has_finite_representable_constants_and_a_positive_definite_M(values):
    try:
        p = params_from_mapping(values)
    except ParamsError:
        assume(False)
    for formula, _, value_of in P.MODEL_COEFFICIENTS:
        assert np.isfinite(value_of(p)), formula
    w, condition = numeric_condition(numeric_inertia(p))
    assert (w > 0).all()
    assert condition.max() <= P.INERTIA_CONDITION_MAX * (1 + 1e-9)
    from mkrobot.emission.capi import generated_files
    files = generated_files(MKModel(p))
    for law in ("controller", "extended"):
        f32 = [c for c in emitted_constants(files[f"mk_{law}_f32.c"]) if c != 0]
        assert f32 and all(P.FLOAT32_TINY <= abs(c) <= P.FLOAT32_MAX for c in f32), law
        assert all(np.isfinite(emitted_constants(files[f"mk_{law}_f64.c"]))), law


GROUPS = {"lengths": ("R", "d", "l", "lc", "rc"), "masses": ("mc", "mo", "mk"),
          "friction": ("k1", "k2"), "gravity": ("gravity",)}


def edge_of_validity(group, direction):
    """The paper's robot with ``group`` scaled to the last valid factor (bisection on log10)."""
    def valid(exponent):
        try:
            params_from_mapping({k: getattr(PAPER, k) * 10**exponent for k in GROUPS[group]})
            return True
        except ParamsError:
            return False
    lo, hi = 0.0, 60.0 * direction
    assert valid(lo) and not valid(hi)
    for _ in range(50):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if valid(mid) else (lo, mid)
    return params_from_mapping({k: getattr(PAPER, k) * 10**lo for k in GROUPS[group]})


@pytest.mark.parametrize("direction", [-1, 1], ids=["smallest", "largest"])
@pytest.mark.parametrize("group", list(GROUPS))
@pytest.mark.slow
def test_robots_at_the_edge_of_validity_run_in_f32(group, direction, tmp_path):
    """At the edge, the f32 C's constants are normal float32 numbers and the f32 controller
    and dynamics return MK_OK wherever the f64 ones do."""
    from mkrobot.emission.capi import generated_files
    from mkrobot.emission.generate import generate
    from mkrobot.runtime.compiled import load_controller

    p = edge_of_validity(group, direction)
    f32 = [c for c in emitted_constants(generated_files(MKModel(p))["mk_controller_f32.c"]) if c]
    assert all(P.FLOAT32_TINY <= abs(c) <= P.FLOAT32_MAX for c in f32)
    generate(MKModel(p), tmp_path / "g")
    c64, c32 = load_controller(tmp_path / "g", "f64"), load_controller(tmp_path / "g", "f32")
    rng = np.random.default_rng(3)
    gains = np.array([7.0, 20, 20, 7, 20, 20])
    for _ in range(100):
        s = np.r_[rng.uniform(-5, 5, 4), rng.uniform(-np.pi, np.pi), rng.uniform(-1.5, 1.5, 3)]
        q, ref, eps = rng.uniform(-5, 5), rng.uniform(-1, 1, 8), rng.uniform(1e-3, 0.1, 2)
        code64, out = c64.control(s, q, ref, gains, eps)
        if code64 == 0:
            assert c32.control(s, q, ref, gains, eps)[0] == 0
            assert c32.dynamics(s, out["u"])[0] == c64.dynamics(s, out["u"])[0] == 0
