"""Cortex-M4F measurements under QEMU (mps2-an386): the firmware example's footprint report,
and instruction counts of ``codegen/sincos.py`` against newlib's ``sinf`` + ``cosf``."""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

from codegen.sincos import sincos_source
from mkrobot.runtime.compiled import CSRC_DIR, PACKAGE_DIR

FIRMWARE = PACKAGE_DIR.parent / "examples" / "firmware"
CPU = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard")
QEMU = ("qemu-system-arm", "-M", "mps2-an386", "-nographic", "-monitor", "none", "-serial",
        "none", "-semihosting-config", "enable=on,target=native")


def toolchain_missing() -> str | None:
    """Why the M4F measurements are skipped, or None."""
    for tool in ("arm-none-eabi-gcc", "arm-none-eabi-nm", "qemu-system-arm"):
        if shutil.which(tool) is None:
            return f"{tool} not installed"
    return None


TIMING = re.compile(r"timing_(\w+): worst (\d+), mean ([\d.]+) over (\d+) calls")


def timing_rows(report: str) -> dict[str, dict[str, float]]:
    """The per-path rows of a report's timing part (``make timing``): ``{path: {worst,
    mean, calls}}``."""
    return {m.group(1): {"worst": int(m.group(2)), "mean": float(m.group(3)),
                         "calls": int(m.group(4))} for m in TIMING.finditer(report or "")}


def firmware_report(build: Path) -> str | None:
    """``make -C examples/firmware report`` output (footprint, stack, instructions per control
    step, and every path's worst case of ``timing.c``), when the ARM toolchain and QEMU
    exist."""
    if toolchain_missing():
        return None
    proc = subprocess.run(["make", "-s", "-C", str(FIRMWARE), f"BUILD={build}", "report"],
                          capture_output=True, text=True, timeout=600)
    return proc.stdout if proc.returncode == 0 else f"make report failed: {proc.stderr.strip()}"


def count_between(log: str, addresses: dict[str, str], begin: str, end: str) -> list[int]:
    """Instructions executed between entering ``begin`` and entering ``end``, per pass, from
    a QEMU ``-singlestep -d exec,nochain`` log (one ``Trace`` line per instruction)."""
    counts, n, on = [], 0, False
    b, e = addresses[begin], addresses[end]
    for match in re.finditer(r"^Trace [^\[]*\[[0-9a-f]+/([0-9a-f]+)/", log, re.MULTILINE):
        pc = match.group(1)[-len(b):]
        if pc == b:
            on, n = True, 0
        elif pc == e and on:
            on = False
            counts.append(n)
        elif on:
            n += 1
    return counts


def sincos_counts(build: Path, opt: str = "-O2") -> dict[str, list[int]]:
    """Per-argument instruction counts of mk_sincosf and of sinf + cosf (newlib), -O2."""
    build = Path(build)
    build.mkdir(parents=True, exist_ok=True)
    (build / "sincos_emitted.h").write_text(sincos_source())
    elf = build / "sincos.elf"
    subprocess.run(["arm-none-eabi-gcc", *CPU, opt, "-std=c99", "-Wall", "-Wextra", "-Werror",
                    "-Wdouble-promotion", f"-I{build}", str(CSRC_DIR / "sincos_m4f.c"),
                    str(FIRMWARE / "startup.c"), "-T", str(FIRMWARE / "mps2_an386.ld"),
                    "--specs=nano.specs", "--specs=rdimon.specs", "-Wl,--gc-sections",
                    "-o", str(elf), "-lm"], check=True, capture_output=True, text=True,
                   timeout=600)
    log = build / "exec.log"
    subprocess.run(["timeout", "120", *QEMU, "-singlestep", "-d", "exec,nochain", "-D",
                    str(log), "-kernel", str(elf)], check=True, capture_output=True,
                   timeout=600)
    symbols = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True,
                             check=True).stdout
    addresses = {name: address for address, _, name in
                 (line.split() for line in symbols.splitlines() if len(line.split()) == 3)}
    text = log.read_text()
    log.unlink()
    return {"mk_sincosf": count_between(text, addresses, "mk_marker_begin", "mk_marker_end"),
            "newlib sinf + cosf": count_between(text, addresses, "mk_marker_begin2",
                                                "mk_marker_end2")}


def sincos_report(build: Path) -> str | None:
    """Worst and mean instructions per call of each, or None without the toolchain."""
    if toolchain_missing():
        return None
    counts = sincos_counts(build)
    return "\n".join(f"{name}: worst {max(v)}, mean {sum(v) / len(v):.1f} over {len(v)} arguments"
                     for name, v in counts.items()) + "\n"
