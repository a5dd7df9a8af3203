"""codegen/sincos.py: the emitted float sincos within its proven bound, on the host against
long double (every float of a binade, a stride through all floats, the floats nearest
k pi/2), and float-clean on the Cortex-M4F."""
import shutil
import subprocess
from pathlib import Path

import pytest
from fractions import Fraction

from codegen import sincos
from codegen.build import run_compiler

CHECK = Path(__file__).parent / "c" / "sincos_check.c"
STRICT = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-Wdouble-promotion",
          "-Wfloat-conversion", "-Wconversion"]


def build_check(folder, source):
    (folder / "sincos_emitted.h").write_text("#include <stdint.h>\n" + source)
    exe = folder / "check"
    run_compiler(["gcc", *STRICT[:2], f"-I{folder}", str(CHECK), "-o", str(exe), "-lm"])
    return exe


def worst(exe, *args):
    out = subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True,
                         check=True, timeout=300).stdout.split()
    return float(out[0]), float(out[1]), int(out[2])


@pytest.fixture(scope="module")
def check(tmp_path_factory):
    return build_check(tmp_path_factory.mktemp("sincos"), sincos.sincos_source())


def test_bound_is_tight_enough_for_float():
    bound = sincos.error_bound()
    assert bound.reduced_range < 0.787
    assert bound.fast <= 4 * sincos.U and bound.large <= 8 * sincos.U


def test_constants_split_half_pi():
    p1, p2, p3 = sincos.reduction_constants()
    error = abs(Fraction(p1) + Fraction(p2) + Fraction(p3) - sincos._half_pi())
    assert p1 == 1.5703125 and error <= 2.0**-48
    assert sincos.two_over_pi_words()[:3] == (0, 0xA2F9836E, 0x4E441529)


def test_every_float_of_one_to_two(check):
    fast, _, count = worst(check, "binades", 127, 128)
    assert count == 2 * 2**23 and fast <= sincos.error_bound().fast


def test_a_stride_through_every_binade(check):
    fast, large, count = worst(check, "stride", 997)
    bound = sincos.error_bound()
    assert count > 4_000_000 and fast <= bound.fast and large <= bound.large


def test_floats_nearest_multiples_of_half_pi(check):
    fast, large, _ = worst(check, "near_half_pi", 5300)
    bound = sincos.error_bound()
    assert fast <= bound.fast and large <= bound.large


def test_the_check_sees_a_broken_reduction(tmp_path):
    p3 = sincos.format_literal(sincos._f32(sincos.reduction_constants()[2]), sincos.F32)
    broken = sincos.sincos_source().replace(f"kf * {p3}", "kf * 0.0f")
    fast, _, _ = worst(build_check(tmp_path, broken), "near_half_pi", 5300)
    assert fast > sincos.error_bound().fast


def test_nan_and_infinity_give_nan(tmp_path):
    (tmp_path / "sincos_emitted.h").write_text(
        "#include <stdint.h>\n" + sincos.sincos_source())
    (tmp_path / "main.c").write_text(
        '#include <math.h>\n#include <stdio.h>\n#include "sincos_emitted.h"\n'
        "int main(void) { float s, c; int bad = 0; float xs[3] = {INFINITY, -INFINITY, NAN};\n"
        "  for (int i = 0; i < 3; ++i) { mk_sincosf(xs[i], &s, &c); bad += !isnan(s) + !isnan(c); }\n"
        "  mk_sincosf(-0.0f, &s, &c); bad += !signbit(s) + (c != 1.0f);\n"
        '  printf("%d\\n", bad); return bad; }\n')
    run_compiler(["gcc", *STRICT, f"-I{tmp_path}", str(tmp_path / "main.c"),
                  "-o", str(tmp_path / "main"), "-lm"])
    assert subprocess.run([str(tmp_path / "main")], capture_output=True, text=True).stdout == "0\n"


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None, reason="arm-none-eabi-gcc not installed")
def test_float_clean_on_cortex_m4f(tmp_path):
    source = tmp_path / "sincos.c"
    source.write_text("#include <stdint.h>\n"
                      + sincos.sincos_source(static=False).replace(
                          "void mk_sincosf", "void mk_sincosf(float x, float *s, float *c);\nvoid mk_sincosf", 1))
    obj = tmp_path / "sincos.o"
    run_compiler(["arm-none-eabi-gcc", "-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16",
                  "-mfloat-abi=hard", *STRICT, "-c", str(source), "-o", str(obj)])
    symbols = subprocess.run(["arm-none-eabi-nm", str(obj)], capture_output=True, text=True,
                             check=True).stdout
    undefined = [line.split()[-1] for line in symbols.splitlines() if " U " in line]
    assert undefined == [] or all(not u.startswith(("__aeabi_d", "sin", "cos")) for u in undefined)
    assert "mk_sincosf" in symbols


# --- the double sincos (fast path |x| <= 2^19, libm beyond) --------------------------------------

CHECK_F64 = Path(__file__).parent / "c" / "sincos_check_f64.c"


def build_check_f64(folder, source):
    (folder / "sincos_emitted.h").write_text("#include <math.h>\n#include <stdint.h>\n" + source)
    exe = folder / "check_f64"
    run_compiler(["gcc", *STRICT[:2], f"-I{folder}", str(CHECK_F64), "-o", str(exe), "-lm"])
    return exe


@pytest.fixture(scope="module")
def check_f64(tmp_path_factory):
    return build_check_f64(tmp_path_factory.mktemp("sincos64"), sincos.sincos_source_f64())


def test_f64_constants_and_bound():
    p1, p2, p3 = sincos.reduction_constants_f64()
    half_pi = sincos._half_pi()
    assert Fraction(p1) * 2**32 == int(Fraction(p1) * 2**32)            # 33 bits
    assert (Fraction(p2) / Fraction(2) ** -53).denominator == 1           # a multiple of 2^-53
    assert abs(Fraction(p1) + Fraction(p2) + Fraction(p3) - half_pi) <= Fraction(2) ** -100
    assert p1 > 0 and p2 > 0 and p3 > 0      # x - k P keeps the sign of a zero
    # |k| < 2^20 on the fast path: k P1 and k P2 are exact
    assert sincos.FAST_LIMIT_F64 * 2 / 3.1415 < 2**20
    bound = sincos.error_bound_f64()
    assert bound.fast <= 4 * sincos.U_F64 and bound.large is None


def test_f64_within_bound_on_random_and_whole_runs(check_f64):
    bound = sincos.error_bound_f64().fast
    for args in (("random", 1_000_000, 7), ("binade", -1, 400_000), ("binade", 0, 400_000),
                 ("binade", 18, 400_000)):
        fast, beyond, count = worst(check_f64, *args)
        assert count > 0 and fast <= bound, args
        assert beyond <= 2 * sincos.U_F64 * 1.0   # libm beyond 2^19: within one ulp of 1


def test_f64_within_bound_near_multiples_of_half_pi(check_f64):
    fast, _, _ = worst(check_f64, "near_half_pi", 333_000)
    assert fast <= sincos.error_bound_f64().fast


def test_f64_check_sees_a_broken_reduction(tmp_path):
    p3 = sincos.format_literal(sincos.reduction_constants_f64()[2], sincos.F64)
    source = sincos.sincos_source_f64()
    assert f"kf * {p3}" in source
    fast, _, _ = worst(build_check_f64(tmp_path, source.replace(f"kf * {p3}", "kf * 0.0")),
                       "near_half_pi", 333_000)
    assert fast > sincos.error_bound_f64().fast


def test_f64_nan_infinity_and_signed_zero(tmp_path):
    (tmp_path / "sincos_emitted.h").write_text(
        "#include <math.h>\n#include <stdint.h>\n" + sincos.sincos_source_f64())
    (tmp_path / "main.c").write_text(
        '#include <math.h>\n#include <stdio.h>\n#include "sincos_emitted.h"\n'
        "int main(void) { double s, c; int bad = 0; double xs[3] = {INFINITY, -INFINITY, NAN};\n"
        "  for (int i = 0; i < 3; ++i) { mk_sincos(xs[i], &s, &c); bad += !isnan(s) + !isnan(c); }\n"
        "  mk_sincos(-0.0, &s, &c); bad += !signbit(s) + (c != 1.0);\n"
        "  mk_sincos(1e10, &s, &c); bad += (s != sin(1e10)) + (c != cos(1e10));\n"
        '  printf("%d\\n", bad); return bad; }\n')
    run_compiler(["gcc", *STRICT, f"-I{tmp_path}", str(tmp_path / "main.c"),
                  "-o", str(tmp_path / "main"), "-lm"])
    assert subprocess.run([str(tmp_path / "main")], capture_output=True, text=True).stdout == "0\n"


@pytest.mark.parametrize("precision", ["f32", "f64"])
def test_pair_gives_the_single_results_bit_for_bit(tmp_path, precision):
    """sincos2 of (a, b) equals sincos of a and of b bit for bit, on and off the fast path."""
    from codegen.options import F32, F64

    real = F32 if precision == "f32" else F64
    T = real.c_type
    header = tmp_path / "pair.h"
    header.write_text("#include <math.h>\n#include <stdint.h>\n"
                      + sincos.source_for(real, "one", "two"))
    (tmp_path / "main.c").write_text(
        f'#include <stdio.h>\n#include <string.h>\n#include "pair.h"\n'
        f"int main(void) {{ long bad = 0, i; {T} x[4000];\n"
        f"  for (i = 0; i < 4000; ++i) {{ x[i] = ({T})((i % 7 == 0) ? (i - 2000) * 37.1 : "
        f"(i - 2000) * 0.0031); }}\n"
        f"  x[5] = ({T})INFINITY; x[9] = ({T})NAN; x[11] = ({T})1e30;\n"
        f"  for (i = 0; i + 1 < 4000; ++i) {{ {T} s1, c1, s2, c2, sa, ca, sb, cb;\n"
        f"    one(x[i], &s1, &c1); one(x[i + 1], &s2, &c2); two(x[i], x[i + 1], &sa, &ca, &sb, &cb);\n"
        f"    bad += memcmp(&s1, &sa, sizeof s1) != 0; bad += memcmp(&c1, &ca, sizeof c1) != 0;\n"
        f"    bad += memcmp(&s2, &sb, sizeof s2) != 0; bad += memcmp(&c2, &cb, sizeof c2) != 0; }}\n"
        f'  printf("%ld\\n", bad); return bad != 0; }}\n')
    run_compiler(["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", f"-I{tmp_path}",
                  str(tmp_path / "main.c"), "-o", str(tmp_path / "main"), "-lm"])
    assert subprocess.run([str(tmp_path / "main")], capture_output=True, text=True).stdout == "0\n"
