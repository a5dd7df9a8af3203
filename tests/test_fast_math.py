"""Fast-math-like compiler flags: each is refused (#error) or harmless (issue 23).

The generated sources check for NaN and infinity with IEEE arithmetic and carry error bounds
proven for the emitted operations. A flag that lets the compiler assume finite values, or
rewrite the arithmetic, would break both. Each flag below is either refused with an #error
naming it, or made harmless (clang's ``#pragma float_control(precise, on)``): then the fuzz
harnesses find no violation of the contract and every call's result bits equal those of a
build without the flag (the harnesses' digest).
"""
import shutil
import subprocess

import pytest

from codegen.build import run_compiler
from mkrobot.emission.capi import SOURCES, input_map_tolerances
from mkrobot.emission.fused import SOURCE as FUSED_SOURCE
from mkrobot.emission.singularity import band_half_width, refuses_q_zero, singular_angles
from mkrobot.model import MKModel
from mkrobot.runtime.compiled import DEFAULT_GENERATED

HERE = __import__("pathlib").Path(__file__).parent
#: flag -> "refused" or "harmless", per compiler. gcc defines a macro for every flag that
#: changes the arithmetic (__FAST_MATH__, __FINITE_MATH_ONLY__, __ASSOCIATIVE_MATH__,
#: __RECIPROCAL_MATH__, __NO_SIGNED_ZEROS__): refused. clang 14 defines none for most of
#: them: its pragma restores IEEE semantics in the generated files.
FLAGS = {
    "gcc": {"-ffast-math": "refused", "-Ofast": "refused",
            "-funsafe-math-optimizations": "refused",
            "-fassociative-math -fno-signed-zeros -fno-trapping-math": "refused",
            "-ffinite-math-only": "refused", "-freciprocal-math": "refused",
            "-fno-signed-zeros": "refused",
            "-fassociative-math": "harmless",   # gcc ignores it alone (signed zeros, traps)
            "-fno-trapping-math": "harmless", "-fno-math-errno": "harmless",
            "-fcx-limited-range": "harmless"},
    "clang": {"-ffast-math": "refused", "-Ofast": "refused", "-ffp-model=fast": "refused",
              "-ffinite-math-only": "refused",
              "-funsafe-math-optimizations": "harmless", "-fassociative-math": "harmless",
              "-fno-honor-nans": "harmless", "-fno-honor-infinities": "harmless",
              "-freciprocal-math": "harmless", "-fapprox-func": "harmless",
              "-fno-signed-zeros": "harmless", "-fno-trapping-math": "harmless",
              "-ffp-contract=fast": "harmless"},
}
CASES = [pytest.param(cc, flag, marks=pytest.mark.skipif(shutil.which(cc) is None,
                                                         reason=f"{cc} not installed"))
         for cc, flags in FLAGS.items() for flag in flags]
HARNESSES = {"api": "fuzz_api.c", "ext": "fuzz_api_ext.c"}
CALLS = 5000


def fuzz_arguments(model=MKModel()):
    tolerances = input_map_tolerances(model)
    return [f"alpha={','.join(repr(a) for a in singular_angles(model))}",
            *[f"band_{p}={band_half_width(model, tolerances[p])!r}" for p in ("f64", "f32")]]


@pytest.fixture(scope="module")
def harness_objects(tmp_path_factory):
    """The two fuzz harnesses compiled once, plainly (no flag: their own checks stay)."""
    folder = tmp_path_factory.mktemp("harness")
    objects = {}
    for kind, source in HARNESSES.items():
        objects[kind] = folder / f"{kind}.o"
        run_compiler(["gcc", "-std=c99", "-O2", "-pthread", f"-I{DEFAULT_GENERATED}", "-c",
                      str(HERE / "c" / source), "-o", str(objects[kind])])
    return objects


def build(folder, compiler, flag):
    """The generated sources compiled with ``flag``: (objects, or None; the compilers'
    messages)."""
    objects, errors = [], []
    for name in (*SOURCES, FUSED_SOURCE):
        obj = folder / f"{name}.o"
        mode = ["-fsyntax-only"] if name == FUSED_SOURCE else ["-c", "-o", str(obj)]
        proc = subprocess.run([compiler, "-std=c99", "-O2", *flag.split(),
                               f"-I{DEFAULT_GENERATED}", str(DEFAULT_GENERATED / name), *mode],
                              capture_output=True, text=True)
        errors.append(proc.stderr)
        if proc.returncode != 0:
            objects = None
        elif objects is not None and name != FUSED_SOURCE:
            objects.append(obj)
    return objects, errors


def digests(folder, objects, harness_objects):
    """Each harness linked with ``objects`` and run: {kind: (violations, digest)}."""
    out = {}
    for kind, harness in harness_objects.items():
        exe = folder / f"fuzz_{kind}"
        run_compiler(["gcc", "-pthread", str(harness), *map(str, objects), "-o", str(exe),
                      "-lm"])
        args = ["seed=3", f"calls={CALLS}", "threads=0", *fuzz_arguments()]
        if kind == "api":
            args.append("guard=any" if refuses_q_zero(MKModel()) else "guard=q")
        proc = subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=300)
        lines = dict(line.split(maxsplit=1) for line in proc.stdout.splitlines())
        out[kind] = (int(lines["violations"]), lines["digest"], proc.stderr[:300])
    return out


@pytest.fixture(scope="module")
def baseline(tmp_path_factory, harness_objects):
    """Each compiler's results without a flag."""
    result = {}
    for compiler in FLAGS:
        if shutil.which(compiler) is None:
            continue
        folder = tmp_path_factory.mktemp(f"baseline-{compiler}")
        objects, errors = build(folder, compiler, "")
        assert objects is not None, errors
        result[compiler] = digests(folder, objects, harness_objects)
        assert all(v == 0 for v, _, _ in result[compiler].values()), result[compiler]
    return result


@pytest.mark.parametrize("compiler,flag", CASES)
def test_each_fast_math_flag_is_refused_or_harmless(tmp_path, compiler, flag, baseline,
                                                    harness_objects):
    objects, errors = build(tmp_path, compiler, flag)
    if FLAGS[compiler][flag] == "refused":
        assert objects is None
        for name, stderr in zip((*SOURCES, FUSED_SOURCE), errors):  # every file, at once
            assert "mk_controller: do not compile with -ffast-math" in stderr, (name, stderr)
            assert "NaN or infinite" in stderr, stderr
        return
    assert objects is not None, errors
    got = digests(tmp_path, objects, harness_objects)
    for kind, (violations, digest, stderr) in got.items():
        assert violations == 0, (kind, stderr)
        assert digest == baseline[compiler][kind][1], kind   # the same bits as without it


def test_the_check_sees_a_flag_that_breaks_the_nan_checks(tmp_path, harness_objects):
    """Without the guard and the pragma, -funsafe-math-optimizations builds and answers NaN
    inputs with MK_OK: the harness reports violations (so a harmless verdict means
    something)."""
    copy = tmp_path / "g"
    shutil.copytree(DEFAULT_GENERATED, copy)
    for name in (*SOURCES, FUSED_SOURCE):
        text = (copy / name).read_text()
        start, end = text.index("#if defined(__FAST_MATH__)"), text.index("#include <")
        (copy / name).write_text(text[:start] + text[end:])
    objects = []
    for name in SOURCES:
        objects.append(tmp_path / f"{name}.o")
        run_compiler(["gcc", "-std=c99", "-O2", "-funsafe-math-optimizations", f"-I{copy}",
                      "-c", str(copy / name), "-o", str(objects[-1])])
    got = digests(tmp_path, objects, harness_objects)
    assert got["api"][0] > 0 and got["ext"][0] > 0, got
