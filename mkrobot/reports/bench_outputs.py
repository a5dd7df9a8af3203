"""The ``outputs`` section of ``mkrobot bench``: the body point's controller for the rigid robot
of ``examples/robots/paper.toml`` against the paper's axle controller on the printed model.

* operation counts of the emitted control kernels (both laws);
* instructions per control step on the Cortex-M4F (QEMU, the firmware example's count build:
  ``mk_controller_rate_f32`` for the robot, ``mk_control_f32`` for the paper; the state update
  outside the count for both), against the 1.5x target;
* time per run of the C loop (median of alternating runs): the rigid robot's study run
  (sampled at 1 kHz, a perturbed plant of its family) against the printed model's same run,
  and both in continuous mode;
* ``examples/studies/rigid_monte_carlo.toml``: 1000 runs per case, survival with its interval,
  wall time and runs/s on 2 workers.
"""
from __future__ import annotations

import statistics
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Callable

from codegen.emit import count_operations
from mkrobot.model import MKModel
from mkrobot.reports.m4f import FIRMWARE, toolchain_missing
from mkrobot.runtime.compiled import PACKAGE_DIR

ROBOT = PACKAGE_DIR.parent / "examples" / "robots" / "paper.toml"
STUDY = PACKAGE_DIR.parent / "examples" / "studies" / "rigid_monte_carlo.toml"
#: The body point's control step on the M4F against the paper's, at most.
M4F_TARGET = 1.5


def _operations(model, output) -> dict:
    from mkrobot.emission.exports import exported_kernels

    kernels = {k.name: k.function for k in exported_kernels(model, output=output)}
    return {name: int(sum(count_operations(kernels[name]).values()))
            for name in ("control_robust", "control_original", "decoupling")}


def m4f_instructions(build: Path, robot: Path | None = None,
                     mkrobot: str = "mkrobot") -> int | None:
    """Worst instructions per control step of the firmware's count build (20 calls), for the
    paper's generated/ or, with ``robot``, that description's default controller."""
    if toolchain_missing():
        return None
    args = ["make", "-s", "-C", str(FIRMWARE), f"BUILD={build}", f"{build}/instructions.txt"]
    if robot is not None:
        args += [f"ROBOT={robot}", f"GENERATED={build}/generated", f"MKROBOT={mkrobot}"]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=900)
    if proc.returncode != 0:
        raise RuntimeError(f"make failed: {proc.stderr.strip()[-500:]}")
    text = (build / "instructions.txt").read_text()
    return int(text.split("instructions_per_control_step=")[1].split()[0])


def _per_run(options, model, repeats: int = 9) -> float:
    from mkrobot.simulation.simulate import outcome_of

    outcome_of(options, model=model)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        outcome_of(options, model=model)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def run_times() -> dict:
    """Seconds per 25 s run (median of 9): rigid robot and printed model, each sampled at 1 kHz
    and continuous, on a 10 %-heavier body (the plant kernel of their family)."""
    from mkrobot.model.mechanics import DerivedModel, load_robot
    from mkrobot.params import RobotParams
    from mkrobot.simulation.simulate import SimulationOptions

    rigid = DerivedModel(load_robot(ROBOT))
    heavier = rigid.with_quantities({"m_body": 1.1 * rigid.quantity_values()["m_body"]})
    paper_plant = RobotParams(mc=1.1 * RobotParams().mc)
    out = {}
    for mode, sample in (("sampled_1khz", 0.001), ("continuous", None)):
        ours = _per_run(SimulationOptions("narrow_ellipse", "robust", sample_time=sample,
                                          plant=heavier), rigid)
        paper = _per_run(SimulationOptions("narrow_ellipse", "robust", sample_time=sample,
                                           plant=paper_plant), MKModel())
        out[mode] = {"rigid_body_point_s": ours, "printed_axle_s": paper, "ratio": ours / paper}
    return out


def monte_carlo(workers: int = 2) -> dict:
    """``rigid_monte_carlo.toml`` (1000 runs per case): survival per case, wall time."""
    from mkrobot.studies.run import run_study
    from mkrobot.studies.spec import load_spec

    spec = load_spec(STUDY)
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        report = run_study(spec, Path(tmp) / "study", workers, plots=False)
        wall = time.perf_counter() - start
    groups = {g["point"].get("case", "all"): {"survival": g["survival"],
                                              "interval": g["survival_interval"],
                                              "runs": g["runs"]}
              for g in report.summary["groups"]}
    return {"runs": spec.total_runs, "workers": workers, "wall_s": wall,
            "runs_per_s": spec.total_runs / wall, "cases": groups}


def run(progress: Callable[[str], None] = lambda _: None, study: bool = True) -> dict:
    """The section's measurements."""
    from mkrobot.model.mechanics import DerivedModel, load_robot
    from mkrobot.outputs import AXLE
    from mkrobot.outputs.design import default_design

    rigid = DerivedModel(load_robot(ROBOT))
    output = default_design(rigid).output
    result = {"operations": {"rigid_body_point": _operations(rigid, output),
                             "rigid_axle": _operations(rigid, AXLE),
                             "printed_axle": _operations(MKModel(), AXLE)}}
    progress("bench: control step of the body point on the Cortex-M4F (QEMU)")
    with tempfile.TemporaryDirectory() as tmp:
        mkrobot = str(Path(__import__("sys").executable).with_name("mkrobot"))
        ours = m4f_instructions(Path(tmp) / "robot", ROBOT, mkrobot)
        paper = m4f_instructions(Path(tmp) / "paper")
    result["m4f"] = None if ours is None else {
        "rigid_body_point": ours, "printed_axle": paper, "ratio": ours / paper,
        "target": M4F_TARGET, "met": ours / paper <= M4F_TARGET}
    progress("bench: time per run, rigid robot against the printed model")
    result["per_run"] = run_times()
    if study:
        progress("bench: examples/studies/rigid_monte_carlo.toml (2 x 1000 runs)")
        result["monte_carlo"] = monte_carlo()
    return result


def format_lines(result: dict) -> list[str]:
    """The printed lines of the section."""
    ops = result["operations"]
    lines = ["outputs: the body point on the rigid robot (examples/robots/paper.toml) against the "
             "paper's axle on the printed model",
             "  operations, control_robust: body point {0}, axle on the rigid robot {1}, printed "
             "axle {2}".format(ops["rigid_body_point"]["control_robust"],
                               ops["rigid_axle"]["control_robust"],
                               ops["printed_axle"]["control_robust"])]
    m4f = result.get("m4f")
    if m4f:
        lines.append(f"  M4F control step: {m4f['rigid_body_point']} instructions against "
                     f"{m4f['printed_axle']} ({m4f['ratio']:.2f}x; target <= {m4f['target']:g}x: "
                     f"{'met' if m4f['met'] else 'MISSED'})")
    for mode, r in result["per_run"].items():
        lines.append(f"  per 25 s run, {mode}: rigid {r['rigid_body_point_s'] * 1e3:.1f} ms, "
                     f"printed {r['printed_axle_s'] * 1e3:.1f} ms ({r['ratio']:.2f}x)")
    mc = result.get("monte_carlo")
    if mc:
        cases = "; ".join(f"{name} {100 * c['survival']:.1f} % [{100 * c['interval'][0]:.1f}, "
                          f"{100 * c['interval'][1]:.1f}]" for name, c in mc["cases"].items())
        lines.append(f"  rigid Monte Carlo: {mc['runs']} runs in {mc['wall_s']:.1f} s on "
                     f"{mc['workers']} workers ({mc['runs_per_s']:.0f} runs/s): {cases}")
    return lines


__all__ = ["run", "format_lines", "m4f_instructions", "run_times", "monte_carlo"]
