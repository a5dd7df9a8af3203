"""Mechanics layer: equations of motion derived from a physical description.

Textbook cases against independently written equations; the paper's description against the
paper's print; the checks on derived models, each shown to fail on a broken derivation; the
description files and the ``derive`` command.
"""
import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mkrobot.derivation import hand_derived
from mkrobot.derivation.checks import CheckOptions, energy_balance, run_checks
from mkrobot.model import MKModel, RobotModel
from mkrobot.model.mechanics import (DerivedModel, DescriptionError, RobotDescription, Wheels,
                                     load_robot)
from mkrobot.model.mechanics import bodies, derived, lagrange, placement, polynomial, printing
from mkrobot.model.mechanics.checks import (MechanicsCheckOptions, derived_model_checks,
                                            energy_consistency, expanded_form,
                                            inertia_positive_definite, rolling_constraint)
from mkrobot.model.mechanics.compare import AGREEMENT, compare_models
from mkrobot.model.mechanics.examples import paper_printed_robot, paper_robot
from mkrobot.model.mechanics.lagrange import ConstrainedSystem, PlacedBody, lagrange_dalembert
from mkrobot.model.mechanics.placement import rot_y, rot_z
from mkrobot.params import ORIGINAL, RobotParams

ROOT = Path(__file__).resolve().parent.parent
ROBOTS = ROOT / "examples" / "robots"
FAST = MechanicsCheckOptions(samples=200, alpha_grid=181)
P = RobotParams()


def _fn(*exprs_and_args):
    *outs, args = exprs_and_args
    return ca.Function("f", list(args), list(outs))


# --- textbook cases, written independently of the engine ------------------------------------

@pytest.mark.parametrize("shape,axial,diametral", [
    ("ring", 1.0, 0.5), ("disc", 0.5, 0.25)])
def test_rolling_disc_on_flat_ground_is_the_textbook_one(shape, axial, diametral):
    """A vertical disc rolling and turning: M = diag(m R^2 + I_axis, I_diameter), N = 0."""
    m, R = 1.7, 0.3
    q = ca.vertcat(*(ca.SX.sym(n) for n in ("x", "y", "theta", "psi")))
    eta = ca.SX.sym("eta", 2)                       # (psi', theta')
    x, y, theta, psi = (q[i] for i in range(4))
    entries = bodies.inertia_entries(shape, m, {"radius": R}, "y")
    tensor = ca.diag(ca.vertcat(*entries[:3]))
    disc = PlacedBody(m, tensor, ca.vertcat(x, y, R), ca.mtimes(rot_z(theta), rot_y(psi)))
    qdot = ca.vertcat(R * eta[0] * ca.cos(theta), R * eta[0] * ca.sin(theta), eta[1], eta[0])
    system = ConstrainedSystem(q, eta, ca.jacobian(qdot, eta), (disc,), 9.81,
                               ca.SX.zeros(4, 4), ca.vertcat(0, 0, 0, 1))
    eqs = lagrange_dalembert(system)
    f = _fn(eqs.inertia, eqs.velocity + eqs.gravity, eqs.input_matrix, [q, eta])
    rng = np.random.default_rng(1)
    expected = np.diag([m * R**2 + axial * m * R**2, diametral * m * R**2])
    for _ in range(20):
        M, N, B = (np.array(v) for v in f(rng.uniform(-3, 3, 4), rng.uniform(-2, 2, 2)))
        np.testing.assert_allclose(M, expected, rtol=1e-14, atol=1e-16)
        np.testing.assert_allclose(N, 0, atol=1e-13)
        np.testing.assert_array_equal(B.ravel(), [1, 0])


@pytest.mark.parametrize("shape,fraction", [("ring", 1 / 2), ("disc", 2 / 3)])
def test_disc_rolling_down_an_incline_accelerates_as_the_textbook_says(shape, fraction):
    """Along the slope, a = g sin(beta) / (1 + I / (m R^2)): 1/2 g sin(beta) for a ring,
    2/3 g sin(beta) for a uniform disc."""
    m, R, g, beta = 2.3, 0.2, 9.81, 0.4
    q = ca.vertcat(ca.SX.sym("s"), ca.SX.sym("psi"))
    eta = ca.SX.sym("eta", 1)
    down, normal = ca.vertcat(math.cos(beta), 0, -math.sin(beta)), ca.vertcat(
        math.sin(beta), 0, math.cos(beta))
    entries = bodies.inertia_entries(shape, m, {"radius": R}, "y")
    disc = PlacedBody(m, ca.diag(ca.vertcat(*entries[:3])), q[0] * down + R * normal,
                      rot_y(q[1]))
    system = ConstrainedSystem(q, eta, ca.vertcat(R, 1), (disc,), g, ca.SX.zeros(2, 2),
                               ca.SX.zeros(2, 1))
    eqs = lagrange_dalembert(system)
    f = _fn(-eqs.gravity / eqs.inertia * R, [q, eta])     # s'' = R psi''
    assert float(f([0.7, 1.1], [0.3])) == pytest.approx(fraction * g * math.sin(beta),
                                                        rel=1e-14)


def test_cart_pendulum_is_the_textbook_one():
    """Cart (box) on a rail with a pendulum whose CoM hangs l below the pivot, swinging about
    y: M = [[mc + m, -m l cos], [-m l cos, m l^2 + I]], N = (m l sin a', m g l sin)."""
    mc, m, l, I, g = 3.0, 1.2, 0.4, 0.05, 9.81
    q = ca.vertcat(ca.SX.sym("x"), ca.SX.sym("a"))
    eta = ca.SX.sym("eta", 2)
    cart = PlacedBody(mc, ca.diag(ca.vertcat(0.1, 0.2, 0.3)), ca.vertcat(q[0], 0, 0),
                      ca.SX.eye(3))
    swing = rot_y(q[1])
    bob = PlacedBody(m, ca.diag(ca.vertcat(0.07, I, 0.09)),
                     ca.vertcat(q[0], 0, 0) + ca.mtimes(swing, ca.vertcat(0, 0, -l)), swing)
    system = ConstrainedSystem(q, eta, ca.SX.eye(2), (cart, bob), g, ca.SX.zeros(2, 2),
                               ca.vertcat(1, 0))
    eqs = lagrange_dalembert(system)
    f = _fn(eqs.inertia, eqs.velocity + eqs.gravity, [q, eta])
    rng = np.random.default_rng(2)
    for _ in range(20):
        x, a = rng.uniform(-3, 3, 2)
        e = rng.uniform(-2, 2, 2)
        M, N = (np.array(v) for v in f([x, a], e))
        c, s = math.cos(a), math.sin(a)
        np.testing.assert_allclose(M, [[mc + m, -m * l * c], [-m * l * c, m * l**2 + I]],
                                   rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(N.ravel(), [m * l * s * e[1] ** 2, m * g * l * s],
                                   rtol=1e-13, atol=1e-13)


def test_straight_motion_of_the_robot_is_a_cart_pendulum():
    """With eta1 = eta2 = a (no turning; a = 0: wheels locked to the body) the derived
    equations are the cart-pendulum's, cart = axle + wheels with the rings' rolling inertia:
    (x', alpha') = J (a, eta3), S^T M S = d^2 J^T M_cp J, S^T N = d^2 J^T N_cp."""
    model = DerivedModel(paper_robot()).frictionless()
    R, d, l = P.R, P.d, P.l
    m_cart = P.mo + 2 * P.mk + 2 * P.mk * R**2 / R**2        # ring: I_axis = m R^2
    I_body = P.mc * P.rc**2 / 2                              # cylinder about its axis
    S = np.array([[1.0, 0], [1, 0], [0, 1]])
    J = np.array([[2.0, 1], [0, 1 / R]])
    alpha, eta = ca.SX.sym("alpha"), ca.SX.sym("eta", 3)
    f = ca.Function("f", [alpha, eta], [model.inertia(alpha), model.coriolis(alpha, eta)])
    rng = np.random.default_rng(3)
    for _ in range(20):
        a = rng.uniform(-np.pi, np.pi)
        ab = rng.uniform(-2, 2, 2)
        M, N = (np.array(v) for v in f(a, S @ ab))
        xdot, adot = J @ ab
        M_cp = np.array([[m_cart + P.mc, -P.mc * l * math.cos(a)],
                         [-P.mc * l * math.cos(a), P.mc * l**2 + I_body]])
        N_cp = np.array([P.mc * l * math.sin(a) * adot**2, P.mc * P.gravity * l * math.sin(a)])
        np.testing.assert_allclose(S.T @ M @ S, d**2 * J.T @ M_cp @ J, rtol=1e-13)
        np.testing.assert_allclose(S.T @ N.ravel(), d**2 * J.T @ N_cp, rtol=1e-12, atol=1e-13)


# --- the paper's description against the paper's print ---------------------------------------

def test_printed_choices_reproduce_every_entry_of_the_print():
    differences = compare_models(DerivedModel(paper_printed_robot()), MKModel())
    assert len(differences) == 9 + 3 + 6
    for d in differences:
        assert d.max_rel_difference <= AGREEMENT, d


def test_paper_description_differs_from_the_print_exactly_as_documented():
    """Derived (the text's robot) = the print with l -> -l in every term but gravity, and the
    body's moment about a vertical axis mc (rc^2/4 + lc^2/3), not mc (rc^2/2 + lc^2/3)."""
    model = DerivedModel(paper_robot())
    flipped = SimpleNamespace(**{**P.as_dict(), "l": -P.l})
    no_friction = SimpleNamespace(**{**P.as_dict(), "k1": 0.0, "k2": 0.0})
    alpha, eta = ca.SX.sym("alpha"), ca.SX.sym("eta", 3)
    f = ca.Function("f", [alpha, eta], [model.inertia(alpha), model.coriolis(alpha, eta)])
    yaw = P.mc * P.rc**2 / 4 * np.array([[-1.0, 1, 0], [1, -1, 0], [0, 0, 0]])
    rng = np.random.default_rng(4)
    for _ in range(50):
        s = np.r_[0, 0, 0, 0, rng.uniform(-np.pi, np.pi), rng.uniform(-5, 5, 3)]
        M, N = (np.array(v) for v in f(s[4], s[5:8]))
        np.testing.assert_allclose(M, hand_derived.inertia(s, flipped) + yaw, rtol=1e-13,
                                   atol=1e-15)
        gravity = hand_derived.coriolis(np.r_[s[:5], 0, 0, 0], no_friction)
        velocity = (hand_derived.coriolis(s, SimpleNamespace(**{**vars(flipped), "gravity": 0}))
                    - hand_derived.coriolis(np.r_[s[:5], 0, 0, 0],
                                            SimpleNamespace(**{**vars(flipped), "gravity": 0})))
        np.testing.assert_allclose(N.ravel(), velocity + gravity, rtol=1e-12, atol=1e-12)


def test_paper_comparison_flags_m_and_n_and_agrees_on_b():
    differences = compare_models(DerivedModel(paper_robot()), MKModel())
    differing = {(d.term, d.index) for d in differences if not d.agrees}
    assert differing == ({("M", (i, j)) for i in range(3) for j in range(3)}
                         | {("N", (i,)) for i in range(3)})
    for d in differences:
        if d.term == "B":
            assert d.max_abs_difference == 0
        if d.term == "M" and d.index == (0, 0):
            assert d.max_abs_difference == pytest.approx(P.mc * P.rc**2 / 4, rel=1e-12)
        if d.term == "M" and d.index == (0, 2):
            assert d.max_abs_difference == pytest.approx(2 * P.mc * P.l * P.d**2 / P.R,
                                                         rel=1e-12)


def test_example_files_are_the_coded_descriptions():
    for name, coded in (("paper.toml", paper_robot()), ("paper_printed.toml",
                                                        paper_printed_robot())):
        loaded = load_robot(ROBOTS / name)
        a, b = loaded.as_dict(), coded.as_dict()
        flat_a, flat_b = _flatten(a), _flatten(b)
        assert flat_a.keys() == flat_b.keys()
        for key in flat_a:
            if isinstance(flat_a[key], float):
                assert flat_a[key] == pytest.approx(flat_b[key], rel=1e-15, abs=1e-18), key
            else:
                assert flat_a[key] == flat_b[key], key


def _flatten(obj, prefix=""):
    if isinstance(obj, dict):
        return {k2: v2 for k, v in obj.items() for k2, v2 in _flatten(v, f"{prefix}.{k}").items()}
    if isinstance(obj, list):
        return {k2: v2 for i, v in enumerate(obj) for k2, v2 in _flatten(v, f"{prefix}[{i}]").items()}
    return {prefix: obj}


# --- checks on derived models ----------------------------------------------------------------

def test_protocol_is_provided_by_both_models():
    assert isinstance(MKModel(), RobotModel)
    assert isinstance(DerivedModel(paper_robot()), RobotModel)


@pytest.mark.parametrize("robot", ["paper.toml", "paper_printed.toml", "battery_offset.toml"])
def test_derived_models_pass_every_check(robot):
    model = DerivedModel(load_robot(ROBOTS / robot))
    for result in derived_model_checks(model, FAST):
        assert result.passed, result


@pytest.mark.parametrize("robot", ["paper.toml", "battery_offset.toml"])
def test_energy_is_conserved_under_cvodes(robot):
    """k = 0, u = 0: E = 1/2 eta^T M eta + d^2 V constant; with friction E falls by the work."""
    model = DerivedModel(load_robot(ROBOTS / robot))
    result = energy_balance(model, options=CheckOptions(energy_runs=2))
    assert result.passed, result


def test_broken_symmetry_model_through_check():
    model = DerivedModel(load_robot(ROBOTS / "battery_offset.toml"))
    M = np.array(model.inertia(0.3))
    assert abs(M[0, 0] - M[1, 1]) > 1e-3 and abs(M[0, 2] - M[1, 2]) > 1e-3
    results = run_checks(model, options=CheckOptions(samples=200, energy_runs=1))
    assert all(r.passed for r in results), results


def test_rotor_inertia_is_reflected_by_the_gear_ratio_squared():
    """A rotor I_r geared n:1 adds 4 n^2 I_r d^2 / R^2 to M11 (T = 1/2 I_r (alpha' + n phi')^2)."""
    base = paper_robot()
    geared = dataclasses.replace(base, motors=dataclasses.replace(base.motors,
                                                                  rotor_inertia=3e-5,
                                                                  gear_ratio=-15.0))
    dM = np.array(DerivedModel(geared).inertia(0.7)) - np.array(DerivedModel(base).inertia(0.7))
    n, I_r, R, d = -15.0, 3e-5, P.R, P.d
    expected = d**2 / R**2 * np.array([[4 * n**2 * I_r, 0, 2 * n * I_r],
                                       [0, 4 * n**2 * I_r, 2 * n * I_r],
                                       [2 * n * I_r, 2 * n * I_r, 2 * I_r]])
    np.testing.assert_allclose(dM, expected, rtol=1e-10, atol=1e-16)


lengths = st.floats(min_value=0.01, max_value=0.5)
masses = st.floats(min_value=0.05, max_value=20.0)
offsets = st.floats(min_value=-0.4, max_value=0.4)


@settings(max_examples=40, deadline=None)
@given(R=lengths, d=lengths, m_w=masses, wheel=st.sampled_from(["ring", "disc"]),
       m=masses, r=lengths, length=lengths, axis=st.sampled_from(["x", "y", "z"]),
       com=st.tuples(offsets, offsets, offsets), box_mass=masses,
       box_com=st.tuples(offsets, offsets, offsets),
       alphas=st.lists(st.floats(min_value=-math.pi, max_value=math.pi), min_size=1,
                       max_size=5))
def test_inertia_positive_definite_for_any_physical_description(R, d, m_w, wheel, m, r, length,
                                                                 axis, com, box_mass, box_com,
                                                                 alphas):
    """M = d^2 G^T M_q G is positive definite whenever a part has a moment about the axle
    (a solid cylinder always has): the bodies move for every eta != 0. Physical: no CoM below
    the ground at rest (the description refuses one)."""
    com, box_com = ((x, y, max(z, -R)) for x, y, z in (com, box_com))
    robot = RobotDescription(
        "random", Wheels(R, d, m_w, wheel), bodies=(
            bodies.solid_cylinder("body", m, r, length, axis=axis, com=com),
            bodies.box("box", box_mass, (0.1, 0.05, 0.2), com=box_com)))
    model = DerivedModel(robot)
    for a in alphas:
        M = np.array(model.inertia(a))
        np.testing.assert_allclose(M, M.T, rtol=1e-13, atol=1e-15)
        np.linalg.cholesky(M)   # raises unless positive definite


def test_positive_definiteness_check_fails_when_a_direction_moves_nothing():
    """Only a thin rod on the axle: turning the body against locked wheels moves no mass."""
    robot = RobotDescription("rod only", bodies=(bodies.thin_rod("axle", 0.5, 0.45),))
    assert not inertia_positive_definite(DerivedModel(robot), FAST).passed


# --- each check fails on a deliberately broken derivation -----------------------------------

@pytest.fixture
def fresh_derivation():
    """Derivations are cached per description: clear them around a monkeypatched one."""
    def clear():
        derived.derive_equations.cache_clear()
        derived._functions.cache_clear()
    clear()
    yield
    clear()


def test_flipped_wheel_spin_in_placement_fails_rolling_constraint(monkeypatch, fresh_derivation):
    good = placement.wheel_placement
    monkeypatch.setattr(placement, "wheel_placement",
                        lambda h, axle, alpha, phi, offset: good(h, axle, alpha, -phi, offset))
    model = DerivedModel(paper_robot())
    assert not rolling_constraint(model, FAST).passed
    assert expanded_form(model, FAST).passed


def test_flipped_heading_in_body_placement_fails_expansion_and_energy(monkeypatch,
                                                                        fresh_derivation):
    """The body turned by -theta: M then depends on theta, which the alpha-only model drops."""
    good = placement.part_placement
    monkeypatch.setattr(placement, "part_placement",
                        lambda h, axle, alpha, com, swing: good(h.T, axle, alpha, com, swing))
    model = DerivedModel(paper_robot())
    assert not expanded_form(model, FAST).passed
    assert not energy_consistency(model, FAST).passed
    assert not energy_balance(model, options=CheckOptions(energy_runs=1, energy_horizon=5)).passed
    assert rolling_constraint(model, FAST).passed


def test_dropped_constraint_acceleration_fails_energy_checks(monkeypatch, fresh_derivation):
    monkeypatch.setattr(lagrange, "constraint_acceleration",
                        lambda system: ca.SX.zeros(system.q.numel()))
    model = DerivedModel(paper_robot())
    assert not energy_consistency(model, FAST).passed
    assert not energy_balance(model, options=CheckOptions(energy_runs=1, energy_horizon=5)).passed
    assert inertia_positive_definite(model, FAST).passed


def test_flipped_swing_of_body_com_is_caught_by_the_comparison_only(monkeypatch,
                                                                    fresh_derivation):
    """The CoM swung by -alpha: another mechanism, physically sound (every internal check
    passes, as the mathematics says it must); the comparison with the print flags it."""
    good = placement.part_placement

    def flipped(h, axle, alpha, com, swing):
        position, _ = good(h, axle, -alpha, com, swing)
        return position, good(h, axle, alpha, com, swing)[1]

    monkeypatch.setattr(placement, "part_placement", flipped)
    model = DerivedModel(paper_printed_robot())
    assert all(r.passed for r in derived_model_checks(model, FAST))
    assert not all(d.agrees for d in compare_models(model, MKModel()))


def test_negative_moment_fails_positive_definiteness(monkeypatch, fresh_derivation):
    """A flipped sign of the body's moments (validation bypassed) makes M indefinite."""
    good = placement._part

    def negated(body, quantity):
        mass, tensor, com = good(body, quantity)
        return mass, -40 * tensor if body.name == "body" else tensor, com

    monkeypatch.setattr(placement, "_part", negated)
    assert not inertia_positive_definite(DerivedModel(paper_robot()), FAST).passed


def test_broken_expansion_fails_expanded_form(monkeypatch, fresh_derivation):
    """A term lost between the expansion and the model's expressions."""
    good = derived.to_sx

    def lossy(poly, symbols):
        terms = sorted(poly.terms.items())
        return good(polynomial.Poly(dict(terms[1:])), symbols)

    monkeypatch.setattr(derived, "to_sx", lossy)
    assert not expanded_form(DerivedModel(paper_robot()), FAST).passed


# --- the expander and the printer -------------------------------------------------------------

def test_expansion_is_exact_and_canonical():
    x, y, a = ca.SX.sym("x"), ca.SX.sym("y"), ca.SX.sym("a")
    expr = (x + y) ** 2 / x * ca.sin(2 * a) - 2 * y * ca.cos(a) ** 2 + ca.cos(a - a)
    (poly,) = polynomial.expand(expr)
    fn = ca.Function("f", [x, y, a], [expr])
    rebuilt = ca.Function("g", [x, y, a], [polynomial.to_sx(poly, {"x": x, "y": y, "a": a})])
    for point in ([0.3, -1.2, 0.7], [2.0, 0.5, -2.9]):
        assert float(rebuilt(*point)) == pytest.approx(float(fn(*point)), rel=1e-14)
    assert all(e <= 1 for m in poly.terms for atom, e in m if atom == "cos(a)")
    with pytest.raises(polynomial.NotPolynomial):
        polynomial.expand(1 / (x + y))


def test_printer_groups_and_factors():
    m, d, R, a = (ca.SX.sym(n) for n in ("m_a", "d", "R", "alpha"))
    expr = d**2 * m + 3 * d**2 * R - m * R**2 * ca.sin(a) ** 2 / 4
    (poly,) = polynomial.expand(expr)
    assert printing.text(poly) == "d^2 (3 R + m_a) - R^2 m_a sin^2(alpha)/4"
    assert printing.latex(poly) == (r"d^{2} \, \left(3 \, R + m_{a}\right) - "
                                    r"\frac{R^{2} \, m_{a} \, \sin^{2} \alpha}{4}")


# --- description files ------------------------------------------------------------------------

@pytest.mark.parametrize("edit,fragment", [
    (("[wheels]", "[wheels]\ncolour = 1"), "wheels: colour: unknown key"),
    (("mass = 7.0", "mass = -7.0"), "bodies[1] (body): mass: must be positive"),
    (("radius = 0.035", "radius = 0.0"), "bodies[1] (body): radius: must be positive"),
    (("radius = 0.035", "size = [1, 2, 3]"), "bodies[1] (body): size: not a key of shape"),
    (("radius = 0.254", "radius = \"big\""), "wheels: radius: must be a number"),
    (("shape = \"ring\"", "shape = \"square\""), "wheels: shape: must be one of"),
    (("axis = \"y\"                     # parallel", "axis = \"w\"  #"),
     "bodies[1] (body): axis: must be one of x, y, z"),
    (("gravity = 9.81", "gravity = -9.81"), "gravity: must be non-negative"),
    (("friction = [0.05, 0.05]", "friction = [0.05]"), "motors: friction: needs a list of 2"),
    (("name = \"body\"", "name = \"axle\""), "bodies: name 'axle' used twice"),
    (("gravity = 9.81", "gravity = = 9.81"), "malformed TOML"),
])
def test_bad_description_names_key_and_rule(tmp_path, edit, fragment):
    text = (ROBOTS / "paper.toml").read_text()
    assert edit[0] in text
    f = tmp_path / "robot.toml"
    f.write_text(text.replace(edit[0], edit[1], 1))
    with pytest.raises(DescriptionError, match=None) as info:
        load_robot(f)
    assert fragment in str(info.value) and str(info.value).startswith(str(f))


def test_explicit_tensor_must_be_physical():
    with pytest.raises(bodies.BodyError, match="triangle inequality"):
        bodies.explicit("b", 1.0, [[1.0, 0, 0], [0, 0.1, 0], [0, 0, 0.1]])
    with pytest.raises(bodies.BodyError, match="positive semi-definite"):
        bodies.explicit("b", 1.0, [[1.0, 2.0, 0], [2.0, 1.0, 0], [0, 0, 1.0]])


# --- the command line -------------------------------------------------------------------------

def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "mkrobot", *args], capture_output=True,
                          text=True, timeout=600)


def test_derive_prints_checks_and_compares(tmp_path):
    out, tex = tmp_path / "derive.json", tmp_path / "m.tex"
    proc = run_cli("derive", "--compare", "paper", "--json", str(out), "--latex", str(tex))
    assert proc.returncode == 0, proc.stderr
    assert "M11 = d^2 (m_axle + m_body + 8 m_w)" in proc.stdout
    assert "B11 = 2 d^2/R" in proc.stdout and proc.stdout.count("[ok  ]") == 4
    data = json.loads(out.read_text())
    assert data["robot"] == "paper"
    entries = [(d["term"], tuple(d["index"])) for d in data["differences"]]
    assert entries == ([("M", (i, j)) for i in range(3) for j in range(3)]
                       + [("N", (i,)) for i in range(3)]
                       + [("B", (i, j)) for i in range(3) for j in range(2)])
    for d in data["differences"]:
        assert {"max_abs_difference", "max_rel_difference", "worst_at"} <= d.keys()
        assert "alpha" in d["worst_at"] and (("eta1" in d["worst_at"]) == (d["term"] == "N"))
    latex = tex.read_text()
    assert r"\begin{align*}" in latex and "M_{11} &=" in latex and r"\sin" in latex


@pytest.mark.slow
def test_derive_and_generate_a_broken_symmetry_robot(tmp_path):
    """battery_offset.toml (M11 != M22, M13 != M23) is derived and emitted; its C computes
    its own plain derivation (f64, within 1e-10 of 1 + |reference|, at 500 states away from
    the singular sets: |eta123| >= 0.1 m/s and alpha 0.3 rad from the input map's roots), not
    the paper's, and refuses near those roots whatever q is (both columns of its input map
    divide by den)."""
    from mkrobot.derivation.checks import random_points
    from mkrobot.emission.exports import reference_functions
    from mkrobot.emission.singularity import refuses_q_zero, singular_angles
    from mkrobot.model.mechanics import load_robot
    from mkrobot.runtime.compiled import DEFAULT_GENERATED, load_controller

    robot = str(ROBOTS / "battery_offset.toml")
    proc = run_cli("derive", "--robot", robot)
    assert proc.returncode == 0, proc.stderr
    assert "y_battery" in proc.stdout
    out = tmp_path / "gen"
    proc = run_cli("generate", "--robot", robot, "--out", str(out), "--output", "axle",
                   "--allow-unstable-internal-dynamics")
    assert proc.returncode == 0, proc.stderr
    assert "both columns of G divide by den" in (out / "mk_controller.h").read_text()
    model = DerivedModel(load_robot(robot))
    assert refuses_q_zero(model)
    mine, paper = load_controller(out, "f64"), load_controller(DEFAULT_GENERATED, "f64")
    reference = reference_functions(model)
    roots = np.array(singular_angles(model))
    S, Q, V = random_points(3000, 13)
    far = np.min(np.abs(np.angle(np.exp(1j * (S[:, 4, None] - roots[None, :])))), axis=1) > 0.3
    keep = far & (np.abs(S[:, 5:8].sum(axis=1)) > 0.1)
    rng = np.random.default_rng(14)
    gains, eps = np.array([7.0, 20, 20, 7, 20, 20]), np.array([0.01, 0.01])
    worst, differs = 0.0, 0.0
    for s, q, v in list(zip(S[keep], Q[keep], V[keep]))[:500]:
        ref = rng.uniform(-1, 1, 8)
        code, got = mine.control(s, q, ref, gains, eps)
        assert code == 0
        want, _ = (np.array(x).ravel() for x in reference["control_robust"](s, q, ref, gains, eps))
        worst = max(worst, float(np.max(np.abs(got["u"] - want) / (1 + np.abs(want)))))
        _, other = paper.control(s, q, ref, gains, eps)
        differs = max(differs, float(np.max(np.abs(other["u"] - want) / (1 + np.abs(want)))))
        code, rate = mine.dynamics(s, v)
        want = np.array(reference["dynamics"](s, v)).ravel()
        worst = max(worst, float(np.max(np.abs(rate["sdot"] - want) / (1 + np.abs(want)))))
    assert worst <= 1e-10 and differs > 1e-3, (worst, differs)
    near = np.r_[0.1, 0.2, -1, 1, roots[0], 0.3, 0.2, 0.1]
    assert mine.decoupling(near, 0.0)[0] == 6 and paper.decoupling(near, 0.0)[0] == 0


@pytest.mark.parametrize("content,fragment", [
    ("name = 'x'\n", "bodies: missing"),
    ("[wheels]\nradius = 0.2\nhalf_track = 0.2\n[[bodies]]\nname = 'b'\nshape = 'box'\n"
     "mass = 1\n", "wheels: mass: missing"),
    ("[wheels]\nradius = 0.2\nhalf_track = 0.2\nmass = 1\n[[bodies]]\nname = 'b'\n"
     "shape = 'box'\nmass = 1\n", "size: missing"),
    ("[wheels]\nradius = 0.2\nhalf_track = 0.2\nmass = 1\n[[bodies]]\nname = 'b'\n"
     "shape = 'disc'\nmass = 1\nradius = -1\n", "radius: must be positive"),
    ("[wheels]\nradius = 0.2\nhalf_track = 0.2\nmass = 1\n[[bodies]]\nname = 'b'\n"
     "shape = 'point'\nmass = 1\ncom = [0, 0, -0.25]\n",
     "bodies[0] (b): com: 0.25 m below the axle, more than the wheels' radius 0.2 m"),
])
def test_bad_description_file_one_line_exit_2(tmp_path, content, fragment):
    f = tmp_path / "bad.toml"
    f.write_text(content)
    for command in (["derive"], ["check"], ["generate", "--out", str(tmp_path / "g")]):
        proc = run_cli(*command, "--robot", str(f))
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2, (command, proc.stderr)
        assert len(lines) == 1 and fragment in lines[0] and "Traceback" not in proc.stderr


def test_params_and_robot_are_exclusive():
    proc = run_cli("check", "--params", "p.toml", "--robot", "r.toml")
    assert proc.returncode == 2 and "not allowed with" in proc.stderr


def test_missing_description_file_exit_2(tmp_path):
    proc = run_cli("derive", "--robot", str(tmp_path / "none.toml"))
    assert proc.returncode == 2 and "cannot read" in proc.stderr


# --- the pipeline on a description ------------------------------------------------------------

def _input_map_singularity() -> float:
    """alpha* > 0 with M33 = M13 in the printed model (the input map is singular there)."""
    M = ca.Function("M", [a := ca.SX.sym("a")], [MKModel().inertia(a)])
    gap = lambda x: float(M(x)[2, 2] - M(x)[0, 2])  # noqa: E731
    lo, hi = 1.5, 3.0
    assert gap(lo) > 0 > gap(hi)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if gap(mid) > 0 else (lo, mid)
    return lo


def test_printed_choices_generate_the_checked_in_results(tmp_path):
    """C generated from the description with the print's choices computes what the checked-in
    generated/ computes, to 1e-12 relative (|a - b| / (1 + |b|)), at 1000 states. Left out
    are the neighbourhoods of the two singular sets, where every double evaluation loses
    digits without bound whatever form it takes: alpha within 0.3 rad of the input map's
    singularity (gain 1 / (M33 - M13)) and |eta123| = |det D| below 0.1 m/s."""
    from mkrobot.derivation.checks import random_points
    from mkrobot.emission.generate import generate
    from mkrobot.runtime.compiled import DEFAULT_GENERATED, load_controller

    generate(DerivedModel(paper_printed_robot()), tmp_path / "g")
    mine = load_controller(tmp_path / "g", "f64")
    ours = load_controller(DEFAULT_GENERATED, "f64")
    singular = _input_map_singularity()
    S, Q, V = random_points(3000, 11)
    keep = (np.abs(np.abs(S[:, 4]) - singular) > 0.3) & (np.abs(S[:, 5:8].sum(axis=1)) > 0.1)
    S, Q, V = S[keep][:1000], Q[keep][:1000], V[keep][:1000]
    assert len(S) == 1000
    rng = np.random.default_rng(12)
    gains = np.array([7.0, 20, 20, 7, 20, 20])
    worst = 0.0
    for s, q, v in zip(S, Q, V):
        ref = rng.uniform(-1, 1, 8)
        calls = (("decoupling", (s, q)), ("control", (s, q, ref, gains, np.zeros(2))),
                 ("control", (s, q, ref, gains, np.array([0.01, 0.01]))), ("dynamics", (s, v)))
        for name, args in calls:
            (code_a, out_a), (code_b, out_b) = (getattr(c, name)(*args) for c in (mine, ours))
            assert code_a == code_b
            for key in out_b:
                a, b = np.asarray(out_a[key], float), np.asarray(out_b[key], float)
                worst = max(worst, float(np.max(np.abs(a - b) / (1 + np.abs(b)))))
    assert worst <= 1e-12, worst


@pytest.mark.slow
def test_paper_controller_on_derived_plants():
    """On the plant with the print's choices the loop is the paper's; on the plant of the
    paper's text (the physical coupling sign) the wide ellipse under the original law does
    not complete (docs/mechanics.md)."""
    from mkrobot.model.mechanics.closed_loop import controller_on_plant
    from mkrobot.simulation.adaptive import integrate_cvodes
    from mkrobot.simulation.simulate import SimulationOptions

    (same,) = controller_on_plant(DerivedModel(paper_printed_robot()),
                                  [("wide_ellipse", "original")])
    reference = integrate_cvodes(SimulationOptions(trajectory="wide_ellipse", law="original",
                                                   eps=ORIGINAL))
    assert same.completed and reference.completed
    assert same.max_error == pytest.approx(float(reference.error.max()), rel=1e-8)
    # two CVODES runs (reltol 1e-10) of right-hand sides equal to rounding: positions agree
    # to the integration's accuracy, far below the 1.4e-6 m final error itself
    assert abs(same.final_error - float(reference.error[-1])) <= 1e-8
    (physical,) = controller_on_plant(DerivedModel(paper_robot()), [("wide_ellipse", "original")])
    assert not physical.completed and physical.t_end < 25
    assert physical.max_error > reference.error.max()


def test_simulate_robot_through_generated_c():
    """simulate --robot: the controller and plant C generated for the description (cached)."""
    base = run_cli("simulate", "--trajectory", "wide_ellipse", "--law", "robust", "--json", "-")
    mine = run_cli("simulate", "--trajectory", "wide_ellipse", "--law", "robust", "--json", "-",
                   "--robot", str(ROBOTS / "paper_printed.toml"), "--output", "axle")
    assert base.returncode == 0 and mine.returncode == 0, mine.stderr
    a, b = json.loads(mine.stdout), json.loads(base.stdout)
    assert a["final_error"] == pytest.approx(b["final_error"], rel=1e-8)
    assert a["max_abs_u"] == pytest.approx(b["max_abs_u"], rel=1e-10)


@pytest.mark.slow
def test_simulate_broken_symmetry_robot():
    """With the axle as its output, the C path (generate, build, run) and the CasADi path run
    it alike; like every robot of this build, its axle's zero dynamics diverge within a
    second (docs/mechanics.md), at the same time on both paths (which name the failure by
    their own checks: the C loop sees the state diverge, the Python loop the torque overflow
    first). Its default output (the body point) tracks: tests/test_outputs.py."""
    robot = str(ROBOTS / "battery_offset.toml")
    runs = [run_cli("simulate", "--trajectory", "wide_ellipse", "--law", "robust", "--robot",
                    robot, "--backend", backend, "--t-end", "2", "--json", "-", "--output", "axle")
            for backend in ("c", "casadi")]
    c_run, casadi_run = (json.loads(p.stdout) for p in runs)
    assert [p.returncode for p in runs] == [1, 1]
    assert not c_run["completed"] and not casadi_run["completed"]
    assert c_run["t_end"] < 1.0 and c_run["t_end"] == pytest.approx(casadi_run["t_end"], abs=5e-3)


def test_zero_dynamics_at_rest_are_unstable_for_the_physical_robot():
    """At rest with the outputs held (eta123 = 0, eta = a (1, 1, -2)), the third row of the
    equations, free of u, gives alpha'' = -N3 / (R (M33 - M13)): a pendulum whose inertia is
    M33 - M13. The print has d^2 mc (l^2 + rc^2/2 + R l cos)/R^2 > 0; the physical robot
    d^2 mc (l^2 + rc^2/2 - R l cos)/R^2, negative for R l > l^2 + rc^2/2 (the paper's robot):
    its own dynamic linearization diverges within a second, the print's does not."""
    from mkrobot.outputs import AXLE
    from mkrobot.simulation.simulate import SimulationOptions, simulate

    gap = lambda m: float(m.inertia(0.0)[2, 2] - m.inertia(0.0)[0, 2])  # noqa: E731
    expected = P.d**2 * P.mc * (P.l**2 + P.rc**2 / 2) / P.R**2
    physical = DerivedModel(paper_robot())
    assert gap(MKModel()) == pytest.approx(expected + P.d**2 * P.mc * P.l / P.R, rel=1e-13)
    assert gap(physical) == pytest.approx(expected - P.d**2 * P.mc * P.l / P.R, rel=1e-13)
    assert gap(physical) < 0
    options = SimulationOptions(trajectory="wide_ellipse", law="robust", t_end=3.0, output=AXLE)
    assert simulate(options, model=MKModel()).completed
    run = simulate(options, model=physical)
    assert not run.completed and run.t[-1] < 1.0


def test_check_robot_json_lists_all_checks():
    """check --robot: the four checks of the default output's derivation (the body point's:
    det D against its own closed form), the four of the derived equations, and the output's
    internal dynamics and relative degree."""
    proc = run_cli("check", "--robot", str(ROBOTS / "battery_offset.toml"), "--json", "-")
    assert proc.returncode == 0, proc.stderr
    checks = json.loads(proc.stdout)["checks"]
    assert [c["name"] for c in checks] == [
        "lie_derivative_identity", "closed_form_decoupling", "det_D_closed_form",
        "energy_balance", "rolling_constraint", "expanded_form", "inertia_positive_definite",
        "energy_consistency", "internal_dynamics", "relative_degree"]
    assert all(c["passed"] for c in checks)
