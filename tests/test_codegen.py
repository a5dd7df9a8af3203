"""Emission layer (codegen/): literals, operations, float-cleanliness, build and load.

Knows nothing of robots: every Function here is a toy.
"""
import ctypes
from fractions import Fraction
import re

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from codegen.build import BuildError, BuildOptions, build_shared_library
from codegen.emit import EmitError, Kernel, count_operations, emit_function, emit_kernels, format_literal
from codegen.load import Arg, CFunction, load_library
from codegen.options import F32, F64, EmitOptions

x = ca.SX.sym("x", 3)
TOY = ca.Function("toy", [x], [ca.vertcat(
    ca.sin(x[0]) * ca.cos(x[1]) + ca.sqrt(x[2] ** 2 + 1) / 3.0,
    x[0] / (x[1] ** 2 + 2) + x[2] / (x[1] ** 2 + 2) - 0.1 * x[0],
    ca.fmax(x[0], x[1]) + ca.if_else(x[2] > 0, x[0], -x[1]) + ca.atan2(x[0], 1 + x[1] ** 2),
    ca.exp(-x[0] ** 2) * ca.fabs(x[1]) + x[2] ** 3)], ["x"], ["y"])


@settings(max_examples=300)
@given(st.floats(allow_nan=False, allow_infinity=False, width=64))
def test_literals_round_trip(value):
    f64 = format_literal(value, F64)
    assert float(f64.strip("()")) == value
    if abs(value) > float(np.finfo(np.float32).max):
        with pytest.raises(EmitError, match="overflows float"):
            format_literal(value, F32)
        return
    f32 = format_literal(value, F32)
    assert f32.rstrip(")").endswith("f")
    assert np.float32(float(f32.strip("()").rstrip("f"))) == np.float32(value)


def test_non_finite_constant_is_an_error():
    with pytest.raises(EmitError, match="non-finite"):
        format_literal(float("inf"), F64)


def test_f32_source_is_float_clean():
    src = emit_function(TOY, "toy", EmitOptions("f32", "t_"))
    assert "double" not in src
    for fn in ("sin", "cos", "sqrt", "exp", "fabs", "fmax", "atan2"):
        assert re.search(rf"\b{fn}\(", src) is None, fn
        assert re.search(rf"\b{fn}f\(", src), fn
    for literal in re.findall(r"(?<![\w.])(\d+\.\d*(?:e[-+]?\d+)?f?)", src):
        assert literal.endswith("f"), literal


def test_emission_is_deterministic():
    a = emit_kernels([Kernel("toy", TOY)], EmitOptions("f32", "t_"))
    b = emit_kernels([Kernel("toy", TOY)], EmitOptions("f32", "t_"))
    assert a == b


def test_divisions_share_a_reciprocal_and_constants_fold():
    y = ca.SX.sym("y", 2)
    den = y[1] + 1
    fn = ca.Function("f", [y], [ca.vertcat(y[0] / den, 3 / den, y[0] / 7.0)])
    assert count_operations(fn)["div"] == 1
    src = emit_function(fn, "f", EmitOptions())
    assert src.count(" / ") == 1 and "0.14285714285714285" in src
    plain = ca.Function("g", [y], [y[0] / (y[1] + 1)])
    assert count_operations(plain)["div"] == 1


@pytest.mark.parametrize("bad,match", [
    (ca.Function("s", [ca.SX.sym("a", ca.Sparsity.lower(2))], [1]), "not dense"),
    (ca.Function("m", [ca.MX.sym("a")], [ca.MX.sym("a") * 0 + 1]), "only SX"),
])
def test_unsupported_functions(bad, match):
    with pytest.raises(EmitError, match=match):
        emit_function(bad, "k", EmitOptions())


def test_options_are_validated():
    with pytest.raises(ValueError, match="precision"):
        EmitOptions(precision="f16")
    with pytest.raises(ValueError, match="prefix"):
        EmitOptions(prefix="9bad")


@pytest.fixture(scope="module")
def toy_library(tmp_path_factory):
    folder = tmp_path_factory.mktemp("toy")
    parts = ["#include <math.h>\n"]
    for precision in ("f32", "f64"):
        parts.append(emit_function(TOY, f"toy_{precision}", EmitOptions(precision, "t_", static=False)))
    src = folder / "toy.c"
    src.write_text("\n".join(parts))
    flags = ("-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-Wno-missing-prototypes",
             "-O2")
    return load_library(build_shared_library([src], folder / "toy.so", BuildOptions(flags=flags)))


@pytest.mark.parametrize("precision,rtol", [("f64", 1e-13), ("f32", 2e-5)])
def test_compiled_matches_casadi(toy_library, precision, rtol):
    dt = "float64" if precision == "f64" else "float32"
    fn = CFunction(toy_library, f"t_toy_{precision}", [Arg("x", "in", (3,), dt),
                                                       Arg("y", "out", (4,), dt)],
                   restype=None)
    rng = np.random.default_rng(3)
    for _ in range(200):
        xv = rng.uniform(-3, 3, 3)
        _, out = fn(xv)
        expected = np.array(TOY(xv)).ravel()
        np.testing.assert_allclose(out["y"], expected, rtol=rtol, atol=rtol * np.abs(expected).max())


def test_wrapper_checks_shapes_and_dtypes(toy_library):
    fn = CFunction(toy_library, "t_toy_f64", [Arg("x", "in", (3,)), Arg("y", "out", (4,))],
                   restype=None)
    with pytest.raises(ValueError, match="x must have shape"):
        fn(np.zeros(4))
    with pytest.raises(ValueError, match="x must be real"):
        fn(np.array(["a", "b", "c"]))
    with pytest.raises(ValueError, match="expected 1 inputs"):
        fn(np.zeros(3), np.zeros(3))


def test_build_error_carries_compiler_message(tmp_path):
    src = tmp_path / "bad.c"
    src.write_text("int f(void) { return undeclared; }\n")
    with pytest.raises(BuildError, match="undeclared"):
        build_shared_library([src], tmp_path / "bad.so")
    assert not (tmp_path / "bad.so").exists()
    assert list(tmp_path.glob("*.so")) == []


def test_non_finite_propagation_follows_preserving_paths():
    from codegen.emit import non_finite_propagation
    a = ca.SX.sym("a", 4)
    fn = ca.Function("p", [a], [ca.vertcat(a[0] * a[1] / a[2], ca.exp(a[3]) + 1)])
    flags = non_finite_propagation(fn)[0]
    assert flags == [True, True, False, False]  # x / inf = 0 and exp(-inf) = 0 lose it


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2), st.sampled_from([np.nan, np.inf, -np.inf]),
       st.lists(st.floats(-5, 5), min_size=3, max_size=3))
def test_propagation_claim_holds_numerically(index, bad, values):
    """Where the analysis says an input propagates, a NaN/inf there makes an output non-finite."""
    from codegen.emit import non_finite_propagation
    flags = non_finite_propagation(TOY)[0]
    x_val = np.array(values)
    x_val[index] = bad
    if flags[index]:
        assert not np.all(np.isfinite(np.array(TOY(x_val)).ravel()))


def test_non_finite_propagation_of_chosen_outputs():
    from codegen.emit import non_finite_propagation
    a = ca.SX.sym("a", 2)
    fn = ca.Function("p", [a], [a[0] + 1, a[1] * 2])
    assert non_finite_propagation(fn) == [[True, True]]
    assert non_finite_propagation(fn, outputs=[0]) == [[True, False]]


EQUALITY = ca.Function("eq", [x], [ca.vertcat(
    x[0] == x[1], x[0] != x[1], ca.logic_not(x[2]), ca.logic_and(x[0], x[2]),
    ca.logic_or(x[1], x[2]), ca.if_else(x[2] != 0, x[0] / x[2], 0))], ["x"], ["y"])


def test_equality_is_emitted_without_float_equal(tmp_path):
    """==, !=, !, &&, || and if_else compile under -Wfloat-equal and agree with CasADi on
    NaN, signed zeros and infinities."""
    src = tmp_path / "eq.c"
    src.write_text("#include <math.h>\n" + emit_function(EQUALITY, "eq", EmitOptions(static=False)))
    assert " == " not in src.read_text() and " != " not in src.read_text()
    flags = ("-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-Wfloat-equal",
             "-Wno-missing-prototypes", "-O2")
    lib = load_library(build_shared_library([src], tmp_path / "eq.so", BuildOptions(flags=flags)))
    fn = CFunction(lib, "eq", [Arg("x", "in", (3,)), Arg("y", "out", (6,))], restype=None)
    special = [0.0, -0.0, 1.0, -2.5, np.inf, -np.inf, np.nan]
    for a in special:
        for b in special:
            for c in special:
                _, out = fn(np.array([a, b, c]))
                expected = np.array(EQUALITY([a, b, c])).ravel()
                np.testing.assert_array_equal(out["y"], expected, err_msg=str((a, b, c)))


ROUNDED = ca.Function("r", [x], [ca.vertcat(
    (x[0] + x[1]) * x[2] - x[0] * x[1] / 3.0, x[0] / (x[1] * x[1] + x[2]),
    ca.sqrt(x[0] * x[0] + x[1] * x[1]) - ca.fabs(x[2]) / 7.0)], ["x"], ["y"])


@pytest.mark.parametrize("real", [np.float32, np.float64])
def test_rounding_bound_holds_and_is_not_vacuous(real):
    """The emitted program run in float32 / float64 (numpy rounds each operation as C does)
    stays within error_bound of the long-double result; the bound is within 100x of the
    worst error, and a program that differs by one rounding too many breaks it."""
    from codegen.interpret import evaluate
    from codegen.rounding import error_bound
    u = float(np.finfo(real).eps / 2)
    rng = np.random.default_rng(1)
    X = rng.uniform(-3, 3, (20000, 3)).astype(real).astype(float)
    exact = np.asarray(evaluate(ROUNDED, [X], np.longdouble, as_emitted=True)[0], dtype=np.longdouble)
    got = np.asarray(evaluate(ROUNDED, [X], real, as_emitted=True)[0], dtype=float)
    bound = error_bound(ROUNDED, [X], u)[0]
    ratio = np.abs(got - exact) / bound
    assert ratio.max() <= 1.0 and ratio.max() > 0.01
    # a 3 u error in the first output's constant: no longer within the bound
    wrong = np.asarray(evaluate(ca.Function("w", [x], [ca.vertcat(
        (x[0] + x[1]) * x[2] - x[0] * x[1] / (3.0 * (1 + 6 * u)))]), [X], real)[0], dtype=float)
    assert (np.abs(wrong[:, 0] - exact[:, 0]) / bound[:, 0]).max() > 1.0


def test_rounding_bound_of_the_compiled_toy(toy_library):
    """TOY compiled (sin, cos, exp, atan2, fmax, if_else ...) within its bound, both precisions."""
    from codegen.interpret import evaluate
    from codegen.rounding import error_bound
    rng = np.random.default_rng(2)
    for precision, real in (("f64", np.float64), ("f32", np.float32)):
        fn = CFunction(toy_library, f"t_toy_{precision}",
                       [Arg("x", "in", (3,), np.dtype(real).name),
                        Arg("y", "out", (4,), np.dtype(real).name)], restype=None)
        X = rng.uniform(-3, 3, (2000, 3)).astype(real).astype(float)
        got = np.array([fn(xv)[1]["y"] for xv in X], dtype=float)
        exact = np.asarray(evaluate(TOY, [X], np.longdouble, as_emitted=True)[0], dtype=np.longdouble)
        bound = error_bound(TOY, [X], float(np.finfo(real).eps / 2))[0]
        assert np.all(np.abs(got - exact) <= bound), precision


# ---------------------------------------------------------------- simplification passes (simplify.py)

from codegen.passes import simplify as simp  # noqa: E402
from codegen.passes import structure  # noqa: E402
from codegen.interpret import evaluate  # noqa: E402

v = ca.SX.sym("v", 4)
A, B, C, D_ = v[0], v[1], v[2], v[3]
SIMPLE_POINTS = np.random.default_rng(7).uniform(-2, 2, (200, 4))


def _agree(expr, other, symbols=(v,), points=SIMPLE_POINTS, tol=1e-12):
    """Same values at ``points`` (long double), relative to 1 + |value|."""
    f = ca.Function("f", list(symbols), [ca.densify(ca.SX(expr))])
    g = ca.Function("g", list(symbols), [ca.densify(ca.SX(other))])
    (x,), (y,) = evaluate(f, [points]), evaluate(g, [points])
    x, y = np.asarray(x, float), np.asarray(y, float)
    return bool(np.all(np.abs(x - y) <= tol * (1 + np.abs(x))))


@pytest.mark.parametrize("expr,known,ops", [
    (A * B + A * C, A * (B + C), 2),                                # common factor
    ((A + B) * (A - B) + B * B, A * A, 1),                          # collection cancels
    (A * B * C + A * B * D_ + A * C, A * (B * (C + D_) + C), 4),    # Horner steps
    (ca.sin(A) ** 2 * B + ca.cos(A) ** 2 * B, B, 0),                # Pythagorean collection
    ((A * B) / (B * C), A / C, 1),                                  # monomial cancellation
    ((2 * A + 2 * B) / (A + B), ca.SX(2), 0),                       # content of a divisor
    ((A - B) * (2 * B + C) - (A - B) * (2 * A + C), -2 * (A - B) ** 2, 3),  # known divisor
    (-(A * 3) - B * 3, -3 * (A + B), 2),                            # sign into the literal
    (0.5 * (A * B) + 0.5 * (A * C) + 0.5 * D_, 0.5 * (A * (B + C) + D_), 4),
    (A / (1 + B * B) + C / (1 + B * B), (A + C) / (1 + B * B), 4),  # one shared division
    ((A * C + B * C) * (1 / (A + B)), C, 0),                        # a sum meets its reciprocal
])
def test_simplify_reaches_the_known_form(expr, known, ops):
    result = simp.simplify(expr, [v])
    assert simp.operations([result], [v]) == ops == simp.operations([ca.cse(known)], [v])
    assert _agree(result, expr)


def test_comparison_of_values_detects_a_wrong_rewrite():
    assert not _agree(A * B + A * C, A * (B + C) + 1e-9 * D_)


_ATOMS = [A, B, C, D_, ca.sin(A), ca.cos(A), ca.SX(0.75), ca.SX(-3.0)]


def _expression(draw_tree):
    """An SX expression from a nested tuple drawn by hypothesis."""
    kind = draw_tree[0]
    if kind == "leaf":
        return _ATOMS[draw_tree[1]]
    a, b = _expression(draw_tree[1]), _expression(draw_tree[2])
    if kind == "+":
        return a + b
    if kind == "-":
        return a - b
    if kind == "*":
        return a * b
    return a / (1.5 + b * b)  # denominators bounded away from zero


_trees = st.recursive(
    st.tuples(st.just("leaf"), st.integers(0, len(_ATOMS) - 1)),
    lambda inner: st.tuples(st.sampled_from(["+", "-", "*", "/"]), inner, inner),
    max_leaves=14)


@settings(max_examples=150, deadline=None)
@given(st.lists(_trees, min_size=1, max_size=3))
def test_simplify_preserves_values_and_never_adds_operations(trees):
    exprs = ca.vertcat(*[_expression(t) for t in trees])
    result = simp.simplify(exprs, [v])
    assert simp.operations([result], [v]) <= simp.operations([ca.cse(exprs)], [v])
    assert _agree(result, exprs, tol=1e-11)


def test_simplify_is_deterministic():
    e = ca.vertcat((A - B) * (2 * B + C) - (A - B) * (2 * A + C), ca.sin(C) * (A + B) ** 2)
    assert str(simp.simplify(e, [v])) == str(simp.simplify(e, [v]))


def test_canonical_form_is_exact_in_rationals():
    """0.1 + 0.2 - 0.3 is not 0 in floats but the constants are exact binary fractions: the
    canonical form keeps their exact sum (5.55e-17), and x (0.1 + 0.2) - 0.3 x keeps it too."""
    x = ca.SX.sym("x")
    _, (values,) = simp.canonical([x * 0.1 + x * 0.2 - x * 0.3], [x])
    (coef,) = values[0].values()
    assert coef == Fraction(0.1) + Fraction(0.2) - Fraction(0.3) != 0


def test_coefficients_within_a_few_ulps_of_one_are_snapped():
    x = ca.SX.sym("x")
    near_one = np.nextafter(np.nextafter(1.0, 2.0), 2.0)   # 1 + 2 ulp
    assert simp.operations([simp.simplify(x * near_one, [x])], [x]) == 0
    far = 1.0 + 2.0 ** -40
    assert simp.operations([simp.simplify(x * far, [x])], [x]) == 1


def test_simplify_options_are_validated():
    with pytest.raises(ValueError, match="max_terms"):
        simp.SimplifyOptions(max_terms=0)
    with pytest.raises(ValueError, match="snap_ulps"):
        simp.SimplifyOptions(snap_ulps=-1)


# ---------------------------------------------------------------- structure of matrices (structure.py)

t = ca.SX.sym("t")


def _pair_symmetric(a, b, c, e):
    return ca.blockcat([[a, b, c], [b, a, c], [c, c, e]])


PAIR = _pair_symmetric(2 + ca.sin(t) ** 2, 0.5 - ca.sin(t) ** 2, 0.3 * ca.cos(t), 1.5 + 0.2 * ca.cos(t))


def test_pair_symmetry_found_with_its_blocks():
    s = structure.analyze(PAIR, [t])
    assert s.symmetric and s.permutations == ((1, 0, 2),)
    assert sorted(map(len, s.blocks)) == [1, 2]
    basis = s.basis
    K = np.array(ca.Function("K", [t], [ca.mtimes(ca.mtimes(basis.T.astype(float), PAIR),
                                                  basis.astype(float))])(0.7))
    off = [(i, j) for bi in s.blocks for bj in s.blocks if bi != bj for i in bi for j in bj]
    assert all(K[i, j] == 0 for i, j in off)


def test_broken_symmetry_is_not_detected():
    broken = PAIR + ca.blockcat([[1e-3, 0, 0], [0, 0, 0], [0, 0, 0]])
    s = structure.analyze(broken, [t])
    assert s.symmetric and s.permutations == ()
    assert s.relation((0, 0), (1, 1)) == structure.DIFFERENT
    assert s.blocks == ((0, 1, 2),)


def _near_pair(extra=0):
    w = ca.sin(t) ** 2
    return ca.blockcat([[2.1 + w + extra, 0.5 - w, 0.3 * ca.cos(t)],
                        [0.5 - w, 2 + w, 0.2 * ca.cos(t)],
                        [0.3 * ca.cos(t), 0.2 * ca.cos(t), 1.5 + 0.2 * ca.cos(t)]])


def test_near_symmetry_found_as_a_pair_basis():
    """M11 - M22 and M11 + 2 M12 + M22 constant, no symmetric permutation: the basis (e1 + e2,
    e1 - e2, e3), constant pivot first, puts constants in V^T M V (2.6 + 2.6 and 0.1 exactly);
    with M11 - M22 not constant (0.001 cos t added) nothing is gained and the basis is I."""
    s = structure.analyze(_near_pair(), [t])
    assert s.permutations == () and s.blocks == ((0, 1, 2),)
    assert s.basis.tolist() == [[1, 1, 0], [1, -1, 0], [0, 0, 1]]
    V = ca.DM(s.basis.astype(float))
    K = ca.Function("K", [t], [ca.mtimes(ca.mtimes(V.T, _near_pair()), V)])
    first, second = np.array(K(0.3)), np.array(K(1.9))
    np.testing.assert_allclose(first[:2, 0], [5.1, 0.1], rtol=1e-15)
    np.testing.assert_allclose(second[:2, 0], [5.1, 0.1], rtol=1e-15)
    assert not np.isclose(first[2, 2], second[2, 2])
    broken = structure.analyze(_near_pair(1e-3 * ca.cos(t)), [t])
    assert broken.basis.tolist() == np.eye(3, dtype=int).tolist()


def test_equal_entries_written_differently_are_proven_equal():
    m = ca.blockcat([[1 + ca.sin(t) ** 2, 0.2], [0.2, 2 - ca.cos(t) ** 2]])
    s = structure.analyze(m, [t])
    assert s.relation((0, 0), (1, 1)) == structure.EQUAL
    assert s.permutations == ((1, 0),)


def test_numerically_equal_but_unproven_entries_are_undecided():
    m = ca.blockcat([[ca.tan(t) + 2, 0.1], [0.1, ca.sin(t) / ca.cos(t) + 2]])
    s = structure.analyze(m, [t])
    assert s.relation((0, 0), (1, 1)) == structure.UNDECIDED
    assert s.permutations == ()


def test_two_commuting_symmetries_diagonalize():
    a, b, c, d = 3 + ca.cos(t), 0.4 * ca.sin(t), 0.2, 0.1 * ca.cos(t)
    m = ca.blockcat([[a, b, c, d], [b, a, d, c], [c, d, a, b], [d, c, b, a]])
    s = structure.analyze(m, [t])
    assert {(1, 0, 3, 2), (2, 3, 0, 1)} <= set(s.permutations)
    assert s.blocks == ((0,), (1,), (2,), (3,))


def test_zero_pattern_splits_blocks():
    m = ca.blockcat([[2 + ca.sin(t) ** 2, 0, 0.3], [0, 1 + ca.cos(t) ** 2, 0],
                     [0.3, 0, 2.0]])
    s = structure.analyze(m, [t])
    assert sorted(map(len, s.blocks)) == [1, 2]


@pytest.mark.parametrize("shared", [False, True])
@pytest.mark.parametrize("matrix", ["pair", "broken", "four"])
def test_block_solve_matches_a_dense_solve(matrix, shared):
    a, b, c, d = 3 + ca.cos(t), 0.4 * ca.sin(t), 0.2, 0.1 * ca.cos(t)
    m = {"pair": PAIR, "broken": PAIR + ca.blockcat([[0.1, 0, 0.05], [0, 0, 0], [0.05, 0, 0]]),
         "four": ca.blockcat([[a, b, c, d], [b, a, d, c], [c, d, a, b], [d, c, b, a]])}[matrix]
    n = m.shape[0]
    rhs = ca.SX.sym("b", n)
    s = structure.analyze(m, [t])
    solver = structure.BlockSolve.build(m, s, [t], shared=shared)
    fn = ca.Function("x", [t, rhs], [solver.solve(rhs), ca.solve(m, rhs)])
    divisions = count_operations(ca.Function("x", [t, rhs], [solver.solve(rhs)]))["div"]
    # shared: one division, except that CasADi rewrites (1 / (a b)) b into 1 / a on
    # construction, so two blocks keep two
    assert divisions == (1 if shared and len(s.blocks) != 2 else len(s.blocks))
    rng = np.random.default_rng(4)
    for _ in range(50):
        mine, dense = fn(rng.uniform(-3, 3), rng.uniform(-2, 2, n))
        np.testing.assert_allclose(np.array(mine), np.array(dense), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("matrix", ["pair", "broken", "four"])
def test_ldl_block_solve_matches_a_dense_solve_with_one_division_per_pivot(matrix):
    """Blocks of size >= 2 by L D L^T: the dense solve to 1e-12 (staged through symbols too),
    at most one division per pivot; a wrong multiplier is caught."""
    a, b, c, d = 3 + ca.cos(t), 0.4 * ca.sin(t), 0.2, 0.1 * ca.cos(t)
    m = {"pair": PAIR, "broken": PAIR + ca.blockcat([[0.1, 0, 0.05], [0, 0, 0], [0.05, 0, 0]]),
         "four": ca.blockcat([[a, b, c, d], [b, a, d, c], [c, d, a, b], [d, c, b, a]])}[matrix]
    n = m.shape[0]
    rhs = ca.SX.sym("b", n)
    s = structure.analyze(m, [t])
    K = structure.BlockSolve.build(m, s, [t]).adapted_matrix()
    solver = structure.BlockSolve.from_blocks(ca.DM(s.basis.astype(float)), s.blocks, K,
                                              ldl_from=2)
    values, symbols = [], []

    def define(name, value):   # stage every factor as a symbol, substituted afterwards
        sym = ca.SX.sym(name, value.shape)
        symbols.append(sym)
        values.append(value)
        return sym

    staged = solver.staged(define)
    x = staged.solve(rhs)
    for sym, val in zip(reversed(symbols), reversed(values)):
        x = ca.substitute(x, sym, val)
    direct = solver.solve(rhs)
    fn = ca.Function("x", [t, rhs], [direct, x, ca.solve(m, rhs)])
    pivots = sum(len(block) if len(block) >= 2 else 1 for block in s.blocks)
    # at most one division per pivot (the emitter folds a division by a constant pivot)
    assert count_operations(ca.Function("x", [t, rhs], [direct]))["div"] <= pivots
    rng = np.random.default_rng(5)
    for _ in range(50):
        mine, via_stages, dense = fn(rng.uniform(-3, 3), rng.uniform(-2, 2, n))
        np.testing.assert_allclose(np.array(mine), np.array(dense), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.array(via_stages), np.array(dense), rtol=1e-12,
                                   atol=1e-12)
    factored = [f for f in solver.factors if f is not None]
    if not factored:   # every block 1x1 (two commuting symmetries): nothing factored
        assert all(len(block) == 1 for block in s.blocks)
        return
    L, r = factored[0]
    broken = structure._ldl_solve(L + _lower_bump(L), r, ca.DM.ones(L.shape[0], 1))
    right = structure._ldl_solve(L, r, ca.DM.ones(L.shape[0], 1))
    gap = ca.Function("gap", [t], [broken - right])
    assert np.abs(np.array(gap(0.3))).max() > 1e-3


def _lower_bump(L):
    """0.1 added to the first multiplier below the diagonal of ``L``."""
    bump = ca.SX.zeros(L.shape)
    bump[1, 0] = 0.1
    return bump


def test_factor_through_a_constant_row_space():
    x = ca.SX.sym("x", 3)
    T = ca.DM([[1, 1, 1], [-4.0, 4.0, 0]])
    J = ca.vertcat(ca.horzcat(ca.cos(x[0]), ca.cos(x[0]), ca.cos(x[0])),
                   ca.horzcat(x[1] - 1, x[1] + 1, x[1]))
    L = structure.factor_through(J, T, [x])
    assert L is not None and L.shape == (2, 2)
    gap = ca.Function("gap", [x], [J - ca.mtimes(L, T)])
    assert np.abs(np.array(gap([0.3, -1.2, 2.0]))).max() < 1e-15
    assert structure.factor_through(ca.horzcat(x[0], 0, 0), T, [x]) is None


def test_trigonometric_identities_of_higher_powers_are_proven():
    m = ca.blockcat([[ca.sin(t) ** 4 + 1, 0.2], [0.2, (1 - ca.cos(t) ** 2) ** 2 + 1]])
    assert structure.analyze(m, [t]).relation((0, 0), (1, 1)) == structure.EQUAL


def test_coefficient_rounding_is_equal_only_when_asked():
    x = ca.SX.sym("x")
    m = ca.blockcat([[x * (0.1 + 0.2) + 3, 0.5], [0.5, x * 0.3 + 3]])  # 0.30000000000000004
    assert structure.analyze(m, [x]).relation((0, 0), (1, 1)) == structure.UNDECIDED
    loose = structure.StructureOptions(coefficient_rtol=1e-15)
    assert structure.analyze(m, [x], loose).relation((0, 0), (1, 1)) == structure.EQUAL


def test_a_perfect_square_is_found_without_its_root_written():
    e = 0.7 * A * A - 1.4 * A * B + 0.7 * B * B + C
    result = simp.simplify(e, [v])
    assert simp.operations([result], [v]) == 4 and _agree(result, e)  # 0.7 (A - B)^2 + C


TRIG = ca.Function("trig", [x], [ca.vertcat(
    ca.sin(x[0]) * ca.cos(x[0]) + ca.cos(x[1]), ca.sin(x[1]) - x[2] * ca.sin(x[0]),
    ca.cos(x[2] * 3.0))], ["x"], ["y"])


@pytest.fixture(scope="module")
def trig_library(tmp_path_factory):
    from codegen.emit import includes
    folder = tmp_path_factory.mktemp("trig")
    parts = []
    for precision in ("f32", "f64"):
        options = EmitOptions(precision, f"t{precision}_", static=False, sincos=True)
        parts.append("".join(f"#include {h}\n" for h in includes([Kernel("trig", TRIG)], options))
                     + emit_kernels([Kernel("trig", TRIG)], options))
    src = folder / "trig.c"
    src.write_text("\n".join(parts))
    flags = ("-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-Wfloat-equal",
             "-Wconversion", "-Wno-missing-prototypes", "-O2")
    return load_library(build_shared_library([src], folder / "trig.so", BuildOptions(flags=flags)))


def test_sincos_emission_calls_once_per_argument():
    """One sincos per distinct argument, for its sine and its cosine, two arguments a call
    where both are ready (here three arguments: one call for two, one for one); no libm in f32."""
    from codegen.emit import includes
    options = EmitOptions("f32", "t_", sincos=True)
    src = emit_kernels([Kernel("trig", TRIG)], options)
    body = src[src.index("void t_trig("):]
    assert body.count("t_sincos2_f32(") == 1 and body.count("t_sincos_f32(") == 1
    code = re.sub(r"/\*.*?\*/", "", src, flags=re.DOTALL)
    assert re.search(r"\b(sin|cos)f?\(", code) is None
    assert includes([Kernel("trig", TRIG)], options) == ("<stdint.h>",)
    assert includes([Kernel("trig", TRIG)], EmitOptions("f64", sincos=True)) == (
        "<math.h>", "<stdint.h>")
    assert includes([Kernel("trig", TRIG)], EmitOptions("f32")) == ("<math.h>",)


def test_sincos_rounding_model_is_absolute():
    """With the emitted sincos, sin x carries its proven absolute bound (not one ulp of the
    value): at x = 0 the bound of sin x is that bound, where libm's model gives 0."""
    from codegen.rounding import emitted_model, error_bound
    from codegen.sincos import error_bound as sincos_bound
    z = ca.SX.sym("z")
    fn = ca.Function("s", [z], [ca.sin(z)])
    u = 2.0 ** -24
    points = np.array([0.0, 0.5, 1e4])
    model = emitted_model(EmitOptions("f32", sincos=True))
    got = error_bound(fn, [points], u, model)[0].ravel()
    np.testing.assert_allclose(got[:2], sincos_bound().fast, rtol=1e-12)
    np.testing.assert_allclose(got[2], sincos_bound().large, rtol=1e-12)
    libm = error_bound(fn, [points], u)[0].ravel()
    assert libm[0] == 0 and libm[1] == pytest.approx(2 * u * np.sin(0.5))


@pytest.mark.parametrize("precision,real", [("f32", np.float32), ("f64", np.float64)])
def test_compiled_sincos_kernel_within_its_bound(trig_library, precision, real):
    """The kernel with the emitted sincos (both paths: |x| beyond 8192 too), against the
    long-double program, within the bound of the emitted model."""
    from codegen.interpret import evaluate
    from codegen.rounding import emitted_model, error_bound
    fn = CFunction(trig_library, f"t{precision}_trig", [Arg("x", "in", (3,), np.dtype(real).name),
                                                       Arg("y", "out", (3,), np.dtype(real).name)],
                   restype=None)
    rng = np.random.default_rng(4)
    X = np.r_[rng.uniform(-4, 4, (3000, 3)), rng.uniform(-2e4, 2e4, (300, 3))]
    X = X.astype(real).astype(float)
    got = np.array([fn(xv)[1]["y"] for xv in X], dtype=float)
    exact = np.asarray(evaluate(TRIG, [X], np.longdouble, as_emitted=True)[0], dtype=np.longdouble)
    u = float(np.finfo(real).eps / 2)
    bound = error_bound(TRIG, [X], u, emitted_model(EmitOptions(precision, sincos=True)))[0]
    assert np.all(np.abs(got - exact) <= bound)



def test_cosine_of_a_rounded_large_argument_needs_the_second_order_term(trig_library, monkeypatch):
    """cos(3 x) near -1 with |3 x| near 5e4: the float argument's rounding (about 1e-3 rad) moves
    the cosine by its square over 2 while its first derivative is near 0. The compiled kernel's
    error exceeds the first-order bound alone there, and is within it with the e**2 / 2 term."""
    from codegen import rounding
    from codegen.interpret import evaluate
    fn = CFunction(trig_library, "tf32_trig", [Arg("x", "in", (3,), "float32"),
                                               Arg("y", "out", (3,), "float32")], restype=None)
    X = np.array([[-19193.8203125, -16628.21679688, -14781.19335938],
                  [-11772.96191406, -10499.59277344, -17126.91601562],
                  [-12913.43945312, 10339.03710938, 16670.33789062]], dtype=np.float32).astype(float)
    got = np.array([fn(xv)[1]["y"] for xv in X], dtype=float)[:, 2]
    exact = np.asarray(evaluate(TRIG, [X], np.longdouble, as_emitted=True)[0], dtype=np.longdouble)[:, 2]
    u = float(np.finfo(np.float32).eps / 2)
    model = rounding.emitted_model(EmitOptions("f32", sincos=True))
    with_term = rounding.error_bound(TRIG, [X], u, model)[0][:, 2]
    monkeypatch.setattr(rounding, "_forward_trig_terms", lambda *args: {})
    first_order = rounding.error_bound(TRIG, [X], u, model)[0][:, 2]
    assert np.all(np.abs(got - exact) > first_order)
    assert np.all(np.abs(got - exact) <= with_term)


# --- linear folding (codegen/passes/fold.py) -----------------------------------------------------------

def _ops(fn, as_emitted=True):
    counts = count_operations(fn, as_emitted)
    return sum(counts.values())


def test_fold_cancels_and_combines_constants():
    y = ca.SX.sym("y", 2)
    product = y[0] * y[1]
    a, b = 1.5 + 7.0 * product, 0.5 - 7.0 * product
    fn = ca.Function("f", [y], [ca.cse(ca.vertcat((y[0] + 3.0) - 3.0, 2.0 * (5.0 * (y[1] + y[1])),
                                                  a, b, a + b))])
    from codegen.interpret import evaluate
    X = np.random.default_rng(0).uniform(-2, 2, (50, 2))
    folded = np.asarray(evaluate(fn, [X], np.longdouble, as_emitted=True)[0], dtype=float)
    np.testing.assert_allclose(folded, np.array([np.array(fn(x)).ravel() for x in X]),
                               rtol=1e-15, atol=1e-15)
    src = emit_function(fn, "f", EmitOptions())
    # y0 + 3 - 3 is y0; 2 (5 (y1 + y1)) is 20 y1; a + b is the constant 2: 1 mul each for
    # the product, 7 p, 20 y1, and one add/sub each for a and b
    assert _ops(fn) == 5 and _ops(fn, as_emitted=False) > _ops(fn)
    last = [line for line in src.splitlines() if "out0[4]" in line][0]
    slot = last.split("= ")[1].rstrip(";")
    assert f"{slot} = 2.0;" in src


def test_fold_groups_equal_coefficients():
    y = ca.SX.sym("y", 3)
    fn = ca.Function("g", [y], [0.25 * y[0] - 0.25 * y[1] + 0.25 * y[2] + 1.0])
    assert count_operations(fn) == {"add": 3, "mul": 1, "div": 0, "sqrt": 0, "sin/cos": 0,
                                    "other": 0}


_LEAVES = st.sampled_from(["x0", "x1", "x2", "c"])


@st.composite
def _expressions(draw, depth=0):
    y = ca.SX.sym("y", 3)
    return y, _fold_expression(draw, y, depth)


def _fold_expression(draw, y, depth):
    if depth > 4 or draw(st.integers(0, 3)) == 0:
        leaf = draw(_LEAVES)
        return ca.SX(draw(st.sampled_from([0.5, -2.0, 3.0, 0.1]))) if leaf == "c" else y[int(leaf[1])]
    op = draw(st.sampled_from(["+", "-", "*c", "/c", "*", "neg", "sin", "twice"]))
    a = _fold_expression(draw, y, depth + 1)
    if op == "neg":
        return -a
    if op == "sin":
        return ca.sin(a)
    if op == "twice":
        return a + a
    if op in ("*c", "/c"):
        c = draw(st.sampled_from([0.5, -2.0, 3.0, 0.1, 7.0]))
        return a * c if op == "*c" else a / c
    b = _fold_expression(draw, y, depth + 1)
    return {"+": a + b, "-": a - b, "*": a * b}[op]


@settings(max_examples=200, deadline=None)
@given(_expressions(), _expressions())
def test_fold_keeps_the_value_and_never_adds_operations(first, second):
    """For any expressions: the folded program computes the same values (long double, to
    rounding) with at most as many operations."""
    from codegen.interpret import evaluate
    y, e1 = first
    _, e2 = second
    e2 = ca.substitute(e2, _, y)
    fn = ca.Function("h", [y], [ca.vertcat(e1, e2, e1 + e2)])
    assert _ops(fn) <= _ops(fn, as_emitted=False)
    X = np.random.default_rng(5).uniform(-1.5, 1.5, (20, 3))
    raw = np.asarray(evaluate(fn, [X], np.longdouble), dtype=np.longdouble)
    folded = np.asarray(evaluate(fn, [X], np.longdouble, as_emitted=True), dtype=np.longdouble)
    scale = 1 + np.abs(raw).max()
    assert np.all(np.abs(raw - folded) <= 1e-12 * scale)


def test_fold_value_check_sees_a_broken_fold(monkeypatch):
    """The control for the test above: a fold that loses a negation changes the values."""
    from codegen.passes import fold
    from codegen.interpret import evaluate
    y = ca.SX.sym("y", 3)
    fn = ca.Function("h", [y], [ca.cse(3.0 * (y[0] - 2.0 * y[1]) + 0.5 * (y[2] - y[0]))])
    X = np.random.default_rng(5).uniform(-1.5, 1.5, (20, 3))
    raw = np.asarray(evaluate(fn, [X], np.longdouble)[0], dtype=float)
    add = fold._add
    monkeypatch.setattr(fold, "_add", lambda a, b, sign=1: add(a, b, 1))
    broken = np.asarray(evaluate(fn, [X], np.longdouble, as_emitted=True)[0], dtype=float)
    assert np.abs(raw - broken).max() > 0.1


# --- values numbered by their exact forms (codegen/passes/share.py) ------------------------------------

def _reordered():
    y = ca.SX.sym("y", 3)
    s1, s2 = (y[0] + y[1]) + y[2], (y[1] + y[2]) + y[0]
    p1, p2 = (2.0 * y[0]) * y[1], 2.0 * (y[1] * y[0])
    return y, ca.Function("r", [y], [ca.vertcat(s1 * ca.sin(s2), p1 * ca.cos(p2),
                                                y[0] - y[1], ca.sin(y[1] - y[0]))])


def test_equal_forms_written_in_another_order_are_computed_once():
    """(y0 + y1) + y2 and (y1 + y2) + y0 are one sum, (2 y0) y1 and 2 (y1 y0) one product:
    CasADi keeps both, the emitted program one (a difference and its negation stay two)."""
    _, fn = _reordered()
    raw, emitted = count_operations(fn, as_emitted=False), count_operations(fn)
    # CasADi writes 2 y0 and 2 (y1 y0) as additions (x + x): the sums and differences 6,
    # those 2; the products (2 y0) y1, y1 y0 and the two by the sine and the cosine
    assert (raw["add"], raw["mul"]) == (8, 4)
    assert (emitted["add"], emitted["mul"]) == (5, 3)
    from codegen.interpret import evaluate
    X = np.random.default_rng(1).uniform(-2, 2, (30, 3))
    shared = np.asarray(evaluate(fn, [X], np.longdouble, as_emitted=True)[0], dtype=float)
    # to rounding (the shared sum and product are the other order's, within a few ulps)
    np.testing.assert_allclose(shared, np.array([np.array(fn(x)).ravel() for x in X]),
                               rtol=1e-13, atol=1e-13)


def test_share_value_check_sees_a_broken_key(monkeypatch):
    """The control: keys that forget a difference's sign share y0 - y1 with y1 - y0."""
    from codegen.passes import share
    from codegen.interpret import evaluate
    _, fn = _reordered()
    X = np.random.default_rng(1).uniform(-2, 2, (30, 3))
    raw = np.asarray(evaluate(fn, [X], np.longdouble)[0], dtype=float)
    add = share._add
    monkeypatch.setattr(share, "_add", lambda a, b, sign=1: _sign_forgetting(add, a, b, sign))
    broken = np.asarray(evaluate(fn, [X], np.longdouble, as_emitted=True)[0], dtype=float)
    assert np.abs(raw - broken).max() > 0.1


def _sign_forgetting(add, a, b, sign):
    """A broken linear form: a difference formed as the difference of its sorted atoms."""
    if sign < 0 and a[1] and b[1] and a[1][0][0] > b[1][0][0]:
        a, b = b, a
    return add(a, b, sign)


# --- sums over a sum and a difference (codegen/passes/pairs.py) -----------------------------------------

def _pair_sums(count):
    z = ca.SX.sym("z", 2 + 2 * count)
    x, y = z[0], z[1]
    outs = [x * (z[2 + 2 * i] + z[3 + 2 * i]) + (-1) ** i * y * (z[2 + 2 * i] - z[3 + 2 * i])
            for i in range(count)]
    return ca.Function("pairs", [z], [ca.vertcat(*outs)])


def test_sums_over_the_same_pair_share_x_plus_y_and_x_minus_y():
    """x (a + b) - y (a - b) and x (c + d) + y (c - d): 10 operations as written, 8 as
    a (x - y) + b (x + y) and c (x + y) + d (x - y); one such sum alone stays as it is."""
    from codegen.interpret import evaluate
    assert _ops(_pair_sums(1)) == 5
    fn = _pair_sums(2)
    assert _ops(fn, as_emitted=False) == 10 and _ops(fn) == 8
    X = np.random.default_rng(2).uniform(-2, 2, (30, 6))
    emitted = np.asarray(evaluate(fn, [X], np.longdouble, as_emitted=True)[0], dtype=float)
    np.testing.assert_allclose(emitted, np.array([np.array(fn(x)).ravel() for x in X]),
                               rtol=1e-13, atol=1e-13)


def test_pairs_value_check_sees_wrong_signs(monkeypatch):
    """The control: taking x + s y as x + y whatever the sign s changes the values."""
    from codegen.passes import pairs
    from codegen.interpret import evaluate
    fn = _pair_sums(2)
    X = np.random.default_rng(2).uniform(-2, 2, (30, 6))
    raw = np.asarray(evaluate(fn, [X], np.longdouble)[0], dtype=float)
    monkeypatch.setattr(pairs, "_sums", lambda pair, x, s: ((0, 1), (1, 1)))
    broken = np.asarray(evaluate(fn, [X], np.longdouble, as_emitted=True)[0], dtype=float)
    assert np.abs(raw - broken).max() > 0.1


# --- scheduling (codegen/passes/schedule.py) -----------------------------------------------------------

def _run_nodes(nodes, x):
    """Values of the outputs of an SSA program of inputs, +, * (Python floats)."""
    value, out = [], {}
    for node in nodes:
        if node.op == ca.OP_INPUT:
            value.append(x[node.args[1]])
        elif node.op == ca.OP_OUTPUT:
            out[node.args[2]] = value[node.args[0]]
            value.append(None)
        else:
            a, b = (value[k] for k in node.args)
            value.append(a + b if node.op == ca.OP_ADD else a * b)
    return [out[k] for k in sorted(out)]


def _peak_live(nodes):
    """Most values computed and still to be read at once."""
    from codegen.passes.fold import operands
    last = {a: k for k, node in enumerate(nodes) for a in operands(node)}
    live, peak = set(), 0
    for k, node in enumerate(nodes):
        live -= {a for a in operands(node) if last[a] == k}
        if k in last:
            live.add(k)
        peak = max(peak, len(live))
    return peak


def test_depth_first_keeps_the_operations_and_lowers_the_live_values():
    """Eight products computed first, then summed pairwise: the depth-first order sums as it
    goes (at most 5 values live instead of 9, inputs included), with the same operations on
    the same operands, so the outputs are equal bit for bit."""
    from codegen.passes.fold import Node
    from codegen.passes.schedule import depth_first
    nodes = [Node(ca.OP_INPUT, (0, i)) for i in range(9)]
    layer = []
    for i in range(8):
        nodes.append(Node(ca.OP_MUL, (i, i + 1)))
        layer.append(len(nodes) - 1)
    while len(layer) > 1:
        nxt = []
        for a, b in zip(layer[::2], layer[1::2]):
            nodes.append(Node(ca.OP_ADD, (a, b)))
            nxt.append(len(nodes) - 1)
        layer = nxt
    nodes.append(Node(ca.OP_OUTPUT, (layer[0], 0, 0)))
    nodes.append(Node(ca.OP_OUTPUT, (8, 0, 1)))
    ordered = depth_first(nodes)
    assert sorted(n.op for n in ordered) == sorted(n.op for n in nodes)
    x = list(np.random.default_rng(3).uniform(-1, 1, 9))
    assert _run_nodes(ordered, x) == _run_nodes(nodes, x)
    assert _peak_live(nodes) == 9 and _peak_live(ordered) <= 5


def _late_partner():
    z = ca.SX.sym("z", 4)
    chain = z[3]
    for _ in range(6):
        chain = chain * z[2] + 0.5
    return ca.Function("late", [z], [ca.vertcat(ca.sin(z[0]) * z[1] + z[2] * z[3],
                                                ca.cos(chain) + ca.sin(z[0]))])


def test_depth_first_keeps_the_trigonometric_pairing(monkeypatch):
    """Two arguments, the second one's computed late: one paired call after the schedule;
    a schedule that ignores the pairing (no partner dependencies) gives two calls."""
    from codegen.passes import schedule
    from codegen.emit import _trig_calls, program
    calls, _ = _trig_calls(program(_late_partner()))
    assert list(calls.values()) == [(0, 1)]
    monkeypatch.setattr(schedule, "_trig_partners", lambda nodes: {})
    calls, _ = _trig_calls(program(_late_partner()))
    assert list(calls.values()) == [(0,), (1,)]
