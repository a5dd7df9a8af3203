"""The generated C API (generated/): correctness against CasADi, errors, compilers, symbols."""
import re
import shutil
import subprocess

import numpy as np
import pytest

from codegen.build import run_compiler
from codegen.interpret import evaluate as interpret
from codegen.rounding import RoundingModel, error_bound
from mkrobot.emission.capi import (SOURCES, UNIT_ROUNDOFF, generated_files, input_map_tolerances,
                                   rounding_model)
from mkrobot.emission.exports import exported_kernels, reference_functions
from mkrobot.emission.fused import SOURCE as FUSED_SOURCE
from mkrobot.emission.singularity import (band_half_width, denominator_function,
                                          refuses_q_zero, singular_angles)
from mkrobot.emission.generate import generate
from mkrobot.model import MKModel
from mkrobot.model.lateral import LateralOffsetModel
from mkrobot.params import RobotParams
from mkrobot.runtime.compiled import DEFAULT_GENERATED, load_controller

GAINS = np.array([7.0, 20, 20, 7, 20, 20])
HERE = __import__("pathlib").Path(__file__).parent
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror"]
DTYPE = {"f64": np.float64, "f32": np.float32}
U_LONG = float(np.finfo(np.longdouble).eps / 2)
MK_ERR_INPUT_MAP_SINGULAR = 6
arm = pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None,
                         reason="arm-none-eabi-gcc not installed (apt: gcc-arm-none-eabi "
                                "libnewlib-arm-none-eabi)")


def sample(n=1000, seed=11, min_speed=0.05, precision="f64"):
    """Random (s, q, ref, gains, eps) with |eta123| >= min_speed, each value exactly
    representable in ``precision``."""
    rng = np.random.default_rng(seed)
    real = DTYPE[precision]
    rows = []
    while len(rows) < n:
        s = np.r_[rng.uniform(-5, 5, 4), rng.uniform(-np.pi, np.pi), rng.uniform(-1.5, 1.5, 3)]
        if abs(s[5:8].sum()) < min_speed:
            continue
        row = (s, rng.uniform(-5, 5), rng.uniform(-1, 1, 8), GAINS * rng.uniform(0.5, 1.5, 6),
               rng.uniform(1e-3, 0.1, 2))
        rows.append(tuple(np.asarray(x, dtype=real).astype(float) for x in row))
    return rows


@pytest.fixture(scope="module")
def reference(model):
    return reference_functions(model)


@pytest.fixture(scope="module")
def kernels(model):
    return {k.name: k.function for k in exported_kernels(model)}


def rounding_bound(kernel, ref_fn, args, precision):
    """First-order rounding-error bound of the emitted kernel in ``precision`` plus that of
    the long-double reference (whose literals are doubles), per output."""
    emitted = error_bound(kernel, args, UNIT_ROUNDOFF[precision], rounding_model(precision))
    reference = error_bound(ref_fn, args, U_LONG,
                            RoundingModel(constant=UNIT_ROUNDOFF["f64"] / U_LONG),
                            as_emitted=False)
    return [e + r for e, r in zip(emitted, reference)]


def accuracy(controller, reference, kernels, law, rows, model=MKModel()):
    """``|C - reference| / bound`` per output name over ``rows`` (the reference: the plain
    derivation in long double; the bound: :func:`rounding_bound`), the number of states
    refused with MK_ERR_INPUT_MAP_SINGULAR (checked against the guard's tolerance), and
    ``(|C - reference|, reference)`` per output name."""
    precision = controller.precision
    S, Q, REF, GAINS_, EPS = (np.array([r[i] for r in rows]) for i in range(5))
    EPS = EPS if law == "robust" else np.zeros_like(EPS)
    n = len(rows)
    got = {"u": np.zeros((n, 2)), "qdot": np.zeros((n, 1)), "g": np.zeros((n, 2)),
           "D": np.zeros((n, 4)), "sdot": np.zeros((n, 8))}
    codes = np.zeros((n, 3), dtype=int)
    for i in range(n):
        codes[i, 0], out = controller.control(S[i], Q[i], REF[i], GAINS_[i], EPS[i])
        codes[i, 1], dec = controller.decoupling(S[i], Q[i])
        codes[i, 2], dyn = controller.dynamics(S[i], out["u"])
        got["u"][i], got["qdot"][i], got["g"][i] = out["u"], out["qdot"], dec["g"]
        got["D"][i], got["sdot"][i] = dec["D"].ravel(), dyn["sdot"]
    refused = codes[:, 0] == MK_ERR_INPUT_MAP_SINGULAR
    assert np.array_equal(refused, codes[:, 1] == MK_ERR_INPUT_MAP_SINGULAR)
    assert np.all(codes[~refused] == 0), np.unique(codes, axis=0)
    check_guard(model, S[:, 4], refused, precision)
    keep = ~refused
    args = (S, Q, REF, GAINS_, EPS) if law == "robust" else (S, Q, REF, GAINS_)
    args = tuple(a[keep] for a in args)
    pairs = ((("u", "qdot"), f"control_{law}", args), (("g", "D"), "decoupling", args[:2]),
             (("sdot",), "dynamics", (S[keep], got["u"][keep])))
    ratios, errors = {}, {}
    for names, kernel, kernel_args in pairs:
        want = interpret(reference[kernel], kernel_args, np.longdouble)
        bound = rounding_bound(kernels[kernel], reference[kernel], kernel_args, precision)
        for name, w, b in zip(names, want, bound):
            w = np.asarray(w, dtype=float)
            err = np.abs(got[name][keep] - w)
            ratios[name] = np.where(err > 0, err / np.where(b > 0, b, np.inf), 0.0)
            errors[name] = (err, w)
    return ratios, int(refused.sum()), errors


def check_guard(model, alpha, refused, precision):
    """Refused exactly where |den| < MK_INPUT_MAP_TOL, up to the rounding of den."""
    den = denominator_function(model)
    exact = np.abs(np.asarray(interpret(den, [alpha], np.longdouble)[0], dtype=float).ravel())
    slack = error_bound(den, [alpha], UNIT_ROUNDOFF[precision], rounding_model(precision))[0].ravel()
    tol = input_map_tolerances(model)[precision]
    assert np.all(exact[refused] < tol + slack[refused])
    assert np.all(exact[~refused] >= tol - slack[~refused])


@pytest.mark.parametrize("precision", ["f64", "f32"])
@pytest.mark.parametrize("law", ["original", "robust"])
def test_matches_reference_within_rounding_bound(reference, kernels, precision, law):
    """Every output within its first-order rounding bound of the plain derivation in long
    double (tools/accuracy_sweep.py runs the same check over many seeds)."""
    ratios, _, _ = accuracy(load_controller(precision=precision), reference, kernels, law,
                            sample(3000, seed=11, precision=precision))
    worst = {name: float(r.max()) for name, r in ratios.items()}
    assert all(w <= 1.0 for w in worst.values()), worst


@pytest.mark.parametrize("precision,literal,changed", [
    ("f64", "0.5644444444444444", "0.5644444444445"), ("f32", "0.5644444f", "0.56445f")])
def test_accuracy_check_catches_a_wrong_constant(tmp_path, reference, kernels, precision,
                                                 literal, changed):
    """The bound is tight enough to flag the heading's constant R / 2d off by 1e-13 (f64) or
    1e-5 (f32) relative."""
    generate(MKModel(), tmp_path / "g")
    path = tmp_path / "g" / f"mk_controller_{precision}.c"
    text = path.read_text()
    assert literal in text
    path.write_text(text.replace(literal, changed))
    ratios, _, _ = accuracy(load_controller(tmp_path / "g", precision), reference, kernels,
                            "robust", sample(200, seed=3, precision=precision))
    assert ratios["u"].max() > 10 and ratios["sdot"].max() > 10


def test_long_double_reference_agrees_with_casadi(reference):
    """The interpreted reference is CasADi's own Function, only rounded more finely."""
    rows = sample(100, seed=2)
    S, Q = np.array([r[0] for r in rows]), np.array([r[1] for r in rows])
    g, D = (np.asarray(x, dtype=float) for x in interpret(reference["decoupling"], (S, Q)))
    for i in range(len(S)):
        g_c, D_c = (np.array(x).ravel() for x in reference["decoupling"](S[i], Q[i]))
        np.testing.assert_allclose(g[i], g_c, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(D[i], D_c, rtol=1e-10, atol=1e-12)


def ulp_walk(center, precision, steps=2000):
    """The ``2 steps + 1`` adjacent values of ``precision`` centred on ``center``."""
    real = DTYPE[precision]
    integer = np.int64 if real is np.float64 else np.int32
    bits = np.array([center], dtype=real).view(integer)
    return (bits + np.arange(-steps, steps + 1, dtype=integer)).view(real).astype(float)


WALK_STATE = np.array([0.1, -0.2, 0.3, -0.1, 2.0857977518363855, 0.5, 0.4, 0.3])


@pytest.mark.parametrize("precision", ["f64", "f32"])
def test_no_false_error_across_the_singular_angles(reference, kernels, precision):
    """Issue: mk_dynamics returned code 4 at alpha* (a removable 0/0 in the emitted M^-1).
    Walking 2000 ulp either side of each alpha* (and the reported state), the dynamics, and the
    decoupling and control at q = 0, return MK_OK within the rounding bound of the reference."""
    controller = load_controller(precision=precision)
    angles = (*singular_angles(MKModel()), WALK_STATE[4])
    alpha = np.concatenate([ulp_walk(a, precision) for a in angles])
    S = np.tile(WALK_STATE, (len(alpha), 1))
    S[:, 4] = alpha
    S = S.astype(DTYPE[precision]).astype(float)
    zero, U = np.zeros(len(S)), np.ones((len(S), 2))
    ref, gains, eps = np.zeros(8), GAINS, np.array([0.01, 0.01])
    calls = {
        "dynamics": ((S, U), lambda i: controller.dynamics(S[i], U[i])),
        "decoupling": ((S, zero), lambda i: controller.decoupling(S[i], 0.0)),
        "control_robust": ((S, zero, np.tile(ref, (len(S), 1)), np.tile(gains, (len(S), 1)),
                            np.tile(eps, (len(S), 1))),
                           lambda i: controller.control(S[i], 0.0, ref, gains, eps)),
    }
    every = slice(None, None, 4)      # the bounds on every 4th point, the rest by continuity
    for name, (args, call) in calls.items():
        results = [call(i) for i in range(len(S))]
        assert {code for code, _ in results} == {0}, name
        got = [np.array([np.ravel(out[k]) for _, out in results]) for k in results[0][1]]
        want = [np.asarray(w, dtype=float) for w in interpret(reference[name], args, np.longdouble)]
        bound = rounding_bound(kernels[name], reference[name], tuple(a[every] for a in args),
                               precision)
        for g, w, b in zip(got, want, bound):
            # the plain derivation has 0 * inf at q = 0 where den rounds to 0
            finite = np.all(np.isfinite(w[every]) & np.isfinite(b), axis=1)
            assert finite.mean() > 0.99, name
            assert np.all(np.abs(g[every] - w[every])[finite] <= b[finite]), name
            steps = np.abs(np.diff(w[np.all(np.isfinite(w), axis=1)], axis=0)).max(axis=0)
            assert np.all(np.abs(np.diff(g, axis=0)).max(axis=0)
                          <= 4 * b[finite].max(axis=0) + steps), name


@pytest.mark.parametrize("precision", ["f64", "f32"])
@pytest.mark.parametrize("law", ["original", "robust"])
def test_input_map_guard_band(reference, kernels, precision, law):
    """Within 3 band half-widths of alpha*: MK_ERR_INPUT_MAP_SINGULAR exactly where
    |den| < MK_INPUT_MAP_TOL (up to its rounding), MK_OK within the rounding bound
    elsewhere; eps does not change it."""
    model = MKModel()
    width = band_half_width(model, input_map_tolerances(model)[precision])
    rng = np.random.default_rng(5)
    angles = singular_angles(model)
    rows = []
    for s, q, r, gains, eps in sample(600, seed=5, precision=precision):
        s = s.copy()
        s[4] = rng.choice(angles) + rng.uniform(-3, 3) * width
        rows.append(tuple(np.asarray(x, dtype=DTYPE[precision]).astype(float)
                          for x in (s, q, r, gains, eps)))
    ratios, refused, _ = accuracy(load_controller(precision=precision), reference, kernels, law, rows)
    assert 0.2 * len(rows) < refused < 0.5 * len(rows)
    assert max(r.max() for r in ratios.values()) <= 1.0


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
    model = MKModel(params)
    generate(model, tmp_path / "g")
    paper = generated_files(MKModel())
    assert (tmp_path / "g" / "mk_controller_f64.c").read_text() != paper["mk_controller_f64.c"]
    assert "R = 0.3" in (tmp_path / "g" / "mk_controller.h").read_text()
    kernels = {k.name: k.function for k in exported_kernels(model)}
    for precision in ("f64", "f32"):
        ratios, _, _ = accuracy(load_controller(tmp_path / "g", precision),
                                reference_functions(model), kernels, "robust",
                                sample(300, seed=4, precision=precision), model)
        assert max(r.max() for r in ratios.values()) <= 1.0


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


#: Beyond STRICT: each source compiles warning-free (-Werror) under each of these.
WARNING_SETS = {
    "gcc": ["-Wfloat-equal", "-Wconversion", "-Wshadow", "-Wundef", "-Wcast-qual"],
    "clang": ["-Weverything"],
}
F32_WARNINGS = ["-Wfloat-conversion", "-Wdouble-promotion"]
clang = pytest.mark.skipif(shutil.which("clang") is None,
                           reason="clang not installed (apt: clang; tools/setup.sh installs it)")


ALL_SOURCES = (*SOURCES, FUSED_SOURCE)


@pytest.mark.parametrize("compiler", ["gcc", pytest.param("clang", marks=clang)])
@pytest.mark.parametrize("name", ALL_SOURCES)
def test_strict_warnings(tmp_path, name, compiler):
    extra = WARNING_SETS[compiler] + (F32_WARNINGS if "f32" in name else [])
    for opt in ("-O0", "-O2"):
        run_compiler([compiler, *STRICT, *extra, opt, f"-I{DEFAULT_GENERATED}", "-c",
                      str(DEFAULT_GENERATED / name), "-o", str(tmp_path / "x.o")])


@pytest.mark.parametrize("compiler", ["gcc", pytest.param("clang", marks=clang)])
@pytest.mark.parametrize("flag", ["-ffast-math", "-ffinite-math-only"])
@pytest.mark.parametrize("name", ALL_SOURCES)
def test_fast_math_is_refused(tmp_path, name, compiler, flag):
    """Under -ffast-math the compilers delete the NaN checks (NaN returned with MK_OK); the
    sources refuse to compile, saying why."""
    proc = subprocess.run([compiler, "-std=c99", "-O2", flag, f"-I{DEFAULT_GENERATED}", "-c",
                           str(DEFAULT_GENERATED / name), "-o", str(tmp_path / "x.o")],
                          capture_output=True, text=True)
    assert proc.returncode != 0 and not (tmp_path / "x.o").exists()
    assert "do not compile with -ffast-math or -ffinite-math-only" in proc.stderr
    assert "NaN or infinite" in proc.stderr


def test_only_prefixed_symbols_exported(tmp_path):
    for name in ALL_SOURCES:
        obj = tmp_path / (name + ".o")
        run_compiler(["gcc", *STRICT, "-O2", f"-I{DEFAULT_GENERATED}", "-c",
                      str(DEFAULT_GENERATED / name), "-o", str(obj)])
        out = subprocess.run(["nm", "-g", "--defined-only", str(obj)], capture_output=True,
                             text=True, check=True).stdout
        symbols = [line.split()[-1] for line in out.splitlines() if line.strip()]
        assert symbols and all(sym.startswith("mk_") for sym in symbols), symbols
        assert not re.search(r"\bmalloc|calloc|free\b", (DEFAULT_GENERATED / name).read_text())


FUZZ_CALLS = 100_000


def build_fuzz(folder, generated=DEFAULT_GENERATED, sanitize=False, strict=True):
    """tests/c/fuzz_api.c linked with ``generated``, plainly (-O2) or with ASan + UBSan."""
    flags = (["-O1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all"]
             if sanitize else ["-O2" if strict else "-O1"])
    exe = folder / ("fuzz_sanitized" if sanitize else "fuzz")
    run_compiler(["gcc", *(STRICT if strict else ["-std=c99"]), *flags, "-pthread", f"-I{generated}",
                  str(HERE / "c" / "fuzz_api.c"), *[str(generated / s) for s in SOURCES],
                  "-o", str(exe), "-lm"])
    return exe


def run_fuzz(exe, calls=FUZZ_CALLS, threads=4, seed=1, model=MKModel()):
    """Run the harness with the model's singular angles and guard bands; its report parsed."""
    tolerances = input_map_tolerances(model)
    angles = ",".join(repr(a) for a in singular_angles(model))
    bands = [f"band_{p}={band_half_width(model, tolerances[p])!r}" for p in ("f64", "f32")]
    guard = "guard=any" if refuses_q_zero(model) else "guard=q"
    proc = subprocess.run([str(exe), f"seed={seed}", f"calls={calls}", f"threads={threads}",
                           f"alpha={angles}", *bands, guard], capture_output=True, text=True,
                          timeout=600)
    report = {"returncode": proc.returncode, "stderr": proc.stderr, "calls": {}, "codes": {}}
    for line in proc.stdout.splitlines():
        words = line.split()
        if words[0] == "calls":
            report["calls"][words[1]] = int(words[2])
            report["codes"][words[1]] = {int(c): int(n) for c, n in
                                         (w.split(":") for w in words[4:])}
        elif words[0] == "violations":
            report["violations"] = int(words[1])
        elif words[0] == "threads":
            report["identical"] = words[3] == "1"
    return report


@pytest.mark.parametrize("sanitize", [False, True], ids=["plain", "asan-ubsan"])
def test_fuzz_harness_finds_no_violation(tmp_path, sanitize):
    """1e5 adversarial calls per function and precision (plus as many with a NULL pointer),
    the contract checked on every one; four threads give the single-threaded results."""
    report = run_fuzz(build_fuzz(tmp_path, sanitize=sanitize))
    assert report["returncode"] == 0, report["stderr"]
    assert "runtime error" not in report["stderr"] and "Sanitizer" not in report["stderr"]
    assert report["violations"] == 0 and report["identical"]
    assert len(report["calls"]) == 6 and min(report["calls"].values()) >= FUZZ_CALLS
    for name, codes in report["codes"].items():
        documented = {"decoupling": {0, 1, 4, 6}, "control": {0, 1, 2, 3, 4, 6},
                      "dynamics": {0, 1, 4}}[name.split("_")[1]]
        assert {c for c, n in codes.items() if n} == documented, (name, codes)   # all reached
        assert codes[0] > 0.3 * FUZZ_CALLS, (name, codes)


#: Breakages of the generated C (source, old text, new text) and the report each must cause.
BREAKAGES = {
    "guard removed": ("f64", "if (((den < MK_INPUT_MAP_TOL_F64) && (den > -MK_INPUT_MAP_TOL_F64)) "
                      "&& ((q < 0.0) || (q > 0.0))) {", "if (0) {",
                      "not refused inside the guard band"),
    "error path leaves outputs": ("f32", "      u[0] = 0.0f;\n      u[1] = 0.0f;\n", "",
                                  "an error left a nonzero output"),
    "non-finite input misclassified": ("f64", "      code = MK_ERR_NONFINITE_INPUT;\n",
                                       "      /* misclassified */\n",
                                       "non-finite input misreported"),
    "an input written": ("f32", "    mk_kernel_dynamics_f32(s, u, sdot);\n",
                         "    mk_kernel_dynamics_f32(s, u, sdot);\n    ((float *)s)[0] = sdot[0];\n",
                         "an input was written"),
    "NULL misreported": ("f64", "if ((s == NULL) || (g == NULL) || (D == NULL)) {\n"
                         "    code = MK_ERR_NULL;",
                         "if ((s == NULL) || (g == NULL) || (D == NULL)) {\n"
                         "    code = MK_OK;", "a NULL pointer not reported"),
    "global state": ("f64", "    mk_kernel_control_robust_f64(s, &q, ref, gains, eps, u, qdot, &den);\n",
                     "    mk_kernel_control_robust_f64(s, &q, ref, gains, eps, u, qdot, &den);\n"
                     "    u[0] = (++mk_state % 2) ? nextafter(u[0], 1e300) : u[0];\n",
                     "differs from the single-threaded run"),
}


@pytest.mark.parametrize("breakage", BREAKAGES)
def test_fuzz_harness_catches_a_broken_api(tmp_path, breakage):
    precision, old, new, message = BREAKAGES[breakage]
    shutil.copytree(DEFAULT_GENERATED, tmp_path / "g")
    path = tmp_path / "g" / f"mk_controller_{precision}.c"
    text = path.read_text()
    assert old in text
    text = text.replace(old, new)
    if breakage == "global state":
        text = text.replace("int mk_control_f64(", "static unsigned long mk_state;\n"
                            "int mk_control_f64(")
    path.write_text(text)
    report = run_fuzz(build_fuzz(tmp_path, tmp_path / "g", strict=False), calls=20000,
                      threads=4 if breakage == "global state" else 0)
    assert report["returncode"] == 1, report
    assert message in report["stderr"], report["stderr"][:500]


FORBIDDEN = re.compile(r"\b(__aeabi_d\w+|__aeabi_f2d|__aeabi_l2d|__aeabi_i2d|"
                       r"(?:sin|cos|tan|sqrt|exp|log|pow|atan2|fabs|floor)|__ieee754_\w+(?<!f))$")


def _m4f_object(folder, source, opt):
    cpu = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]
    obj = folder / "api.o"
    run_compiler(["arm-none-eabi-gcc", *cpu, *STRICT, "-Wfloat-conversion", opt,
                  f"-I{DEFAULT_GENERATED}", "-c", str(source), "-o", str(obj)])
    listing = subprocess.run(["arm-none-eabi-nm", "-u", str(obj)], capture_output=True,
                             text=True, check=True).stdout
    undefined = [line.split()[-1] for line in listing.splitlines() if line.strip()]
    return cpu, obj, undefined


@arm
@pytest.mark.parametrize("opt", ["-O0", "-O2"])
def test_f32_on_cortex_m4f_has_no_double_code_and_no_libm(tmp_path, opt):
    """The f32 file needs nothing from outside: no libm (its sincos is emitted), no double
    routines; it links into an image without -lm."""
    cpu, obj, undefined = _m4f_object(tmp_path, DEFAULT_GENERATED / "mk_controller_f32.c", opt)
    assert undefined == [], undefined
    elf = tmp_path / "image.elf"
    run_compiler(["arm-none-eabi-gcc", *cpu, opt, f"-I{DEFAULT_GENERATED}",
                  str(HERE / "c" / "arm_link.c"), str(obj), "--specs=nosys.specs",
                  "-o", str(elf)])
    linked = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True,
                            check=True).stdout
    names = [line.split()[-1] for line in linked.splitlines() if line.strip()]
    bad = [n for n in names if FORBIDDEN.match(n) or n in ("sinf", "cosf", "sincosf")]
    assert not bad, f"libm or double-precision routines linked in: {bad}"


@arm
@pytest.mark.parametrize("opt", ["-O0", "-O2"])
def test_f32_extended_law_needs_only_float_libm(tmp_path, opt):
    """The extended law's f32 file (its own translation unit) needs libm's float expf and
    fmaxf and nothing else: no sinf/cosf (its sincos is emitted), no double routines."""
    cpu, obj, undefined = _m4f_object(tmp_path, DEFAULT_GENERATED / "mk_extended_f32.c", opt)
    assert set(undefined) <= {"expf", "fmaxf"}, undefined
    assert not [n for n in undefined if FORBIDDEN.match(n)], undefined


@arm
def test_the_m4f_check_sees_a_libm_call(tmp_path):
    """The control for the test above: one sinf call in the f32 file is an undefined symbol."""
    text = (DEFAULT_GENERATED / "mk_controller_f32.c").read_text()
    call = "    mk_kernel_dynamics_f32(s, u, sdot);\n"
    assert call in text
    broken = tmp_path / "mk_controller_f32.c"
    broken.write_text("float sinf(float);\n" + text.replace(
        call, call + "    sdot[0] = sdot[0] + sinf(s[0]);\n"))
    _, _, undefined = _m4f_object(tmp_path, broken, "-O2")
    assert "sinf" in undefined


def nan_cases():
    s = np.array([0.1, 0.2, -1, 1, 0.3, 0.05, 0.07, 0.02])
    return s


@pytest.mark.parametrize("precision", ["f64", "f32"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_input_gives_code_1_and_zeros(precision, bad):
    c = load_controller(precision=precision)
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
    c = load_controller(precision=precision)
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
    c = load_controller(precision="f32")
    s = nan_cases()
    s[5:8] = [3e18, 3e18, 3e18]
    code, out = c.control(s, 0.1, np.zeros(8), GAINS, [0.01, 0.01])
    assert code == 4 and not np.any(out["u"]) and out["qdot"] == 0
    s[5:8] = [1e30, -1e30, 1e30]
    code, out = c.dynamics(s, [0.1, 0.2])
    assert code == 4 and not np.any(out["sdot"])


def test_emission_follows_a_changed_model():
    """A model whose N differs from the paper's by terms of no structure the passes know: the
    emitted kernels match that model's plain derivation, not the paper's."""
    import casadi as ca

    class ExtraDrag(MKModel):
        def coriolis(self, alpha, eta):
            return super().coriolis(alpha, eta) + ca.vertcat(0.3 * eta[2], 0, 0.1 * eta[0])

    model = ExtraDrag()
    kernels = {k.name: k.function for k in exported_kernels(model)}
    ref, paper = reference_functions(model), reference_functions(MKModel())
    for s, q, r, gains, eps in sample(30, seed=8):
        for got, want, other in zip(kernels["control_robust"](s, q, r, gains, eps),
                                    ref["control_robust"](s, q, r, gains, eps),
                                    paper["control_robust"](s, q, r, gains, eps)):
            np.testing.assert_allclose(np.array(got), np.array(want), rtol=1e-9, atol=1e-9)
            assert np.max(np.abs(np.array(want) - np.array(other))) > 1e-6
        np.testing.assert_allclose(np.array(kernels["dynamics"](s, [0.1, 0.2])),
                                   np.array(ref["dynamics"](s, [0.1, 0.2])), rtol=1e-12,
                                   atol=1e-12)


# ------------------------------------------------------------ a robot without M's symmetry
# LateralOffsetModel: M11 != M22 and M13 != M23, so both columns of the input map divide by
# den, and the guard refuses near alpha* whatever q is (the header says which).

@pytest.fixture(scope="module")
def lateral(tmp_path_factory):
    """(model, generated folder, reference, kernels) of the broken-symmetry model."""
    model = LateralOffsetModel()
    folder = tmp_path_factory.mktemp("lateral") / "g"
    generate(model, folder)
    return (model, folder, reference_functions(model),
            {k.name: k.function for k in exported_kernels(model)})


def test_broken_symmetry_header_states_its_guard(lateral):
    model, folder, _, _ = lateral
    text = (folder / "mk_controller.h").read_text()
    assert refuses_q_zero(model) and not refuses_q_zero(MKModel())
    assert "both columns of G divide by den" in text and "offset_mass = 0.5" in text
    assert "only G's q column divides by den" in (DEFAULT_GENERATED / "mk_controller.h").read_text()
    source = (folder / "mk_controller_f64.c").read_text()
    assert "if (((den < MK_INPUT_MAP_TOL_F64) && (den > -MK_INPUT_MAP_TOL_F64))) {" in source


@pytest.mark.parametrize("precision", ["f64", "f32"])
@pytest.mark.parametrize("law", ["original", "robust"])
def test_broken_symmetry_matches_reference_within_rounding_bound(lateral, precision, law):
    """The rounding-bound round trip of the paper's C, for the broken-symmetry model's C."""
    model, folder, reference, kernels = lateral
    ratios, _, _ = accuracy(load_controller(folder, precision), reference, kernels, law,
                            sample(2000, seed=11, precision=precision), model)
    worst = {name: float(r.max()) for name, r in ratios.items()}
    assert all(w <= 1.0 for w in worst.values()), worst


@pytest.mark.parametrize("precision", ["f64", "f32"])
def test_broken_symmetry_guard_band_refuses_q_zero_too(lateral, precision):
    """Within 3 band half-widths of alpha*, with q = 0 and q != 0: refused exactly where
    |den| < MK_INPUT_MAP_TOL, MK_OK within the rounding bound elsewhere (the paper's model
    accepts q = 0 there: test_no_false_error_across_the_singular_angles)."""
    model, folder, reference, kernels = lateral
    width = band_half_width(model, input_map_tolerances(model)[precision])
    rng = np.random.default_rng(6)
    rows = []
    for k, (s, q, r, gains, eps) in enumerate(sample(600, seed=6, precision=precision)):
        s = s.copy()
        s[4] = rng.choice(singular_angles(model)) + rng.uniform(-3, 3) * width
        rows.append(tuple(np.asarray(x, dtype=DTYPE[precision]).astype(float)
                          for x in (s, q * (k % 2), r, gains, eps)))
    ratios, refused, _ = accuracy(load_controller(folder, precision), reference, kernels,
                                  "robust", rows, model)
    assert 0.2 * len(rows) < refused < 0.5 * len(rows)
    assert max(r.max() for r in ratios.values()) <= 1.0


@pytest.mark.parametrize("compiler", ["gcc", pytest.param("clang", marks=clang)])
def test_broken_symmetry_strict_warnings(lateral, tmp_path, compiler):
    _, folder, _, _ = lateral
    for name in SOURCES:
        extra = WARNING_SETS[compiler] + (F32_WARNINGS if "f32" in name else [])
        run_compiler([compiler, *STRICT, *extra, "-O2", f"-I{folder}", "-c", str(folder / name),
                      "-o", str(tmp_path / "x.o")])


def test_broken_symmetry_fuzz_harness_finds_no_violation(lateral, tmp_path):
    model, folder, _, _ = lateral
    report = run_fuzz(build_fuzz(tmp_path, folder), model=model)
    assert report["returncode"] == 0, report["stderr"]
    assert report["violations"] == 0 and report["identical"]
    for name, codes in report["codes"].items():
        documented = {"decoupling": {0, 1, 4, 6}, "control": {0, 1, 2, 3, 4, 6},
                      "dynamics": {0, 1, 4}}[name.split("_")[1]]
        assert {c for c, n in codes.items() if n} == documented, (name, codes)


def test_broken_symmetry_fuzz_harness_catches_a_guard_that_lets_q_zero_pass(lateral, tmp_path):
    """The paper's guard (refuse only q != 0) on this robot: with q = 0 near alpha* its
    torque is unbounded, and the harness reports it."""
    model, folder, _, _ = lateral
    shutil.copytree(folder, tmp_path / "g")
    path = tmp_path / "g" / "mk_controller_f64.c"
    text = path.read_text()
    old = "if (((den < MK_INPUT_MAP_TOL_F64) && (den > -MK_INPUT_MAP_TOL_F64))) {"
    assert old in text
    path.write_text(text.replace(old, "if (((den < MK_INPUT_MAP_TOL_F64) && (den > -MK_INPUT_MAP_TOL_F64))"
                                      " && ((q < 0.0) || (q > 0.0))) {"))
    report = run_fuzz(build_fuzz(tmp_path, tmp_path / "g", strict=False), calls=20000,
                      threads=0, model=model)
    assert report["returncode"] == 1, report
    assert "not refused inside the guard band" in report["stderr"], report["stderr"][:500]


# --- the fused simulation kernels (generated/mk_fused_f64.c) ----------------------------------

def _fused(library, paper=False):
    from codegen.load import Arg, CFunction

    args = [Arg("z", "in", (9,)), Arg("refs", "in", (24,)), Arg("gains", "in", (6,)),
            Arg("eps", "in", (2,)), Arg("limit", "scalar"), Arg("h", "scalar")]
    if paper:
        args += [Arg("p", "in", (11,)), Arg("w", "in", (9,))]
    args += [Arg("z_next", "out", (9,)), Arg("u0", "out", (2,))]
    return CFunction(library, "mk_fused_step_paper_f64" if paper else "mk_fused_step_f64", args)


def _separate_step(controller, plant, z, refs, gains, eps, limit, h):
    """One RK4 step as the loop's separate path takes it: mk_control_f64, the clipped torque,
    the plant; the controller in every stage."""
    def rate(zi, ref):
        code, out = controller.control(zi[:8], zi[8], ref, gains, eps)
        assert code == 0
        u = np.clip(out["u"], -limit, limit)
        return np.r_[plant(zi[:8], u), out["qdot"]], u

    k1, u0 = rate(z, refs[:8])
    k2, _ = rate(z + 0.5 * h * k1, refs[8:16])
    k3, _ = rate(z + 0.5 * h * k2, refs[8:16])
    k4, _ = rate(z + h * k3, refs[16:])
    return z + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4), u0


@pytest.mark.parametrize("paper", [False, True], ids=["own-model", "paper-plant"])
@pytest.mark.parametrize("law", ["robust", "original"])
def test_fused_step_is_the_separate_step(paper, law):
    """One fused RK4 step equals the separate path's (controller, clip, plant per stage) to
    rounding, for both laws and both plants, with and without an active torque limit."""
    from codegen.load import Arg, CFunction
    from mkrobot.simulation.plant import PAPER_FAMILY

    controller = load_controller(precision="f64")
    fused = _fused(controller.library, paper)
    params = RobotParams(mc=7.7, l=0.13)
    p = PAPER_FAMILY.vector(params)
    w = np.array([0.01, -0.02, 0.03] * 3)
    plant_c = CFunction(controller.library, "mk_plant_paper",
                        [Arg("s", "in", (8,)), Arg("u", "in", (2,)), Arg("p", "in", (11,)),
                         Arg("w", "in", (3,)), Arg("sdot", "out", (8,))], restype=None)
    plant = ((lambda s, u: plant_c(s, u, p, w[:3])[1]["sdot"]) if paper else
             (lambda s, u: controller.dynamics(s, u)[1]["sdot"]))
    worst, h = 0.0, 1e-3
    for limit in (np.inf, 0.05):
        for s, q, r, gains, eps in sample(40, seed=21):
            eps = eps if law == "robust" else np.zeros(2)
            refs = np.r_[r, r * 1.01, r * 1.02]
            z = np.r_[s, q]
            extra = (p, w) if paper else ()
            code, out = fused(z, refs, gains, eps, limit, h, *extra)
            assert code == 0
            want, u0 = _separate_step(controller, plant, z, refs, gains, eps, limit, h)
            scale = 1 + np.abs(want).max()
            worst = max(worst, np.abs(out["z_next"] - want).max() / scale)
            np.testing.assert_allclose(out["u0"], u0, rtol=1e-9, atol=1e-9 * (1 + np.abs(u0).max()))
    assert worst <= 1e-11, worst


def test_fused_step_leaves_the_hard_cases_to_the_separate_path():
    """MK_FUSED_SEPARATE (1) for every case the separate path answers with an error: invalid
    eps, a singular D of the original law, the input-map guard, a non-finite input; z_next
    untouched then."""
    controller = load_controller(precision="f64")
    fused = _fused(controller.library)
    s, q, r, gains, eps = sample(1, seed=2)[0]
    z = np.r_[s, q]
    refs = np.r_[r, r, r]
    assert fused(z, refs, gains, eps, np.inf, 1e-3)[0] == 0
    stalled = z.copy()
    stalled[5:8] = [0.3, -0.3, 0.0]
    guard = z.copy()
    guard[4] = singular_angles(MKModel())[0]
    bad = z.copy()
    bad[0] = np.nan
    cases = [(z, np.array([0.01, -0.01])), (stalled, np.zeros(2)), (guard, eps), (bad, eps)]
    for zi, e in cases:
        code, out = fused(zi, refs, gains, e, np.inf, 1e-3)
        assert code == 1 and not np.any(out["z_next"]), (zi, e)


def _separate_code(controller, z, refs, gains, eps, limit, h):
    """The first error code of the separate path's RK4 step (mk_control_f64 on each stage's
    state, the clipped torque, mk_dynamics_f64), or 0."""
    def rate(zi, ref):
        code, out = controller.control(zi[:8], zi[8], ref, gains, eps)
        if code:
            return code, None
        code, dyn = controller.dynamics(zi[:8], np.clip(out["u"], -limit, limit))
        return code, (None if code else np.r_[dyn["sdot"], out["qdot"]])

    stages, k = [(0.0, refs[:8]), (0.5 * h, refs[8:16]), (0.5 * h, refs[8:16]), (h, refs[16:])], None
    for weight, ref in stages:
        code, k = rate(z if k is None else z + weight * k, ref)
        if code:
            return code
    return 0


def test_fused_step_fails_where_the_separate_step_fails():
    """A torque that overflows (a position error of 4e306 m times the gains) was clipped to
    the limit before the finiteness check: the fused step returned 0 (q = -2.8e304) where
    mk_control_f64 answers MK_ERR_NONFINITE_OUTPUT. Every stage's torque is now checked
    before the clip: the fused step declines, the loop's separate path decides, and both
    fail alike."""
    controller = load_controller("f64")
    fused = _fused(controller.library)
    refs, seen = np.zeros(24), 0
    with np.errstate(all="ignore"):
        for x in (4e306, -4e306, 1e307, 1.7e308):
            for alpha in (0.3, -1.0, 2.5):
                for eps in ((0.01, 0.01), (0.0, 0.0)):
                    for limit in (1.0, 200.0, np.inf):
                        z = np.array([x, 0, -1, 1, alpha, 0.3, 0.9, -1.3, 0.0])
                        separate = _separate_code(controller, z, refs, GAINS, np.array(eps),
                                                  limit, 1e-3)
                        code, out = fused(z, refs, GAINS, np.array(eps), limit, 1e-3)
                        assert separate == 0 or code == 1, (x, alpha, eps, limit, separate)
                        assert code == 1 or np.all(np.isfinite(out["z_next"]))
                        seen += separate == 4 and np.isfinite(limit)
    assert seen >= 20   # the case occurs, with a finite limit that would hide it


def _code(text):
    """C text without comments, string literals and preprocessor lines."""
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.DOTALL)
    text = re.sub(r'"(\\.|[^"\\])*"', '""', text)
    return "\n".join(line for line in text.splitlines() if not line.lstrip().startswith("#"))


@pytest.mark.parametrize("name", SOURCES)
def test_api_has_no_loops_no_goto_no_recursion(name):
    """Worst-case timing by construction: the API files are straight-line code with a fixed
    number of branches (no loop, no goto, no function that calls itself), so every call's
    instruction count is bounded by its longest path (measured: tests/test_firmware.py)."""
    code = _code((DEFAULT_GENERATED / name).read_text())
    assert not re.search(r"\b(for|while|do|goto)\b", code)
    bodies = re.findall(r"\n(?:static )?\w+ (\w+)\([^;{]*\)\n\{(.*?)\n\}", code, re.DOTALL)
    assert len(bodies) >= (9 if name.startswith("mk_controller") else 8)
    for function, body in bodies:
        assert not re.search(rf"\b{function}\(", body), function
    # the check sees a loop
    assert re.search(r"\b(for|while|do|goto)\b", _code("int f(void)\n{\n  for (;;) {}\n}\n"))
