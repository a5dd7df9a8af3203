"""``mkrobot animate``: one closed-loop run as an animation (top view and side view)."""
from __future__ import annotations

import argparse

from mkrobot.cli.common import UsageError, finite, progress
from mkrobot.cli.simulate import add_run_options, run_from_args


def _pixels(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number of pixels: {text!r}") from None


def add_parser(sub) -> None:
    p = sub.add_parser(
        "animate", help="one run as a GIF or MP4: the robot from above, its pendulum from the side",
        description="Simulate one run (the options of mkrobot simulate) and animate it: a top "
                    "view of the robot (wheels, axle, body, heading, trail, reference) beside "
                    "a side view of the pendulum swing. GIF through Pillow; MP4 needs ffmpeg. "
                    "Exit 1 when the run fails (the animation then ends where it stopped).")
    add_run_options(p)
    p.add_argument("--out", required=True, metavar="F.gif|F.mp4",
                   help="the animation; the format follows the extension")
    p.add_argument("--speed", type=finite, default=1.0,
                   help="simulated seconds per second of animation (default 1: real time)")
    p.add_argument("--fps", type=finite, default=10.0, help="frames per second (default 10)")
    p.add_argument("--width", type=_pixels, default=640,
                   help="width in pixels, the height is half (default 640)")
    p.add_argument("--trail", type=finite, metavar="SECONDS",
                   help="seconds of trail behind the robot (default: the whole path so far)")
    p.set_defaults(run=run)


def run(args) -> int:
    from mkrobot.files import output_file
    from mkrobot.reports.animate import AnimationOptions, ffmpeg_available, write_animation
    from mkrobot.reports.metrics import scenario_label
    from mkrobot.simulation.simulate import simulate

    options, model = run_from_args(args)
    if getattr(args, "robot", None):
        raise UsageError("--robot: animate draws the paper's body shapes (--params); a robot "
                         "description has its own bodies, not drawn yet")
    try:
        look = AnimationOptions(speed=args.speed, fps=args.fps, width=args.width,
                                trail=args.trail)
    except ValueError as exc:
        raise UsageError(f"--{exc}") from None
    target = output_file(args.out, "--out", suffixes=("gif", "mp4"))
    if target.suffix == "mp4" and not ffmpeg_available():
        raise UsageError(f"--out {args.out}: MP4 needs ffmpeg, which is not installed "
                         "(Debian: apt-get install ffmpeg); write a .gif instead")
    progress(f"simulating {options.trajectory.name} / {options.law} for {options.t_end:g} s")
    result = simulate(options, model=model)
    frames = write_animation(result, target.path, scenario_label(result), look,
                             result.options.plant or result.params)
    print(f"{target.path}: {frames} frames at {look.fps:g} fps, "
          f"{target.path.stat().st_size / 1024:.0f} KiB")
    if result.failure:
        print(f"failure: {result.failure}")
    return 0 if result.completed else 1
