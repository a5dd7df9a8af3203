"""The generated C API (generated/): correctness against CasADi, errors, compilers, symbols."""
import re
import shutil
import subprocess

import numpy as np
import pytest

from codegen.build import run_compiler
from codegen.interpret import evaluate as interpret
from mkrobot.emission.capi import SOURCES, generated_files
from mkrobot.emission.exports import reference_functions
from mkrobot.emission.generate import generate
from mkrobot.model import MKModel
from mkrobot.params import RobotParams
from mkrobot.runtime.compiled import DEFAULT_GENERATED, load_controller

GAINS = np.array([7.0, 20, 20, 7, 20, 20])
HERE = __import__("pathlib").Path(__file__).parent
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror"]
arm = pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None,
                         reason="arm-none-eabi-gcc not installed (apt: gcc-arm-none-eabi "
                                "libnewlib-arm-none-eabi)")


def sample(n=1000, seed=11, min_speed=0.05):
    """Random (s, q, ref, gains, eps) with |eta123| >= min_speed."""
    rng = np.random.default_rng(seed)
    rows = []
    while len(rows) < n:
        s = np.r_[rng.uniform(-5, 5, 4), rng.uniform(-np.pi, np.pi), rng.uniform(-1.5, 1.5, 3)]
        if abs(s[5:8].sum()) < min_speed:
            continue
        rows.append((s, rng.uniform(-5, 5), rng.uniform(-1, 1, 8),
                     GAINS * rng.uniform(0.5, 1.5, 6), rng.uniform(1e-3, 0.1, 2)))
    return rows


@pytest.fixture(scope="module")
def reference(model):
    return reference_functions(model)


def evaluate(controller, reference, law, n=1000):
    """Compiled outputs and the plain derivation's outputs in long double, per output name."""
    rows = sample(n)
    S, Q, REF, GAINS_, EPS = (np.array([r[i] for r in rows]) for i in range(5))
    EPS = EPS if law == "robust" else np.zeros_like(EPS)
    got = {k: [] for k in ("u", "qdot", "g", "D", "sdot")}
    for s, q, ref, gains, eps in zip(S, Q, REF, GAINS_, EPS):
        code, out = controller.control(s, q, ref, gains, eps)
        assert code == 0
        code_d, dec = controller.decoupling(s, q)
        code_s, dyn = controller.dynamics(s, out["u"])
        assert code_d == 0 and code_s == 0
        for key, value in (("u", out["u"]), ("qdot", out["qdot"]), ("g", dec["g"]),
                           ("D", dec["D"].ravel()), ("sdot", dyn["sdot"])):
            got[key].append(np.ravel(value).astype(float))
    got = {k: np.array(v) for k, v in got.items()}
    args = (S, Q, REF, GAINS_, EPS) if law == "robust" else (S, Q, REF, GAINS_)
    u, qdot = evaluate_long(reference[f"control_{law}"], args)
    g, D = evaluate_long(reference["decoupling"], (S, Q))
    (sdot,) = evaluate_long(reference["dynamics"], (S, got["u"]))
    return got, {"u": u, "qdot": qdot, "g": g, "D": D, "sdot": sdot}


def evaluate_long(fn, args):
    return [np.asarray(o, dtype=float) for o in interpret(fn, args, np.longdouble)]


@pytest.mark.parametrize("law", ["original", "robust"])
def test_f64_matches_casadi(reference, law):
    got, want = evaluate(load_controller("f64"), reference, law)
    for key in got:
        scale = np.abs(want[key]).max()
        np.testing.assert_allclose(got[key], want[key], rtol=1e-12, atol=1e-12 * scale,
                                   err_msg=key)


def test_long_double_reference_agrees_with_casadi(reference):
    """The interpreted reference is CasADi's own Function, only rounded more finely."""
    rows = sample(100, seed=2)
    S, Q = np.array([r[0] for r in rows]), np.array([r[1] for r in rows])
    g, D = evaluate_long(reference["decoupling"], (S, Q))
    for i in range(len(S)):
        g_c, D_c = (np.array(x).ravel() for x in reference["decoupling"](S[i], Q[i]))
        np.testing.assert_allclose(g[i], g_c, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(D[i], D_c, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("law", ["original", "robust"])
def test_f32_matches_casadi(reference, law):
    got, want = evaluate(load_controller("f32"), reference, law)
    for key in got:
        scale = np.abs(want[key]).max(axis=0)
        err = np.abs(got[key] - want[key]).max(axis=0)
        assert np.all(err <= 1e-3 * scale), (key, err / scale)


def test_generated_folder_is_what_generate_writes(tmp_path):
    out = generate(MKModel(), tmp_path / "g").paths  # the manifest included
    for path in out:
        committed = DEFAULT_GENERATED / path.name
        assert committed.is_file(), f"{committed} missing: run `mkrobot generate` and commit"
        assert path.read_bytes() == committed.read_bytes(), (
            f"generated/{path.name} is stale: run `mkrobot generate` and commit generated/")
    assert sorted(p.name for p in DEFAULT_GENERATED.iterdir()) == sorted(p.name for p in out)


def test_other_params_give_other_consistent_code(tmp_path):
    params = RobotParams(R=0.3, mc=9.0, l=0.2, k1=0.1)
    generate(MKModel(params), tmp_path / "g")
    paper = generated_files(MKModel())
    assert (tmp_path / "g" / "mk_controller_f64.c").read_text() != paper["mk_controller_f64.c"]
    assert "R = 0.3" in (tmp_path / "g" / "mk_controller.h").read_text()
    controller = load_controller("f64", tmp_path / "g")
    ref = reference_functions(MKModel(params))
    for s, q, r, gains, eps in sample(50, seed=4):
        _, out = controller.control(s, q, r, gains, eps)
        u, _ = ref["control_robust"](s, q, r, gains, eps)
        np.testing.assert_allclose(out["u"], np.array(u).ravel(), rtol=1e-11,
                                   atol=1e-11 * np.abs(np.array(u)).max())


def test_failed_generation_leaves_folder_as_it_was(tmp_path, monkeypatch):
    from codegen.build import BuildError
    import mkrobot.emission.generate as gen
    out = tmp_path / "g"
    generate(MKModel(), out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def broken(folder):
        raise BuildError("simulated compiler failure")
    monkeypatch.setattr(gen, "syntax_check", broken)
    with pytest.raises(BuildError):
        gen.generate(MKModel(RobotParams(R=0.5)), out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["g"]


@pytest.mark.parametrize("name", SOURCES)
def test_strict_warnings(tmp_path, name):
    extra = ["-Wfloat-conversion", "-Wdouble-promotion"] if "f32" in name else []
    for opt in ("-O0", "-O2"):
        run_compiler(["gcc", *STRICT, *extra, opt, f"-I{DEFAULT_GENERATED}", "-c",
                      str(DEFAULT_GENERATED / name), "-o", str(tmp_path / "x.o")])


def test_only_prefixed_symbols_exported(tmp_path):
    for name in SOURCES:
        obj = tmp_path / (name + ".o")
        run_compiler(["gcc", *STRICT, "-O2", f"-I{DEFAULT_GENERATED}", "-c",
                      str(DEFAULT_GENERATED / name), "-o", str(obj)])
        out = subprocess.run(["nm", "-g", "--defined-only", str(obj)], capture_output=True,
                             text=True, check=True).stdout
        symbols = [line.split()[-1] for line in out.splitlines() if line.strip()]
        assert symbols and all(sym.startswith("mk_") for sym in symbols), symbols
        assert not re.search(r"\bmalloc|calloc|free\b", (DEFAULT_GENERATED / name).read_text())


def test_sanitizers_report_nothing(tmp_path):
    exe = tmp_path / "exercise"
    run_compiler(["gcc", *STRICT, "-O1", "-g", "-fsanitize=address,undefined",
                  "-fno-sanitize-recover=all", f"-I{DEFAULT_GENERATED}",
                  str(HERE / "c" / "api_exercise.c"),
                  *[str(DEFAULT_GENERATED / s) for s in SOURCES], "-o", str(exe), "-lm"])
    proc = subprocess.run([str(exe)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "runtime error" not in proc.stderr and "AddressSanitizer" not in proc.stderr
    assert "failures=0" in proc.stdout


FORBIDDEN = re.compile(r"\b(__aeabi_d\w+|__aeabi_f2d|__aeabi_l2d|__aeabi_i2d|"
                       r"(?:sin|cos|tan|sqrt|exp|log|pow|atan2|fabs|floor)|__ieee754_\w+(?<!f))$")


@arm
@pytest.mark.parametrize("opt", ["-O0", "-O2"])
def test_f32_on_cortex_m4f_has_no_double_code(tmp_path, opt):
    cpu = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]
    obj = tmp_path / "api.o"
    run_compiler(["arm-none-eabi-gcc", *cpu, *STRICT, "-Wfloat-conversion", opt,
                  f"-I{DEFAULT_GENERATED}", "-c", str(DEFAULT_GENERATED / "mk_controller_f32.c"),
                  "-o", str(obj)])
    undefined = subprocess.run(["arm-none-eabi-nm", "-u", str(obj)], capture_output=True,
                               text=True, check=True).stdout.split()
    assert not [u for u in undefined if FORBIDDEN.match(u)], undefined
    elf = tmp_path / "image.elf"
    run_compiler(["arm-none-eabi-gcc", *cpu, opt, f"-I{DEFAULT_GENERATED}",
                  str(HERE / "c" / "arm_link.c"), str(obj), "--specs=nosys.specs",
                  "-o", str(elf), "-lm"])
    linked = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True,
                            check=True).stdout
    names = [line.split()[-1] for line in linked.splitlines() if line.strip()]
    bad = [n for n in names if FORBIDDEN.match(n)]
    assert not bad, f"double-precision routines linked in: {bad}"
    assert "sinf" in names and "cosf" in names


def nan_cases():
    s = np.array([0.1, 0.2, -1, 1, 0.3, 0.05, 0.07, 0.02])
    return s


@pytest.mark.parametrize("precision", ["f64", "f32"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_input_gives_code_1_and_zeros(precision, bad):
    c = load_controller(precision)
    s = nan_cases()
    for i in range(8):
        t = s.copy()
        t[i] = bad
        code, out = c.control(t, 0.1, np.zeros(8), GAINS, [0.01, 0.01])
        assert code == 1 and not np.any(out["u"]) and out["qdot"] == 0
        code, out = c.decoupling(t, 0.1)
        assert code == 1 and not np.any(out["g"]) and not np.any(out["D"])
        code, out = c.dynamics(t, [0.1, 0.2])
        assert code == 1 and not np.any(out["sdot"])
    for arg, size in (("q", 1), ("ref", 8), ("gains", 6), ("eps", 2)):
        for i in range(size):
            for eps in ([0.01, 0.01], [0.0, 0.0]):
                args = dict(s=s, q=0.1, ref=np.zeros(8), gains=GAINS.copy(), eps=np.array(eps))
                if arg == "q":
                    args["q"] = bad
                else:
                    args[arg] = args[arg].astype(float)
                    args[arg][i] = bad
                code, out = c.control(**args)
                assert code == 1 and not np.any(out["u"]) and out["qdot"] == 0, (arg, i, eps)
    for i in range(2):
        u = np.array([0.1, 0.2])
        u[i] = bad
        code, out = c.dynamics(s, u)
        assert code == 1 and not np.any(out["sdot"])


@pytest.mark.parametrize("precision", ["f64", "f32"])
def test_singular_and_eps_errors(precision):
    c = load_controller(precision)
    s = nan_cases()
    stalled = s.copy()
    stalled[5:8] = [0.3, -0.3, 0.0]
    code, out = c.control(stalled, 0.1, np.zeros(8), GAINS, [0, 0])
    assert code == 2 and not np.any(out["u"]) and out["qdot"] == 0
    code, out = c.control(stalled, 0.1, np.zeros(8), GAINS, [0.01, 0.01])
    assert code == 0 and np.all(np.isfinite(out["u"])) and np.any(out["u"])
    for eps in ([-0.01, 0.01], [0.01, -1e-9], [0.0, 0.01], [0.01, 0.0]):
        code, out = c.control(s, 0.1, np.zeros(8), GAINS, eps)
        assert code == 3 and not np.any(out["u"]) and out["qdot"] == 0, eps


def test_overflow_gives_code_4_and_zeros():
    c = load_controller("f32")
    s = nan_cases()
    s[5:8] = [3e18, 3e18, 3e18]
    code, out = c.control(s, 0.1, np.zeros(8), GAINS, [0.01, 0.01])
    assert code == 4 and not np.any(out["u"]) and out["qdot"] == 0
    s[5:8] = [1e30, -1e30, 1e30]
    code, out = c.dynamics(s, [0.1, 0.2])
    assert code == 4 and not np.any(out["sdot"])


def test_structured_emission_follows_a_changed_model():
    """A model whose N differs from the paper's: the collected form is not used, and the
    emitted kernels still match that model's plain derivation."""
    import casadi as ca

    from mkrobot.emission.exports import exported_kernels
    from mkrobot.emission.structured import coriolis_split

    class ExtraDrag(MKModel):
        def coriolis(self, alpha, eta):
            return super().coriolis(alpha, eta) + ca.vertcat(0.3 * eta[2], 0, 0.1 * eta[0])

    model = ExtraDrag()
    a, e = ca.SX.sym("a"), ca.SX.sym("e", 3)
    split = ca.Function("f", [a, e], [ca.vertcat(*coriolis_split(model, a, e))])
    n = model.coriolis(a, e)
    own = ca.Function("g", [a, e], [ca.vertcat(n[0] + n[1], n[0] - n[1], n[2])])
    np.testing.assert_allclose(np.array(split(0.4, [0.1, 0.2, 0.3])),
                               np.array(own(0.4, [0.1, 0.2, 0.3])), rtol=1e-14)
    kernels = {k.name: k.function for k in exported_kernels(model)}
    ref = reference_functions(model)
    for s, q, r, gains, eps in sample(30, seed=8):
        for got, want in zip(kernels["control_robust"](s, q, r, gains, eps),
                             ref["control_robust"](s, q, r, gains, eps)):
            np.testing.assert_allclose(np.array(got), np.array(want), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(np.array(kernels["dynamics"](s, [0.1, 0.2])),
                                   np.array(ref["dynamics"](s, [0.1, 0.2])), rtol=1e-12,
                                   atol=1e-12)
