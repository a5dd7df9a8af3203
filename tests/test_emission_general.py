"""The general emission path (mkrobot/emission/general.py): kernels of any model from the plain
derivation and codegen's passes, against the plain derivation in long double, compiled; the
input map through its denominator; a broken-symmetry model through generate, build, simulate."""
from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

from codegen.build import BuildOptions, build_shared_library
from codegen.emit import emit_function
from codegen.interpret import evaluate
from codegen.load import Arg, CFunction, load_library
from codegen.options import EmitOptions
from codegen.passes.structure import analyze
from mkrobot.control import laws as control
from mkrobot.derivation.decoupling import P_ROW, Q_ROW, derive_expressions
from mkrobot.emission.exports import KERNEL_NAMES, exported_kernels, reference_functions
from mkrobot.emission.general import general_terms
from mkrobot.emission.singularity import denominator_function, singular_angles
from mkrobot.model import MKModel
from mkrobot.model.lateral import LateralOffsetModel

GAINS = np.array([7.0, 20, 20, 7, 20, 20])


MODELS = {"paper": MKModel(), "lateral_offset": LateralOffsetModel()}


def sample_arguments(kernel: str, n: int, seed: int, min_speed: float = 0.05):
    """Seeded random arguments of ``kernel`` at ``n`` states with ``|eta123| >= min_speed``:
    positions in [-5, 5], alpha in [-pi, pi], eta in [-1.5, 1.5], q in [-5, 5], ref in
    [-1, 1], gains 0.5-1.5 times the paper's, eps in [1e-3, 0.1], u in [-1, 1]."""
    rng = np.random.default_rng(seed)
    s = np.empty((0, 8))
    while len(s) < n:
        batch = np.c_[rng.uniform(-5, 5, (n, 4)), rng.uniform(-np.pi, np.pi, n),
                      rng.uniform(-1.5, 1.5, (n, 3))]
        s = np.r_[s, batch[np.abs(batch[:, 5:8].sum(axis=1)) >= min_speed]]
    s = s[:n]
    q = rng.uniform(-5, 5, n)
    ref = rng.uniform(-1, 1, (n, control.REF_SIZE))
    gains = GAINS * rng.uniform(0.5, 1.5, (n, control.GAINS_SIZE))
    eps = rng.uniform(1e-3, 0.1, (n, 2))
    u = rng.uniform(-1, 1, (n, 2))
    return {"decoupling": [s, q], "control_original": [s, q, ref, gains],
            "control_robust": [s, q, ref, gains, eps], "dynamics": [s, u]}[kernel]


# ------------------------------------------------------------------ the broken-symmetry model


def test_lateral_offset_model_is_spd_energy_consistent_and_asymmetric():
    model = LateralOffsetModel()
    alpha = ca.SX.sym("alpha")
    eta = ca.SX.sym("eta", 3)
    M = model.inertia(alpha)
    inertia = ca.Function("M", [alpha], [M])
    grid = np.linspace(-np.pi, np.pi, 361)
    for a in grid:
        m = np.array(inertia(a))
        assert np.allclose(m, m.T, rtol=0, atol=1e-15)
        assert np.linalg.eigvalsh(m).min() > 0
    m0 = np.array(inertia(0.4))
    assert abs(m0[0, 0] - m0[1, 1]) > 1e-3 and abs(m0[0, 2] - m0[1, 2]) > 1e-3
    # energy consistency of the velocity terms (friction off): eta^T N_v = 1/2 eta^T Mdot eta
    frictionless = LateralOffsetModel(params=dataclasses.replace(model.params, k1=0.0, k2=0.0))
    n_v = frictionless.coriolis(alpha, eta) - frictionless.coriolis(alpha, ca.DM.zeros(3))
    m_dot = ca.jacobian(ca.vec(M), alpha).reshape((3, 3)) * eta[2] / model.params.R
    gap = ca.Function("gap", [alpha, eta], [ca.dot(eta, n_v) - 0.5 * ca.dot(eta, ca.mtimes(
        m_dot, eta))])
    rng = np.random.default_rng(2)
    for _ in range(200):
        assert abs(float(gap(rng.uniform(-np.pi, np.pi), rng.uniform(-2, 2, 3)))) < 1e-13


def test_lateral_offset_model_passes_the_model_checks():
    """The checks of ``mkrobot check`` that hold for any model (the closed forms are the
    paper's own and do not)."""
    from mkrobot.derivation.checks import (CheckOptions, det_d_equals_eta123, energy_balance,
                                           lie_derivative_identity)
    from mkrobot.derivation.decoupling import derive
    model = LateralOffsetModel()
    terms = derive(model)
    options = CheckOptions(samples=200, energy_runs=2)
    for check in (lie_derivative_identity, det_d_equals_eta123, energy_balance):
        result = check(model, terms, options=options)
        assert result.passed, result


def test_structure_of_the_two_models():
    alpha = ca.SX.sym("alpha")
    paper = analyze(MODELS["paper"].inertia(alpha), [alpha])
    assert paper.symmetric and paper.permutations == ((1, 0, 2),)
    assert sorted(map(len, paper.blocks)) == [1, 2]
    lateral = analyze(MODELS["lateral_offset"].inertia(alpha), [alpha])
    assert lateral.symmetric and lateral.permutations == ()
    assert lateral.relation((0, 0), (1, 1)) == "different"
    assert lateral.blocks == ((0, 1, 2),)
    # M11 - M22 = 4 e and M11 + 2 M12 + M22 are constants: the pair basis (e1 + e2, e1 - e2, e3)
    assert lateral.basis.tolist() == [[1, 1, 0], [1, -1, 0], [0, 0, 1]]


# ------------------------------------------------------------------ kernels against the reference


@pytest.fixture(scope="module", params=sorted(MODELS))
def built(request, tmp_path_factory):
    """(model, general kernels, compiled f64/f32 library) of each model."""
    model = MODELS[request.param]
    kernels = {k.name: k.function for k in exported_kernels(model)}
    folder = tmp_path_factory.mktemp(f"general_{request.param}")
    parts = ["#include <math.h>\n"]
    for precision in ("f64", "f32"):
        for name, fn in kernels.items():
            parts.append(emit_function(fn, f"{name}_{precision}",
                                       EmitOptions(precision, "g_", static=False)))
    src = folder / "general.c"
    src.write_text("\n".join(parts))
    flags = ("-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-O2")
    library = load_library(build_shared_library([src], folder / "general.so",
                                                BuildOptions(flags=flags)))
    return model, kernels, library


def _compiled(library, fn: ca.Function, name: str, precision: str):
    dtype = "float64" if precision == "f64" else "float32"
    args = [Arg(fn.name_in(i), "in", (fn.nnz_in(i),), dtype) for i in range(fn.n_in())]
    args += [Arg(fn.name_out(i), "out", (fn.nnz_out(i),), dtype) for i in range(fn.n_out())]
    return CFunction(library, f"g_{name}_{precision}", args, restype=None)


@pytest.mark.parametrize("name", KERNEL_NAMES)
def test_compiled_general_kernels_match_the_long_double_reference(built, name):
    """f64: within 1e-12 (relative, and of the output's scale) of the plain derivation in long
    double. f32: within 1e-3 of each output's scale, or within 4 times the error of the plain
    derivation itself evaluated in float where the model's conditioning allows no better (the
    off-centre model's input map is larger near its singular swing angles)."""
    model, kernels, library = built
    reference = reference_functions(model)[name]
    args = sample_arguments(name, 1000, seed=11)
    want = [np.asarray(w, float) for w in evaluate(reference, args, np.longdouble)]
    plain_f32 = [np.asarray(w, float) for w in evaluate(reference, args, np.float32)]
    fn = kernels[name]
    for precision in ("f64", "f32"):
        c_fn = _compiled(library, fn, name, precision)
        got = [[] for _ in range(fn.n_out())]
        for row in zip(*args):
            _, out = c_fn(*[np.atleast_1d(a) for a in row])
            for k in range(fn.n_out()):
                got[k].append(out[fn.name_out(k)])
        for k in range(reference.n_out()):   # the kernels' extra output: tested below
            g, w = np.array(got[k]).reshape(want[k].shape), want[k]
            scale = np.abs(w).max()
            if precision == "f64":
                np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-12 * scale,
                                           err_msg=f"{name} {fn.name_out(k)}")
            else:
                bound = max(1e-3 * scale, 4 * np.abs(plain_f32[k] - w).max())
                assert np.abs(g - w).max() <= bound, (name, fn.name_out(k))


def test_general_kernels_are_deterministic():
    a = [emit_function(k.function, k.name, EmitOptions()) for k in exported_kernels(MKModel())]
    b = [emit_function(k.function, k.name, EmitOptions()) for k in exported_kernels(MKModel())]
    assert a == b


def test_the_comparison_separates_different_models():
    """The reference comparison is not vacuous: the off-centre model's kernels differ from the
    paper's reference far beyond the f64 tolerance."""
    lateral = {k.name: k.function for k in exported_kernels(MODELS["lateral_offset"])}
    reference = reference_functions(MODELS["paper"])
    for name in KERNEL_NAMES:
        args = sample_arguments(name, 200, seed=3)
        got = evaluate(lateral[name], args, np.float64)
        want = evaluate(reference[name], args, np.longdouble)
        gap = max(float(np.abs(np.asarray(g, float) - np.asarray(w, float)).max()
                        / np.abs(np.asarray(w, float)).max()) for g, w in zip(got, want))
        assert gap > 1e-6, name


# ------------------------------------------------------------------ the input map


def _jacobi_denominator(model, alpha: float) -> float:
    """``det(M) det(T M^-1 B)``, computed numerically (numpy) from the model's matrices: by
    Jacobi's identity on the minors of ``M^-1`` it equals ``w_B^T M w_T``."""
    a = ca.SX.sym("a")
    M = np.array(ca.Function("M", [a], [model.inertia(a)])(alpha))
    B = np.array(model.input_matrix())
    T = np.array([P_ROW, np.array(Q_ROW) / model.half_track])
    return float(np.linalg.det(M) * np.linalg.det(T @ np.linalg.solve(M, B)))


@pytest.mark.parametrize("label", sorted(MODELS))
def test_input_map_denominator_is_det_m_det_t_minv_b(label):
    """The kernels' den against det(M) det(T M^-1 B) at 50 swing angles, and G's columns that
    do not divide by it (the paper's v2 column) against the plain input map."""
    model = MODELS[label]
    den = denominator_function(model)
    for alpha in np.linspace(-3.1, 3.1, 50):
        want = _jacobi_denominator(model, alpha)
        assert float(den(alpha)) == pytest.approx(want, rel=1e-12, abs=1e-14)
    terms = general_terms(model)
    assert terms.singular == {"paper": (True, False), "lateral_offset": (True, True)}[label]
    s, q, _ = terms.symbols
    expr = derive_expressions(model)
    G = ca.Function("G", [expr.s], [expr.input_map])
    mine = ca.Function("G", [s, q], [terms.torque_q, terms.torque_gain_v2])
    rng = np.random.default_rng(4)
    for _ in range(50):
        state = np.r_[rng.uniform(-1, 1, 4), rng.uniform(-3, 3), rng.uniform(-1, 1, 3)]
        g = np.array(G(state))
        q_part, v2_gain = (np.array(x).ravel() for x in mine(state, 0.7))
        np.testing.assert_allclose(q_part, 0.7 * g[:, 0], rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(v2_gain, g[:, 1], rtol=1e-12, atol=1e-14)


def test_a_column_is_regular_only_with_the_symmetry_that_makes_it_so():
    """The paper's v2 column is proven free of den; breaking M13 = M23 by 1e-9 of the entry
    (a perturbation far below anything the numbers could show) makes it divide by den, and
    an N without symmetry (M untouched) does not."""

    @dataclasses.dataclass(frozen=True)
    class Tilted(MKModel):
        def inertia(self, alpha):
            M = super().inertia(alpha)
            dM = ca.SX.zeros(3, 3)
            dM[0, 2] = dM[2, 0] = 1e-9 * M[0, 2]
            return M + dM

    @dataclasses.dataclass(frozen=True)
    class Dragged(MKModel):
        def coriolis(self, alpha, eta):
            return super().coriolis(alpha, eta) + ca.vertcat(0.3 * eta[2], 0, 0)

    assert general_terms(Tilted()).singular == (True, True)
    assert general_terms(Dragged()).singular == (True, False)


def test_an_entry_proportional_to_den_is_written_as_its_ratio_times_den():
    """In the lateral model's pair basis the (e1 - e2) entry of Omega's v2 column is proven
    to be a constant times den (so it is written that way: its ratio to den is exact where
    den is near 0); the other entries are not, and a form off by one coefficient is not
    proportional."""
    from fractions import Fraction

    from codegen.passes.structure import BlockSolve, analyze
    from mkrobot.emission.general import _constant_matrix, _input_map_forms, _proportional
    from mkrobot.derivation.decoupling import P_ROW, Q_ROW
    model = MODELS["lateral_offset"]
    alpha = ca.SX.sym("alpha")
    structure = analyze(model.inertia(alpha), [alpha])
    K = BlockSolve.build(model.inertia(alpha), structure, [alpha]).adapted_matrix()
    symbols, named = ca.SX(3, 3), {}
    for i in range(3):
        for j in range(3):
            pair = (min(i, j), max(i, j))
            named.setdefault(pair, ca.SX.sym(f"k{pair[0]}{pair[1]}"))
            symbols[i, j] = K[i, j] if K[i, j].is_constant() else named[pair]
    T = ca.vertcat(ca.DM(P_ROW).T, ca.DM(Q_ROW).T / model.half_track)
    forms, _ = _input_map_forms(symbols, structure.basis,
                                _constant_matrix(model.input_matrix(), "B"),
                                _constant_matrix(T, "T"))
    assert forms.constant == (None, None)
    ratios = forms.ratios[1]
    assert [r is not None for r in ratios] == [False, True, False]
    numerator = forms.numerators[1][1]
    assert numerator == {k: ratios[1] * c for k, c in forms.denominator.items()}
    key = next(iter(numerator))
    off = dict(numerator)
    off[key] = numerator[key] * (1 + Fraction(1, 10**9))
    assert _proportional(off, forms.denominator) is None


def test_the_paper_input_map_is_the_printed_one_in_general_form():
    """den = (2 beta^2 / d) (M33 - M13) for the paper's model (w_B = beta^2 e3, w_T = (-1, -1,
    2)/d), its constant column Omega[:, 1] = d/2 (-1, 1, 0), and q = 0 gives an exactly zero
    q part."""
    model = MKModel()
    terms = general_terms(model)
    s, q, u = terms.symbols
    a = ca.SX.sym("a")
    M = ca.Function("M", [a], [model.inertia(a)])
    beta, d = float(model.input_matrix()[0, 0]), model.half_track
    den = denominator_function(model)
    for alpha in np.linspace(-3, 3, 13):
        m = np.array(M(alpha))
        assert float(den(alpha)) == pytest.approx(2 * beta**2 / d * (m[2, 2] - m[0, 2]),
                                                  rel=1e-13, abs=1e-15)
    # eta' = M^-1 (B u - N): the v2 torque moves eta by d/2 (-1, 1, 0) per unit v2 exactly
    rate = ca.Function("r", [s, q], [ca.substitute(terms.state_rate, u, terms.torque_gain_v2)
                                     - ca.substitute(terms.state_rate, u, ca.DM.zeros(2))])
    state = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8])
    np.testing.assert_allclose(np.array(rate(state, 0)).ravel()[5:8], [-d / 2, d / 2, 0],
                               rtol=1e-13, atol=1e-16)
    # q = 0: the q part is the constant 0 (no 0/den left to be NaN where den rounds to 0),
    # while q != 0 divides by den
    assert ca.simplify(ca.substitute(terms.torque_q, q, ca.SX(0))).is_zero()
    assert ca.depends_on(ca.substitute(terms.torque_q, q, ca.SX(0.3)), s[4])


# ------------------------------------------------------------------ generate, build, simulate


@pytest.mark.slow
def test_broken_symmetry_model_through_generate_build_simulate():
    """A broken-symmetry variant of the printed model family (the derived rigid robots have
    unstable zero dynamics under this controller and diverge within a second: docs/mechanics.md)
    through the whole pipeline: its C generated (into the cache), built with the loop, run on
    its own plant. The C loop agrees with the CasADi loop on the plain derivation to 1e-12 m
    over 5 s, differs from the paper's model's run, and tracks the wide ellipse for 25 s with
    both laws."""
    from mkrobot.runtime.compiled import generated_for
    from mkrobot.simulation.simulate import SimulationOptions, simulate

    model = LateralOffsetModel()
    folder = generated_for(model)
    assert "offset_mass = 0.5" in (folder / "mk_controller.h").read_text()
    options = SimulationOptions(trajectory="wide_ellipse", law="robust", t_end=5.0)
    c_run = simulate(options, model=model)
    python_run = simulate(dataclasses.replace(options, backend="casadi"), model=model)
    paper_run = simulate(options, model=MKModel())
    assert c_run.completed and python_run.completed
    assert np.abs(c_run.states - python_run.states).max() < 1e-12
    assert np.abs(c_run.states - paper_run.states).max() > 1e-3
    for law in ("robust", "original"):
        run = simulate(SimulationOptions(trajectory="wide_ellipse", law=law), model=model)
        assert run.completed and run.outcome.final_error < 0.01, (law, run.outcome)
