"""Firmware layer: examples/firmware under QEMU and on the host; generated/ build integration."""
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FIRMWARE = ROOT / "examples" / "firmware"
GENERATED = ROOT / "generated"
needs_arm = pytest.mark.skipif(
    shutil.which("arm-none-eabi-gcc") is None or shutil.which("qemu-system-arm") is None,
    reason="needs arm-none-eabi-gcc, libnewlib-arm-none-eabi and qemu-system-arm (apt)")
RESULT = re.compile(r"final_error=(\S+) max_error=(\S+) steps=(\d+)")


def make(target, build, *extra, check=True):
    proc = subprocess.run(["make", "-s", "-C", str(FIRMWARE), f"BUILD={build}", target, *extra],
                          capture_output=True, text=True, timeout=600)
    if check:
        assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc


def parse(text):
    m = RESULT.search(text)
    assert m, text
    return float(m.group(1)), float(m.group(2)), int(m.group(3))


@pytest.fixture(scope="module")
def qemu_run(tmp_path_factory):
    build = tmp_path_factory.mktemp("fw")
    return build, make("qemu", build).stdout


@needs_arm
def test_qemu_run_prints_result_and_instruction_count(qemu_run):
    _, out = qemu_run
    final, worst, steps = parse(out)
    assert steps == 25000 and 0 < final < worst < 0.2
    count = re.search(r"instructions_per_control_step=(\d+)", out)
    assert count and int(count.group(1)) > 100


@needs_arm
def test_qemu_agrees_with_host_and_simulate(qemu_run, tmp_path):
    _, out = qemu_run
    firmware = parse(out)
    host = parse(make("host", tmp_path).stdout)
    sim = subprocess.run([sys.executable, "-m", "mkrobot", "simulate", "--trajectory",
                          "narrow_ellipse", "--law", "robust", "--precision", "f32",
                          "--sample-time", "0.001"], capture_output=True, text=True, timeout=300)
    values = dict(kv.split("=") for kv in sim.stdout.split() if "=" in kv)
    simulated = (float(values["final_error"]), float(values["max_error"]))
    for other in (host[:2], simulated):
        for a, b in zip(firmware[:2], other):
            assert abs(a - b) <= max(1e-4, 0.01 * abs(b)), (firmware, other)


@needs_arm
def test_firmware_image_has_no_double_code(qemu_run):
    build, _ = qemu_run
    names = subprocess.run(["arm-none-eabi-nm", str(build / "firmware.elf")], capture_output=True,
                           text=True, check=True).stdout.split()
    bad = [n for n in names if re.fullmatch(r"__aeabi_(d\w+|f2d|l2d|i2d|ui2d)|sin|cos|sqrt|pow", n)]
    assert not bad, bad
    assert "mk_control_f32" in names and "mk_control_f64" not in names


@needs_arm
def test_fault_exits_non_zero(tmp_path):
    make("all", tmp_path, "EXTRA_CFLAGS=-DMK_FORCE_FAULT")
    proc = subprocess.run(["timeout", "60", "qemu-system-arm", "-M", "mps2-an386", "-nographic",
                           "-monitor", "none", "-serial", "none", "-semihosting-config",
                           "enable=on,target=native", "-kernel", str(tmp_path / "firmware.elf")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and "FAULT" in proc.stdout + proc.stderr


@needs_arm
def test_report_lists_footprint_and_stack(qemu_run):
    build, _ = qemu_run
    out = make("report", build).stdout
    assert "controller objects at -O2" in out and "controller objects at -Os" in out
    for fn in ("mk_control_f32", "mk_decoupling_f32", "mk_dynamics_f32"):
        assert re.search(rf"{fn}\s+\d+\s+static", out), out


def test_make_fragment_builds_the_library(tmp_path):
    (tmp_path / "app.c").write_text('#include "mk_controller.h"\nint main(void) {\n'
                                     '  double s[8] = {0}, g[2], D[4];\n'
                                     '  return mk_decoupling_f64(s, 0.0, g, D);\n}\n')
    (tmp_path / "Makefile").write_text(f"include {GENERATED}/mk_controller.mk\n"
                                       "app: app.c\n\tgcc $(MK_CONTROLLER_CFLAGS) app.c "
                                       "$(MK_CONTROLLER_SRCS) -o app $(MK_CONTROLLER_LDLIBS)\n")
    subprocess.run(["make", "-s", "-C", str(tmp_path), "app"], check=True, timeout=300)
    assert subprocess.run([str(tmp_path / "app")]).returncode == 0


@pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake not installed (apt: cmake)")
def test_cmake_subdirectory_builds_the_library(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    (src / "app.c").write_text('#include "mk_controller.h"\nint main(void) {\n'
                               '  float s[8] = {0}, g[2], D[4];\n'
                               '  return mk_decoupling_f32(s, 0.0f, g, D);\n}\n')
    (src / "CMakeLists.txt").write_text(
        "cmake_minimum_required(VERSION 3.13)\nproject(app C)\n"
        f"add_subdirectory({GENERATED} mk_controller)\n"
        "add_executable(app app.c)\ntarget_link_libraries(app mk_controller)\n")
    build = tmp_path / "build"
    subprocess.run(["cmake", "-S", str(src), "-B", str(build)], check=True, capture_output=True,
                   timeout=300)
    subprocess.run(["cmake", "--build", str(build)], check=True, capture_output=True, timeout=300)
    assert subprocess.run([str(build / "app")]).returncode == 0
