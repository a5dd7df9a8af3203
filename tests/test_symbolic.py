"""Symbolic layer: model, derived decoupling terms, and the checks that prove them.

Each check passes on the paper's model and fails on a perturbed one, so none is vacuous.
"""
import dataclasses

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mkrobot.derivation import checks
from mkrobot.derivation.checks import CheckOptions, run_checks
from mkrobot.derivation.decoupling import DecouplingTerms, derive
from mkrobot.model import MKModel

FAST = CheckOptions(samples=300, energy_runs=2)
CHECK_NAMES = ["lie_derivative_identity", "closed_form_decoupling", "det_D_equals_eta123",
               "energy_balance"]


@dataclasses.dataclass(frozen=True)
class FlippedCoriolisSign(MKModel):
    """The eta3^2 term of N1 with the wrong sign."""

    def coriolis(self, alpha, eta):
        p = self.params
        fix = 2 * p.mc * p.d**2 * p.l * ca.sin(alpha) / p.R**2 * eta[2] ** 2
        return super().coriolis(alpha, eta) + ca.vertcat(fix, 0, 0)


@dataclasses.dataclass(frozen=True)
class ChangedInertiaCoefficient(MKModel):
    """M33's 2 mc l / R cos(alpha) printed as mc l / R cos(alpha)."""

    def inertia(self, alpha):
        p = self.params
        wrong = -p.mc * p.l / p.R * ca.cos(alpha) * p.d**2
        return super().inertia(alpha) + ca.diagcat(0, 0, wrong)


@dataclasses.dataclass(frozen=True)
class WrongHeading(MKModel):
    """theta = R / d (phi2 - phi1): twice the true heading."""

    def heading(self, s):
        return 2 * super().heading(s)


def with_wrong_h(model: MKModel, terms: DecouplingTerms, delta: float = 0.3) -> DecouplingTerms:
    """Terms whose D uses h + delta in eq. 5."""
    s = ca.SX.sym("s", 8)
    th = model.heading(s)
    D = terms.decoupling_matrix(s) + delta * ca.vertcat(ca.horzcat(0, -ca.cos(th)),
                                                        ca.horzcat(0, -ca.sin(th)))
    return dataclasses.replace(terms, decoupling_matrix=ca.Function("D", [s], [D]))


def outcome(model, terms=None):
    return {r.name: r.passed for r in run_checks(model, terms, options=FAST)}


def test_all_checks_pass_on_paper_model(model, terms):
    results = run_checks(model, terms, options=FAST)
    assert [r.name for r in results] == CHECK_NAMES
    for r in results:
        assert r.passed, r
        assert 0 <= r.max_error <= r.tolerance


@pytest.mark.parametrize("perturbed,must_fail", [
    (FlippedCoriolisSign(), {"energy_balance", "closed_form_decoupling"}),
    (ChangedInertiaCoefficient(), {"energy_balance", "closed_form_decoupling"}),
    (WrongHeading(), {"det_D_equals_eta123", "closed_form_decoupling"}),
])
@pytest.mark.slow
def test_checks_fail_on_perturbed_model(perturbed, must_fail):
    result = outcome(perturbed)
    assert {name for name, ok in result.items() if not ok} >= must_fail


def test_wrong_h_fails_lie_and_closed_form(model, terms):
    result = outcome(model, with_wrong_h(model, terms))
    assert not result["lie_derivative_identity"]
    assert not result["closed_form_decoupling"]
    assert result["det_D_equals_eta123"]  # h does not enter det D: the check is specific


def test_inertia_positive_definite_and_symmetric(model):
    alpha = ca.SX.sym("a")
    M = ca.Function("M", [alpha], [model.inertia(alpha)])
    for a in np.linspace(-np.pi, np.pi, 73):
        m = np.array(M(a))
        np.testing.assert_array_equal(m, m.T)
        assert np.linalg.eigvalsh(m).min() > 0


def test_dynamics_solve_the_equation_of_motion(model):
    """M etadot + N = B u at random states, from the dynamics output."""
    rng = np.random.default_rng(5)
    s, u = ca.SX.sym("s", 8), ca.SX.sym("u", 2)
    f = ca.Function("f", [s, u], [model.dynamics(s, u), model.inertia(s[4]),
                                  model.coriolis(s[4], s[5:8])])
    B = np.array(model.input_matrix())
    for _ in range(20):
        sv, uv = rng.normal(size=8), rng.normal(size=2)
        rate, M, N = (np.array(x) for x in f(sv, uv))
        np.testing.assert_allclose(M @ rate[5:8] + N, B @ uv.reshape(2, 1), atol=1e-12)


finite = st.floats(min_value=-50, max_value=50, allow_nan=False, allow_infinity=False)
speed = st.floats(min_value=-5, max_value=5, allow_nan=False, allow_infinity=False)


@settings(max_examples=150, deadline=None)
@given(pos=st.lists(finite, min_size=4, max_size=4),
       alpha=st.floats(min_value=-20, max_value=20, allow_nan=False),
       eta=st.lists(speed, min_size=3, max_size=3))
def test_det_d_equals_eta123_for_all_states(terms, pos, alpha, eta):
    s = np.array(pos + [alpha] + eta)
    D = np.array(terms.decoupling_matrix(s))
    assert np.linalg.det(D) == pytest.approx(sum(eta), rel=1e-9, abs=1e-9)


@pytest.fixture(scope="module")
def brute(model):
    return checks.brute_force_lie_derivatives(model)


@settings(max_examples=150, deadline=None)
@given(pos=st.lists(finite, min_size=4, max_size=4),
       alpha=st.floats(min_value=-20, max_value=20, allow_nan=False),
       eta=st.lists(speed, min_size=3, max_size=3), q=finite,
       v=st.lists(finite, min_size=2, max_size=2))
def test_lie_identity_for_all_states(terms, brute, pos, alpha, eta, q, v):
    s = np.array(pos + [alpha] + eta)
    second_v, third = (np.array(x).ravel() for x in brute(s, q, v))
    predicted = np.array(terms.drift(s, q)).ravel() + np.array(terms.decoupling_matrix(s)) @ v
    np.testing.assert_allclose(second_v, 0, atol=1e-9)
    scale = 1 + np.abs(predicted).max()
    np.testing.assert_allclose(third, predicted, rtol=0, atol=1e-10 * scale)
