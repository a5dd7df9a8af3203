"""Firmware layer: examples/firmware under QEMU and on the host; generated/ build integration."""
import json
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


needs_cmake = pytest.mark.skipif(shutil.which("cmake") is None,
                                reason="cmake not installed (apt: cmake)")
needs_arm_gcc = pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None,
                                   reason="needs gcc-arm-none-eabi and libnewlib-arm-none-eabi")
APP = ROOT / "tests" / "c" / "integration_app.c"
POSIX_MAIN = ROOT / "tests" / "c" / "posix_main.c"
M4F_TOOLCHAIN = """set(CMAKE_SYSTEM_NAME Generic)
set(CMAKE_SYSTEM_PROCESSOR arm)
set(CMAKE_C_COMPILER arm-none-eabi-gcc)
set(CMAKE_C_FLAGS_INIT "-mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard")
set(CMAKE_TRY_COMPILE_TARGET_TYPE STATIC_LIBRARY)
"""


def _cmake_project(src, target_lines=""):
    """An application in ``src``, outside the repository, that adds generated/ in one line."""
    src.mkdir(parents=True)
    shutil.copy(APP, src / "app.c")
    (src / "CMakeLists.txt").write_text(
        "cmake_minimum_required(VERSION 3.13)\nproject(app C)\n"
        "set(CMAKE_C_STANDARD 99)\nset(CMAKE_C_EXTENSIONS ON)\n"
        f"add_subdirectory({GENERATED} build-mk)\n"
        "add_executable(app app.c)\ntarget_link_libraries(app mk_controller)\n" + target_lines)
    return src


def _cmake(src, build, *options, check=True):
    configure = subprocess.run(["cmake", "-S", str(src), "-B", str(build),
                                "-DCMAKE_EXPORT_COMPILE_COMMANDS=ON", *options],
                               capture_output=True, text=True, timeout=300)
    assert configure.returncode == 0, configure.stdout + configure.stderr
    proc = subprocess.run(["cmake", "--build", str(build)], capture_output=True, text=True,
                          timeout=300)
    if check:
        assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc


def _std_flags(build):
    """``{source file name: the -std flags of its compile command}``."""
    commands = json.loads((build / "compile_commands.json").read_text())
    return {Path(c["file"]).name: re.findall(r"-std=\S+", c["command"]) for c in commands}


@needs_cmake
def test_cmake_out_of_tree_host_build(tmp_path):
    src = _cmake_project(tmp_path / "app")
    build = tmp_path / "build"
    _cmake(src, build)
    run = subprocess.run([str(build / "app")], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "nan_state_code=1" in run.stdout
    stds = _std_flags(build)
    # C99 is the controller target's own property; the application keeps its gnu99.
    assert stds["mk_controller_f32.c"] == ["-std=c99"] == stds["mk_controller_f64.c"]
    assert stds["app.c"] == ["-std=gnu99"]


@needs_cmake
@needs_arm
def test_cmake_out_of_tree_cortex_m4f_build_links_newlib_and_runs(tmp_path):
    (tmp_path / "m4f.cmake").write_text(M4F_TOOLCHAIN)
    src = _cmake_project(tmp_path / "app", (
        f"target_sources(app PRIVATE {FIRMWARE}/startup.c)\n"
        f"target_link_options(app PRIVATE -T{FIRMWARE}/mps2_an386.ld --specs=nano.specs "
        "--specs=rdimon.specs -Wl,--gc-sections)\n"))
    build = tmp_path / "build"
    _cmake(src, build, f"-DCMAKE_TOOLCHAIN_FILE={tmp_path / 'm4f.cmake'}")
    elf = build / "app"
    symbols = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True,
                             check=True).stdout
    defined = {line.split()[-1] for line in symbols.splitlines() if len(line.split()) == 3}
    assert "mk_control_f32" in defined and not {"sinf", "cosf", "sincosf"} & defined
    assert not re.search(r"\b__aeabi_d\w+|\bmk_control_f64\b", symbols)
    proc = subprocess.run(["timeout", "60", "qemu-system-arm", "-M", "mps2-an386", "-nographic",
                           "-monitor", "none", "-serial", "none", "-semihosting-config",
                           "enable=on,target=native", "-kernel", str(elf)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    host_build = tmp_path / "host-build"
    _cmake(_cmake_project(tmp_path / "host-app"), host_build)
    host = subprocess.run([str(host_build / "app")], capture_output=True, text=True, timeout=60)
    # The same float controller on the M4F and on the host: the same torques to 1 mN m.
    got = [int(v) for v in re.search(r"u_mNm=(-?\d+),(-?\d+)", proc.stdout).groups()]
    want = [int(v) for v in re.search(r"u_mNm=(-?\d+),(-?\d+)", host.stdout).groups()]
    assert all(abs(a - b) <= 1 for a, b in zip(got, want)), (proc.stdout, host.stdout)
    assert "nan_state_code=1" in proc.stdout


NO_LIBM_APP = """#include "mk_controller.h"
int main(void)
{
  const float s[8] = {0.1f, 0.2f, -1.0f, 1.0f, 0.3f, 0.05f, 0.07f, 0.02f};
  const float ref[8] = {0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};
  const float gains[6] = {7.0f, 20.0f, 20.0f, 7.0f, 20.0f, 20.0f};
  const float eps[2] = {0.01f, 0.01f};
  float u[2], qdot;
  return mk_control_f32(s, 0.0f, ref, gains, eps, u, &qdot);
}
"""
F64_CALL = """
double mk_app_f64(const double s[8]);
double mk_app_f64(const double s[8])
{
  double sdot[8];
  const double u[2] = {0.0, 0.0};
  (void)mk_dynamics_f64(s, u, sdot);
  return sdot[0];
}
"""


@needs_cmake
@needs_arm_gcc
def test_cmake_cortex_m4f_f32_firmware_needs_no_math_library(tmp_path):
    """The f32 controller carries its own sincos: an f32 firmware links without libm
    (MK_CONTROLLER_MATH_LIBRARY empty). The control: the same firmware with one f64 call
    needs libm's sin and cos (beyond |x| = 2^19) and then fails to link."""
    (tmp_path / "m4f.cmake").write_text(M4F_TOOLCHAIN)
    options = (f"-DCMAKE_TOOLCHAIN_FILE={tmp_path / 'm4f.cmake'}", "-DMK_CONTROLLER_MATH_LIBRARY=")
    for name, text, links in (("f32", NO_LIBM_APP, True), ("f64", NO_LIBM_APP + F64_CALL, False)):
        src = _cmake_project(tmp_path / name, "target_link_options(app PRIVATE --specs=nosys.specs "
                             "-Wl,--undefined=mk_app_f64)\n")
        (src / "app.c").write_text(text)
        proc = _cmake(src, tmp_path / f"build-{name}", *options, check=False)
        assert (proc.returncode == 0) == links, proc.stdout + proc.stderr
        if not links:
            assert re.search(r"undefined reference to `(sin|cos|sincos)'", proc.stdout + proc.stderr)


def _make_project(tmp_path):
    shutil.copy(POSIX_MAIN, tmp_path / "main.c")
    (tmp_path / "Makefile").write_text(
        f"include {GENERATED}/mk_controller.mk\n"
        "CFLAGS = -std=gnu99 -O2 -Wall -Wextra -Werror\n"
        "app: main.o $(MK_CONTROLLER_OBJS)\n"
        "\t$(CC) $^ -o $@ $(MK_CONTROLLER_LDLIBS)\n"
        "main.o: main.c\n"
        "\t$(CC) $(CPPFLAGS) $(MK_CONTROLLER_CPPFLAGS) $(CFLAGS) -c $< -o $@\n")


def test_make_fragment_out_of_tree_gnu99_posix_main(tmp_path):
    _make_project(tmp_path)
    # No goal given: including the fragment first must not change the default goal.
    proc = subprocess.run(["make", "-C", str(tmp_path)], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    main_line = next(line for line in lines if "-c main.c" in line)
    controller = [line for line in lines if re.search(r"mk_controller_f(32|64)\.c", line)]
    assert "-std=gnu99" in main_line and "-std=c99" not in main_line
    assert len(controller) == 2 and all(line.rstrip().split("-c")[0].endswith("-std=c99 ")
                                        for line in controller), controller
    assert (tmp_path / "mk_controller_build" / "mk_controller_f32.o").is_file()
    run = subprocess.run([str(tmp_path / "app")], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and "code=0 calls=1000" in run.stdout, run.stdout


def test_posix_main_does_not_build_under_the_controllers_c99(tmp_path):
    """The control for the test above: the same main under -std=c99 does not compile, so the
    fragment's own flags must stay off the user's sources."""
    proc = subprocess.run(["gcc", "-std=c99", "-Wall", "-Werror", f"-I{GENERATED}", "-c",
                           str(POSIX_MAIN), "-o", str(tmp_path / "main.o")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0 and "clock_gettime" in proc.stderr


@needs_arm
@pytest.mark.slow
def test_timing_covers_every_path_of_the_control_step(tmp_path):
    """make timing: mk_control_f32 on each of its paths (robust, original, each error code),
    1000 random inputs each, every call returning its path's code (timing.c checks), the
    worst and mean instruction counts reported; no path's count varies by more than its
    branches allow (straight-line code: worst within 25 % of the mean)."""
    from mkrobot.reports.m4f import timing_rows

    out = make("timing", tmp_path).stdout
    rows = {path: (r["worst"], r["mean"], r["calls"]) for path, r in timing_rows(out).items()}
    assert set(rows) == {"robust", "original", "nonfinite", "singular", "eps", "overflow",
                         "null", "input_map"}, out
    for path, (worst, mean, calls) in rows.items():
        assert calls == 1000 and 0 < mean <= worst <= 1.25 * mean, (path, worst, mean)


@needs_arm
def test_timing_reports_a_path_that_returns_another_code(tmp_path):
    """The control for the test above: a path whose calls return another code stops the
    program with a FAULT."""
    source = (FIRMWARE / "timing.c").read_text()
    broken = tmp_path / "src"
    shutil.copytree(FIRMWARE, broken, ignore=shutil.ignore_patterns("build"))
    (broken / "timing.c").write_text(source.replace("MK_ERR_INVALID_EPS, MK_ERR_NONFINITE_OUTPUT",
                                                    "MK_OK, MK_ERR_NONFINITE_OUTPUT"))
    proc = subprocess.run(["make", "-s", "-C", str(broken), f"BUILD={tmp_path / 'b'}",
                           f"GENERATED={GENERATED}", "all"], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    run = subprocess.run(["timeout", "120", "qemu-system-arm", "-M", "mps2-an386", "-nographic",
                          "-monitor", "none", "-serial", "none", "-semihosting-config",
                          "enable=on,target=native", "-kernel", str(tmp_path / "b" / "timing.elf")],
                         capture_output=True, text=True, timeout=180)
    assert run.returncode == 1 and "FAULT: path 4" in run.stdout + run.stderr


@pytest.fixture(scope="module")
def robot_run(tmp_path_factory):
    """The firmware built for the rigid robot's description (make ROBOT=): its default output,
    the body point, against its own mk_dynamics_f32 (the rigid plant)."""
    build = tmp_path_factory.mktemp("fw-robot")
    mkrobot = str(Path(sys.executable).with_name("mkrobot"))
    return build, make("qemu", build, f"ROBOT={ROOT / 'examples' / 'robots' / 'paper.toml'}",
                       f"GENERATED={build / 'generated'}", f"MKROBOT={mkrobot}").stdout


@needs_arm
def test_qemu_tracks_the_rigid_plant_with_the_body_point(robot_run):
    """25 s at 1 kHz on the emulated M4F: the same run as mkrobot simulate --robot in f32, and
    within the rigid plant's targets (docs/outputs.md); no double arithmetic in the image."""
    build, out = robot_run
    final, worst, steps = parse(out)
    assert steps == 25000 and final <= 3e-3
    sim = subprocess.run([sys.executable, "-m", "mkrobot", "simulate", "--robot",
                          str(ROOT / "examples" / "robots" / "paper.toml"), "--trajectory",
                          "narrow_ellipse", "--law", "robust", "--precision", "f32",
                          "--sample-time", "0.001"], capture_output=True, text=True, timeout=300)
    values = dict(kv.split("=") for kv in sim.stdout.split() if "=" in kv)
    for a, b in zip((final, worst), (float(values["final_error"]), float(values["max_error"]))):
        assert abs(a - b) <= max(1e-4, 0.01 * abs(b)), (final, worst, values)
    header = (build / "generated" / "mk_controller.h").read_text()
    assert "#define MK_CONTROLLER_STATE_SIZE 3" in header
    names = subprocess.run(["arm-none-eabi-nm", str(build / "firmware.elf")], capture_output=True,
                           text=True, check=True).stdout.split()
    bad = [n for n in names if re.fullmatch(r"__aeabi_(d\w+|f2d|l2d|i2d|ui2d)|sin|cos|sqrt|pow", n)]
    assert not bad, bad
    assert "mk_controller_rate_f32" in names and "mk_control_f32" not in names
    count = int(re.search(r"instructions_per_control_step=(\d+)", out).group(1))
    assert count > 100


@needs_arm
def test_qemu_follows_a_planned_path_with_the_generated_reference(tmp_path):
    """make qemu REFERENCE=PATH.toml ROBOT=...: the body point's controller follows the
    figure eight from mk_reference_f32 on the emulated M4F, as mkrobot simulate does in f32."""
    path_file = tmp_path / "fig8.toml"
    plan = subprocess.run([sys.executable, "-m", "mkrobot", "--quiet", "path", "plan",
                           str(ROOT / "examples" / "paths" / "figure_eight.toml"), "--robot",
                           str(ROOT / "examples" / "robots" / "paper.toml"), "--torque-limit",
                           "2", "--out", str(path_file)], capture_output=True, text=True)
    assert plan.returncode == 0, plan.stderr
    mkrobot = str(Path(sys.executable).with_name("mkrobot"))
    build = tmp_path / "fw"
    out = make("qemu", build, f"REFERENCE={path_file}",
               f"ROBOT={ROOT / 'examples' / 'robots' / 'paper.toml'}",
               f"GENERATED={build / 'generated'}", f"MKROBOT={mkrobot}").stdout
    final, worst, steps = parse(out)
    from mkrobot.paths import load_path

    duration = load_path(path_file).duration
    assert steps == int(float(__import__("numpy").float32(duration)) * 1000) + 1000
    sim = subprocess.run([sys.executable, "-m", "mkrobot", "simulate", "--robot",
                          str(ROOT / "examples" / "robots" / "paper.toml"), "--path",
                          str(path_file), "--law", "robust", "--precision", "f32",
                          "--sample-time", "0.001", "--t-end", f"{steps / 1000:.3f}"],
                         capture_output=True, text=True, timeout=300)
    values = dict(kv.split("=") for kv in sim.stdout.split() if "=" in kv)
    for a, b in zip((final, worst), (float(values["final_error"]), float(values["max_error"]))):
        assert abs(a - b) <= max(1e-4, 0.01 * abs(b)), (final, worst, values)
    assert worst <= 0.03
    torque = float(re.search(r"peak_torque=(\S+)", out).group(1))
    assert torque <= 2.0
    names = subprocess.run(["arm-none-eabi-nm", str(build / "firmware.elf")],
                           capture_output=True, text=True, check=True).stdout.split()
    assert "mk_reference_f32" in names
    count = int(re.search(r"instructions_per_control_step=(\d+)", out).group(1))
    assert count > 614


@needs_arm
def test_qemu_runs_the_estimator_from_simulated_sensors(tmp_path):
    """make qemu SENSORS=F.toml ROBOT=...: the body point's controller on the estimator's
    state (mk_est_step_f32, fed the plant's wheel counts and its model IMU readings) tracks
    the narrow ellipse on the emulated M4F as mkrobot simulate does with the same (noise-free)
    sensors in f32, and the estimator and the controller together stay within the budget of
    docs/firmware.md (4000 instructions a step)."""
    sensors = tmp_path / "quiet.toml"
    sensors.write_text('name = "quiet"\n[encoders]\ncounts_per_turn = 2048\n[gyro]\n'
                       "[accelerometer]\nposition = [0.0, 0.0, -0.05]\n")
    robot = ROOT / "examples" / "robots" / "paper.toml"
    mkrobot = str(Path(sys.executable).with_name("mkrobot"))
    build = tmp_path / "fw"
    out = make("qemu", build, f"SENSORS={sensors}", f"ROBOT={robot}",
               f"GENERATED={build / 'generated'}", f"MKROBOT={mkrobot}").stdout
    final, worst, steps = parse(out)
    sim = subprocess.run([sys.executable, "-m", "mkrobot", "simulate", "--robot", str(robot),
                          "--trajectory", "narrow_ellipse", "--law", "robust", "--precision",
                          "f32", "--sample-time", "0.001", "--sensors", str(sensors), "--json",
                          "-"], capture_output=True, text=True, timeout=300)
    host = json.loads(sim.stdout)
    assert steps == 25000 and host["completed"]
    assert abs(final - host["final_error"]) <= 5e-4 and abs(worst - host["max_error"]) <= 5e-4
    names = subprocess.run(["arm-none-eabi-nm", str(build / "firmware.elf")],
                           capture_output=True, text=True, check=True).stdout.split()
    assert "mk_est_step_f32" in names and "mk_est_readings_f32" in names
    count = int(re.search(r"instructions_per_control_step=(\d+)", out).group(1))
    assert 614 < count <= 4000


@needs_arm
@pytest.mark.slow
def test_qemu_writes_a_log_that_identifies_its_robot(tmp_path):
    """make qemu LOG=F.csv ROBOT=... REFERENCE=experiment.toml: the firmware's own log over
    semihosting, in mkrobot identify's format; identified, it gives back the robot whose C
    it runs (its own rigid plant, in float arithmetic) to float precision."""
    robot = ROOT / "examples" / "robots" / "paper.toml"
    log = tmp_path / "log.csv"
    mkrobot = str(Path(sys.executable).with_name("mkrobot"))
    build = tmp_path / "fw"
    out = make("qemu", build, f"ROBOT={robot}", f"LOG={log}",
               f"REFERENCE={ROOT / 'examples' / 'identify' / 'experiment.toml'}",
               f"GENERATED={build / 'generated'}", f"MKROBOT={mkrobot}").stdout
    assert parse(out)[2] == 61000
    lines = log.read_text().splitlines()
    assert lines[1] == "s,N m,N m,m,m,rad,rad,rad,m/s,m/s,m/s" and len(lines) == 2 + 61000
    proc = subprocess.run([sys.executable, "-m", "mkrobot", "--quiet", "identify", str(log),
                           "--robot", str(robot), "--out", str(tmp_path / "id.toml"),
                           "--json", str(tmp_path / "id.json")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    for entry in json.loads((tmp_path / "id.json").read_text())["base_parameters"]:
        assert abs(entry["value"] / entry["nominal"] - 1) < 1e-4, entry
