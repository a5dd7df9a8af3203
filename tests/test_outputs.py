"""The tracked outputs (mkrobot/outputs): internal dynamics, relative degree, the robustness
screen, the body point's decoupling terms, its C API and the closed loop on the rigid plant.

Independent references: the zero dynamics' closed forms from the planar Lagrangian of the
paper's robot (wheels rolling, the body a pendulum hanging l below the axle; written here
from its bodies, sharing nothing with mkrobot's derivation), finite differences of the plant
integrated under a fixed virtual input, and the Python twin of the C loop.
"""
import json
import math

import casadi as ca
import numpy as np
import pytest

from mkrobot.model import MKModel
from mkrobot.model.mechanics import DerivedModel, load_robot
from mkrobot.outputs import AXLE, BodyPointOutput, OutputError
from mkrobot.outputs import internal
from mkrobot.outputs.checks import internal_dynamics_report, output_checks
from mkrobot.outputs.design import (body_point_design, default_design, design_from_mapping,
                                    require_stable_point)
from mkrobot.outputs.screen import screen
from mkrobot.derivation.decoupling import derive
from mkrobot.params import Gains
from tests.test_cli import run as run_cli

ROBOTS = __import__("pathlib").Path(__file__).resolve().parent.parent / "examples" / "robots"


@pytest.fixture(scope="module")
def rigid():
    return DerivedModel(load_robot(ROBOTS / "paper.toml"))


def planar(printed: bool = False) -> dict:
    """The paper's robot in the plane, from its bodies: ``T = 1/2 m X'^2 - s mc l cos(a) X' a'
    + 1/2 I a'^2``, ``V = -mc g l cos a``, the torque u between wheel and body acting on the
    wheel's angle against the body, ``X / R - a`` (s = +1; the print's sign s = -1). Ring
    wheels of mass mk roll (inertia mk R^2 each): m = mc + mo + 4 mk; the body a solid
    cylinder along the axle: I = mc (l^2 + rc^2 / 2) about the axle. The input-free
    combination R (X row) + (a row) of the linearized equations at rest:
    ``c X'' + (I - s R mc l) a'' + mc g l a = 0`` with ``c = R m - s mc l``."""
    R, l, rc, mc, mo, mk, g = 0.254, 0.12, 0.035, 7.0, 0.5, 2.0, 9.81
    sign = -1.0 if printed else 1.0
    m = mc + mo + 4 * mk
    inertia = mc * (l**2 + rc**2 / 2)
    return {"c": R * m - sign * mc * l, "axle_inertia": inertia - sign * R * mc * l,
            "k": mc * g * l}


def body_point_cubic(p: dict, rho: float, nu: float, kappa: float) -> np.ndarray:
    """The body point's zero dynamics (docs/outputs.md): with X = P + rho a, P' = nu a -
    kappa P (the filter held on a straight path): J s^3 + (kappa J + c nu) s^2 + k s + kappa k,
    J = c rho + I - R mc l."""
    J = p["c"] * rho + p["axle_inertia"]
    return np.array([J, kappa * J + p["c"] * nu, p["k"], kappa * p["k"]])


# ---- internal dynamics -------------------------------------------------------------------

def test_axle_on_the_rigid_robot_is_an_inverted_pendulum(rigid):
    p = planar()
    rate = math.sqrt(p["k"] / -p["axle_inertia"])            # 8.72 1/s
    table, checks = internal_dynamics_report(rigid, AXLE, screen=False)
    assert table["stable"] is False
    assert table["unstable_rate"] == pytest.approx(rate, rel=1e-9)
    assert table["rest"]["kind"] == "inverted pendulum"
    assert [c.name for c in checks] == ["internal_dynamics", "relative_degree"]
    assert not checks[0].passed and checks[1].passed
    zeros = internal.invariant_zeros(rigid, AXLE)
    assert np.allclose(np.sort(zeros.real), [-rate, rate], rtol=1e-9)
    assert internal.swing_coefficients(rigid).rho_min == pytest.approx(
        -p["axle_inertia"] / p["c"], rel=1e-9)


def test_axle_on_the_printed_model_is_a_pendulum():
    p = planar(printed=True)
    frequency = math.sqrt(p["k"] / p["axle_inertia"])        # 5.09 rad/s
    table, checks = internal_dynamics_report(MKModel(), AXLE, screen=False)
    assert table["stable"] is True and table["unstable_rate"] is None
    assert table["rest"]["frequency"] == pytest.approx(frequency, rel=1e-9)
    assert all(c.passed for c in checks)
    zeros = internal.invariant_zeros(MKModel(), AXLE)
    assert np.allclose(np.sort(np.abs(zeros.imag)), [frequency, frequency], rtol=1e-9)
    assert np.all(np.abs(zeros.real) < 1e-9)


@pytest.mark.parametrize("rho,nu,kappa", [(0.05463, 0.2287, 1.454), (0.06, 0.5, 1.0),
                                          (0.1, 0.05, 3.0)])
def test_body_point_zeros_are_the_planar_cubic_and_the_lateral_filter(rigid, rho, nu, kappa):
    output = BodyPointOutput(rho, nu, kappa)
    zeros = internal.invariant_zeros(rigid, output)
    expected = np.r_[np.roots(body_point_cubic(planar(), rho, nu, kappa)), -kappa]
    assert np.allclose(np.sort_complex(zeros), np.sort_complex(expected), rtol=1e-8, atol=1e-9)
    table, checks = internal_dynamics_report(rigid, output, screen=False)
    assert table["stable"] and all(c.passed for c in checks)


def test_a_body_point_below_rho_min_is_unstable_and_refused(rigid):
    rho_min = internal.swing_coefficients(rigid).rho_min
    output = BodyPointOutput(0.8 * rho_min, 0.3, 1.0)
    table, checks = internal_dynamics_report(rigid, output, screen=False)
    roots = np.roots(body_point_cubic(planar(), 0.8 * rho_min, 0.3, 1.0))
    assert not table["stable"] and not checks[0].passed
    assert table["unstable_rate"] == pytest.approx(roots.real.max(), rel=1e-8)
    with pytest.raises(OutputError, match="rho_min"):
        require_stable_point(rigid, output)
    require_stable_point(rigid, BodyPointOutput(1.2 * rho_min, 0.3, 1.0))


class LiteralBodyPoint:
    """A counter-example: the body's point itself, (x, y) - rho sin(alpha) e, with no filter:
    the torques reach its y'' through two combinations where alpha != 0 and one at alpha = 0,
    a relative degree that is not defined everywhere."""

    name = "literal_body_point"
    state_names = ()
    rho = 0.06

    def rows(self, model):
        return BodyPointOutput(self.rho, 1.0, 1.0).rows(model)

    def position(self, s, xi, model):
        theta = model.heading(s)
        return s[0:2] - self.rho * ca.sin(s[4]) * ca.vertcat(ca.cos(theta), ca.sin(theta))

    def velocity(self, s, xi, model):
        return ca.jtimes(self.position(s, xi, model), s[0:5], model.kinematics(s))

    def state_rate(self, s, xi, model):
        return ca.SX(0, 1)

    def initial_state(self, s, model):
        return ca.SX(0, 1)


def test_relative_degree_of_the_literal_body_point_is_not_structural(rigid):
    degree = internal.relative_degree(rigid, LiteralBodyPoint())
    assert not degree.structural and degree.degrees is None
    assert set(degree.ranks) == {1, 2}       # 1 at alpha = 0, 2 elsewhere
    for output in (AXLE, BodyPointOutput(0.06, 0.5, 1.0)):
        good = internal.relative_degree(rigid, output)
        assert good.structural and good.degrees == (3, 3) and set(good.ranks) == {1}
        assert 0 < sum(r < 2 for r in good.extended_ranks) < len(good.ranks) // 10


# ---- the screen and the defaults ---------------------------------------------------------

def test_default_design_passes_the_screen_and_the_axle_does_not(rigid):
    design = default_design(rigid)
    assert isinstance(design.output, BodyPointOutput)
    assert design.output.rho > internal.swing_coefficients(rigid).rho_min
    result = screen(rigid, design.output, design.gains)
    assert result.passed and result.corners == result.total == 2 ** len(result.names)
    assert set(result.names) == {"m_w", "m_axle", "L_axle", "m_body", "r_body", "L_body",
                                 "z_body", "k1", "k2"}
    axle = screen(rigid, AXLE, Gains())
    assert not axle.passed and axle.unstable == axle.corners


def test_the_screen_fails_where_a_corner_destabilizes(rigid):
    """A body point with the paper's slow gains and a far, fast-moving filter: stable at
    nominal, unstable at corners of the +-10 % box (the check the screen exists for)."""
    output, gains = BodyPointOutput(0.0874, 1.0, 1.7), Gains()
    assert internal_dynamics_report(rigid, output, screen=False)[0]["stable"]
    result = screen(rigid, output, gains)
    assert not result.passed and 0 < result.unstable < result.corners
    assert max(z.real for z in result.nominal) < 0


def test_default_design_is_computed_per_robot():
    battery = DerivedModel(load_robot(ROBOTS / "battery_offset.toml"))
    rigid = DerivedModel(load_robot(ROBOTS / "paper.toml"))
    a, b = body_point_design(rigid), body_point_design(battery)
    assert a.output != b.output and a.gains != b.gains
    for model, design in ((rigid, a), (battery, b)):
        c = internal.swing_coefficients(model)
        p = c.axle_rate / 3
        assert design.gains.k12 == pytest.approx(p * (1 + 7 / 6 + 4 / 3), rel=1e-3)
        o = design.output
        m = c.inertia(o.rho)
        assert math.sqrt(c.stiffness / m) == pytest.approx(4 * p, rel=2e-3)      # omega = 4 p
        assert c.speed_inertia * o.nu / m == pytest.approx(2 * 0.5 * 4 * p, rel=2e-3)  # zeta
        assert o.kappa == pytest.approx(p / 2, rel=1e-3)
        assert np.all(np.roots(c.cubic(o)).real < 0)


def test_controller_table_is_validated(rigid):
    design = design_from_mapping(rigid, {"rho": 0.07, "gains": [42, 36.5, 10.5] * 2})
    assert design.output == BodyPointOutput(0.07, default_design(rigid).output.nu,
                                            default_design(rigid).output.kappa)
    assert design.gains.as_tuple() == (42, 36.5, 10.5) * 2
    assert design_from_mapping(rigid, {"output": "axle"}).output == AXLE
    for table, fragment in (({"rh0": 1}, "unknown key"), ({"nu": -1}, "nu: must be positive"),
                            ({"kappa": 0}, "kappa: must be positive"),
                            ({"output": "axle", "rho": 0.1}, "key of the body point"),
                            ({"gains": [1, 2]}, "gains: must be 6 numbers"),
                            ({"output": "centre"}, "unknown 'centre'")):
        with pytest.raises(OutputError, match=fragment):
            design_from_mapping(rigid, table)


# ---- the body point's decoupling terms ---------------------------------------------------

def test_body_point_checks_pass_and_fail_on_a_wrong_term(rigid):
    output = BodyPointOutput(0.06, 0.5, 1.0)
    results = output_checks(rigid, output, derive(rigid, output))
    assert [r.name for r in results] == ["lie_derivative_identity", "closed_form_decoupling",
                                         "det_D_closed_form"]
    assert all(r.passed for r in results), results

    class WrongDeterminant(BodyPointOutput):
        def determinant(self, s, model):
            return super().determinant(s, model) + 0.01 * s[4]

    wrong = WrongDeterminant(0.06, 0.5, 1.0)
    failed = output_checks(rigid, wrong, derive(rigid, output))
    assert [r.passed for r in failed] == [True, False, False]


def _extended_rate(model, output):
    """The plant with the output's states and q, u = G (q, v2): (z, v) -> z'."""
    s, xi, q, v = (ca.SX.sym("s", 8), ca.SX.sym("xi", 2), ca.SX.sym("q"), ca.SX.sym("v", 2))
    T = ca.DM(output.rows(model))
    u = ca.solve(ca.mtimes(T, ca.solve(model.inertia(s[4]), model.input_matrix())),
                 ca.vertcat(q, v[1]))
    z = ca.vertcat(s, xi, q)
    rate = ca.vertcat(model.dynamics(s, u), output.state_rate(s, xi, model), v[0])
    return ca.Function("rate", [z, v], [rate])


def test_body_point_g_and_D_against_finite_differences_of_the_plant(rigid):
    """y''' at t = 0 from y = xi along the plant integrated (RK4, h = 1e-4 s) under a fixed
    v, by the 7-point central difference (error O(h^4)), equals g + D v of the generated C."""
    from mkrobot.runtime.compiled import generated_for, load_controller

    output = BodyPointOutput(0.06, 0.5, 1.0)
    controller = load_controller(generated_for(rigid, output), "f64")
    rate = _extended_rate(rigid, output)
    rng = np.random.default_rng(5)
    h = 1e-4
    for _ in range(4):
        s = np.r_[rng.uniform(-1, 1, 2), rng.uniform(-2, 2, 2), rng.uniform(-0.3, 0.3),
                  rng.uniform(-0.5, 0.5, 3)]
        c = np.r_[rng.uniform(-1, 1), s[0:2] + rng.uniform(-0.05, 0.05, 2)]
        v = rng.uniform(-1, 1, 2)
        z0 = np.r_[s, c[1:], c[0]]
        path = {0: z0}
        for direction in (1, -1):
            z = z0.copy()
            for k in range(1, 4):
                step = direction * h
                k1 = np.array(rate(z, v)).ravel()
                k2 = np.array(rate(z + step / 2 * k1, v)).ravel()
                k3 = np.array(rate(z + step / 2 * k2, v)).ravel()
                k4 = np.array(rate(z + step * k3, v)).ravel()
                z = z + step / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                path[direction * k] = z
        y = {k: z[8:10] for k, z in path.items()}
        third = (-y[3] + 8 * y[2] - 13 * y[1] + 13 * y[-1] - 8 * y[-2] + y[-3]) / (8 * h**3)
        code, out = controller.decoupling(s, c)
        assert code == 0
        predicted = out["g"] + out["D"] @ v
        assert np.allclose(third, predicted, rtol=1e-4, atol=1e-4 * (1 + np.abs(predicted).max()))


# ---- the C API of the body point ---------------------------------------------------------

@pytest.fixture(scope="module")
def body_api(rigid):
    from mkrobot.runtime.compiled import generated_for, load_controller

    design = default_design(rigid)
    folder = generated_for(rigid, design.output)
    return {p: load_controller(folder, p) for p in ("f64", "f32")}, design


@pytest.mark.parametrize("precision", ["f64", "f32"])
def test_body_point_api_contract(body_api, precision):
    apis, design = body_api
    api = apis[precision]
    dt = np.float32 if precision == "f32" else np.float64
    s = np.array([0.1, -0.2, -1.0, 1.0, 0.05, 0.1, 0.12, 0.01], dt)
    ref = np.array([0.05, 0.0, 0.0, 0.26, -0.003, 0.0, 0.0, -0.018], dt)
    gains = np.array(design.gains.as_tuple(), dt)
    eps = np.array([0.01, 0.01], dt)
    code, start = api.init(s, dt(0.3))
    assert code == 0 and start["c"][0] == dt(0.3)
    c = start["c"]
    code, out = api.control(s, c, ref, gains, eps)
    assert code == 0 and np.all(np.isfinite(out["u"])) and np.all(np.isfinite(out["rate"]))
    code, stepped = api.step(c, s, ref, gains, eps, dt(0.001))
    assert code == 0 and np.array_equal(stepped["u"], out["u"])
    assert np.allclose(stepped["c"], c + dt(0.001) * out["rate"], rtol=1e-6)
    code, same = api.step(c, s, ref, gains, eps, dt(0.0))
    assert code == 0 and np.array_equal(same["c"], c)        # ts <= 0: the state as it is
    for bad, expected in ((np.r_[s[:7], np.nan].astype(dt), 1),):
        code, out = api.control(bad, c, ref, gains, eps)
        assert code == expected and not np.any(out["u"]) and not np.any(out["rate"])
        code, out = api.step(c, bad, ref, gains, eps, dt(0.001))
        assert code == expected and np.array_equal(out["c"], c) and not np.any(out["u"])
    code, out = api.control(s, np.r_[c[:2], np.inf].astype(dt), ref, gains, eps)
    assert code == 1
    code, out = api.control(s, c, ref, gains, np.array([0.01, 0.0], dt))
    assert code == 3 and not np.any(out["u"])
    rest = np.array([0.0, 0.0, -1.0, 1.0, 0.0, 0.0, 0.0, 0.0], dt)    # det D = 0 at rest
    code, start = api.init(rest, dt(0.0))
    code, out = api.control(rest, start["c"], ref, gains, np.zeros(2, dt))
    assert code == 2 and not np.any(out["u"]) and not np.any(out["rate"])
    code, out = api.control(rest, start["c"], ref, gains, eps)   # the robust law: defined
    assert code == 0


def test_generate_refuses_the_axle_on_the_rigid_robot(tmp_path):
    robot = str(ROBOTS / "paper.toml")
    proc = run_cli("generate", "--robot", robot, "--output", "axle", "--out", str(tmp_path / "a"))
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1
    assert "unstable internal dynamics (rate 8.72 1/s" in lines[0]
    assert not (tmp_path / "a").exists() or not any((tmp_path / "a").iterdir())
    proc = run_cli("generate", "--robot", robot, "--output", "axle", "--out", str(tmp_path / "b"),
                   "--allow-unstable-internal-dynamics")
    assert proc.returncode == 0, proc.stderr
    proc = run_cli("generate", "--robot", robot, "--out", str(tmp_path / "c"))
    assert proc.returncode == 0, proc.stderr
    header = (tmp_path / "c" / "mk_controller.h").read_text()
    assert "#define MK_CONTROLLER_STATE_SIZE 3" in header and "MK_DESIGN_GAINS_F32" in header
    assert "Tracked output body_point" in header


def test_check_json_carries_internal_dynamics(tmp_path):
    proc = run_cli("check", "--robot", str(ROBOTS / "paper.toml"), "--output", "axle",
                   "--json", "-")
    assert proc.returncode == 1
    table = json.loads(proc.stdout)["internal_dynamics"]
    assert table["stable"] is False and table["unstable_rate"] == pytest.approx(8.724, abs=1e-3)
    assert table["screen"]["passed"] is False
    proc = run_cli("check", "--robot", str(ROBOTS / "paper.toml"), "--json", "-")
    assert proc.returncode == 0, proc.stderr
    table = json.loads(proc.stdout)["internal_dynamics"]
    assert table["stable"] is True and table["unstable_rate"] is None
    assert table["output"]["output"] == "body_point" and table["screen"]["passed"] is True
    assert table["relative_degree"]["degrees"] == [3, 3]


# ---- the closed loop on the rigid plant --------------------------------------------------

SCENARIOS = [("wide_ellipse", "robust", 0.05), ("narrow_ellipse", "robust", 0.03),
             ("line", "robust", 0.03), ("wide_ellipse", "original", None),
             ("narrow_ellipse", "original", None)]


@pytest.mark.parametrize("trajectory,law,after", SCENARIOS)
def test_rigid_plant_tracked_at_1_khz(rigid, trajectory, law, after):
    """The default controller of examples/robots/paper.toml, sampled at 1 kHz with the torque
    held, from the paper's start states: the targets of docs/outputs.md."""
    from mkrobot.simulation.simulate import SimulationOptions, simulate

    run = simulate(SimulationOptions(trajectory, law, sample_time=0.001), model=rigid)
    o = run.outcome
    assert o.completed and o.final_error <= 3e-3
    if after is not None:
        assert o.max_error_after <= after
        assert o.max_abs_alpha <= 0.4 and o.peak_torque <= 7.0


def test_rigid_plant_c_loop_equals_its_python_twin(rigid):
    from mkrobot.simulation.simulate import SimulationOptions, simulate

    for kwargs in ({"sample_time": 0.001}, {}, {"sample_time": 0.001, "integral": True,
                                                 "observer": True}):
        options = SimulationOptions("narrow_ellipse", "robust", t_end=1.0, **kwargs)
        c = simulate(options, model=rigid)
        twin = simulate(__import__("dataclasses").replace(options, backend="casadi"),
                        model=rigid)
        assert c.completed and twin.completed
        assert np.abs(c.states - twin.states).max() <= 1e-9
        assert np.abs(c.u - twin.u).max() <= 1e-9 * (1 + np.abs(twin.u).max())
        assert np.abs(c.xi - twin.xi).max() <= 1e-9


def test_rigid_plant_falls_with_the_axle(rigid):
    from mkrobot.simulation.simulate import SimulationOptions, simulate

    for law in ("original", "robust"):
        run = simulate(SimulationOptions("wide_ellipse", law, sample_time=0.001, output=AXLE),
                       model=rigid)
        assert not run.completed and run.t[-1] < 1.0


# ---- the body point's C under an adversary -----------------------------------------------

HERE = __import__("pathlib").Path(__file__).resolve().parent


def _build_state_fuzz(folder, generated, sanitize=False):
    from codegen.build import run_compiler

    flags = (["-O1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all"]
             if sanitize else ["-O2"])
    exe = folder / ("fuzz_state_san" if sanitize else "fuzz_state")
    run_compiler(["gcc", "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", *flags,
                  f"-I{generated}", f"-I{HERE / 'c'}", str(HERE / "c" / "fuzz_state.c"),
                  str(generated / "mk_controller_f32.c"), str(generated / "mk_controller_f64.c"),
                  "-o", str(exe), "-lm"])
    return exe


def _run_state_fuzz(exe, seed=1, calls=100_000):
    import subprocess

    proc = subprocess.run([str(exe), f"seed={seed}", f"calls={calls}"], capture_output=True,
                          text=True, timeout=600)
    violations = int(proc.stdout.split("violations")[1].split()[0])
    codes = {line.split()[1]: line.split()[4:] for line in proc.stdout.splitlines()
             if line.startswith("calls")}
    return proc, violations, codes


@pytest.mark.parametrize("sanitize", [False, True], ids=["plain", "asan-ubsan"])
def test_body_point_api_fuzz_finds_no_violation(body_api, tmp_path, sanitize):
    """1e5 adversarial calls (2e4 sanitized) of each function of both precisions, the contract
    checked on every one (tests/c/fuzz_state.c)."""
    from mkrobot.runtime.compiled import generated_for

    generated = generated_for(DerivedModel(load_robot(ROBOTS / "paper.toml")), body_api[1].output)
    exe = _build_state_fuzz(tmp_path, generated, sanitize)
    proc, violations, codes = _run_state_fuzz(exe, calls=20_000 if sanitize else 100_000)
    assert proc.returncode == 0 and violations == 0, proc.stderr
    assert "runtime error" not in proc.stderr
    rate = " ".join(codes["mk_controller_rate_f32"])
    for code in ("0:", "1:", "2:", "3:", "5:"):   # OK, non-finite, singular, eps, NULL
        assert f" {code}" in f" {rate}", rate


def test_body_point_api_fuzz_catches_a_planted_bug(body_api, tmp_path):
    """The control: a step that integrates a negative ts too (ts > -1 for ts > 0 in
    mk_controller_step_f64: the header promises ts <= 0 leaves the state as it is) is found."""
    import shutil

    from mkrobot.runtime.compiled import generated_for

    source = generated_for(DerivedModel(load_robot(ROBOTS / "paper.toml")), body_api[1].output)
    planted = tmp_path / "planted"
    shutil.copytree(source, planted)
    text = (planted / "mk_controller_f64.c").read_text()
    assert text.count("(ts > 0.0) ? (") == 3
    (planted / "mk_controller_f64.c").write_text(text.replace("(ts > 0.0) ? (", "(ts > (-1.0)) ? ("))
    proc, violations, _ = _run_state_fuzz(_build_state_fuzz(tmp_path, planted))
    assert violations > 0 and "ts <= 0 changed the state" in proc.stderr


def test_body_point_extended_law_fuzz_finds_no_violation(body_api, tmp_path):
    """tests/c/fuzz_api_ext.c on the body point's extended law (its state holds point[2]):
    the contract on 2e4 adversarial calls of each function, 2 threads bit-identical."""
    import subprocess

    from codegen.build import run_compiler
    from mkrobot.runtime.compiled import generated_for

    generated = generated_for(DerivedModel(load_robot(ROBOTS / "paper.toml")), body_api[1].output)
    exe = tmp_path / "fuzz_ext"
    run_compiler(["gcc", "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-O2",
                  "-pthread", f"-I{generated}", f"-I{HERE / 'c'}", str(HERE / "c" / "fuzz_api_ext.c"),
                  str(generated / "mk_extended_f32.c"), str(generated / "mk_extended_f64.c"),
                  "-o", str(exe), "-lm"])
    proc = subprocess.run([str(exe), "seed=3", "calls=20000", "threads=2"], capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "violations 0" in proc.stdout and "identical 1" in proc.stdout


def test_generate_refuses_a_body_point_that_fails_the_screen(tmp_path):
    """A [controller] table with the paper's slow gains and a far point with a fast filter:
    stable at nominal, unstable at corners of the box; generate names the worst corner."""
    text = (ROBOTS / "paper.toml").read_text().split("[aliases]")[0]
    robot = tmp_path / "robot.toml"
    robot.write_text(text + "\n[controller]\nrho = 0.0874\nnu = 1.0\nkappa = 1.7\n"
                            "gains = [7, 20, 20, 7, 20, 20]\n")
    proc = run_cli("generate", "--robot", str(robot), "--out", str(tmp_path / "a"))
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "fails the robustness screen" in lines[0] and "corners of +-10 % unstable" in lines[0]
    proc = run_cli("generate", "--robot", str(robot), "--out", str(tmp_path / "b"),
                   "--allow-unstable-internal-dynamics")
    assert proc.returncode == 0, proc.stderr
