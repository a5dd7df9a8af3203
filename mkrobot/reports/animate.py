"""An animation of one closed-loop run: the robot from above beside its pendulum from the side.

Drawn from the run's logged rows (no second simulation), to the robot's real dimensions:

* top view: the axle (length 2 d), the wheels (diameter 2 R, at +-d), the body (a cylinder of
  length 2 lc and radius rc, its axis parallel to the axle, shifted forward by ``l sin alpha``),
  the heading, the trail of the axle's centre, the reference path and the reference point;
* side view, in the robot's frame (forward to the right): the wheel with a spoke turning by
  the wheels' mean ground angle ``(phi1 + phi2) / 2 + alpha``, and the body hanging from the
  axle at swing ``alpha``, its centre at ``(l sin alpha, R - l cos alpha)``. The forward shift
  ``+l sin alpha`` is the sign the model's inertia coupling ``M13 = (... + mc l / R cos alpha)
  d^2`` implies.

Time runs at ``speed`` simulated seconds per second of animation. The frames are drawn by
matplotlib (the still parts once, the moving ones per frame); GIF is written by Pillow, MP4 by
ffmpeg where it is installed.
"""
from __future__ import annotations

import math
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Polygon  # noqa: E402
from PIL import Image  # noqa: E402

from mkrobot.params import RobotParams  # noqa: E402
from mkrobot.progress import bar  # noqa: E402
from mkrobot.reports.metrics import heading  # noqa: E402
from mkrobot.reports.plots import planned_reference  # noqa: E402
from mkrobot.simulation.simulate import SimulationResult  # noqa: E402

FORMATS = ("gif", "mp4")
#: Width over height of the top view's box (its panel's shape).
TOP_ASPECT = 1.2


@dataclass(frozen=True)
class AnimationOptions:
    """How a run is turned into frames.

    Attributes
    ----------
    speed : simulated seconds per second of animation (1 is real time).
    fps : frames per second of the animation.
    width : width in pixels (the height is half of it).
    trail : seconds of trail behind the robot; None for the whole path so far.
    """

    speed: float = 1.0
    fps: float = 10.0
    width: int = 640
    trail: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed) and self.speed > 0):
            raise ValueError(f"speed: must be a positive number, got {self.speed!r}")
        if not (math.isfinite(self.fps) and 0 < self.fps <= 60):
            raise ValueError(f"fps: must be in (0, 60], got {self.fps!r}")
        if not (isinstance(self.width, int) and 160 <= self.width <= 1920):
            raise ValueError(f"width: must be a whole number of pixels in [160, 1920], "
                             f"got {self.width!r}")
        if self.trail is not None and not (math.isfinite(self.trail) and self.trail > 0):
            raise ValueError(f"trail: must be a positive number of seconds, got {self.trail!r}")


def ffmpeg_available() -> bool:
    """Whether an ffmpeg executable is on PATH (needed for MP4)."""
    return shutil.which("ffmpeg") is not None


def frame_rows(t: np.ndarray, options: AnimationOptions) -> np.ndarray:
    """The row shown in each frame: the last row at or before each frame's simulated time.

    Frames are ``speed / fps`` simulated seconds apart, from t[0] to t[-1] (the last row is
    always shown, so a run that stopped ends on the row where it stopped).
    """
    step = options.speed / options.fps
    times = np.arange(t[0], t[-1] + 1e-12, step)
    rows = np.searchsorted(t, times + 1e-9, side="right") - 1
    rows = np.clip(rows, 0, len(t) - 1)
    if rows[-1] != len(t) - 1:
        rows = np.r_[rows, len(t) - 1]
    return rows


def _rectangle(center, along, across, half_along, half_across) -> np.ndarray:
    """Corners of a rectangle with half-extents along two orthogonal unit vectors."""
    a, b = half_along * along, half_across * across
    return np.array([center + a + b, center - a + b, center - a - b, center + a - b])


def top_view_shapes(state: np.ndarray, params: RobotParams) -> dict[str, np.ndarray]:
    """Polygons [m] of the robot seen from above at ``state``: wheels, axle, body, and a
    triangle in front of the axle pointing along the heading."""
    theta = float(heading(state[None, :], params)[0])
    forward = np.array([math.cos(theta), math.sin(theta)])
    lateral = np.array([-forward[1], forward[0]])
    center = state[:2]
    body_center = center + params.l * math.sin(state[4]) * forward
    wheel_half_width = 0.08 * params.R
    return {
        "wheel_left": _rectangle(center + params.d * lateral, forward, lateral, params.R,
                                 wheel_half_width),
        "wheel_right": _rectangle(center - params.d * lateral, forward, lateral, params.R,
                                  wheel_half_width),
        "axle": np.array([center + params.d * lateral, center - params.d * lateral]),
        "body": _rectangle(body_center, lateral, forward, params.lc, params.rc),
        "heading": np.array([center + 1.6 * params.R * forward,
                             center + 0.9 * params.R * forward + 0.3 * params.R * lateral,
                             center + 0.9 * params.R * forward - 0.3 * params.R * lateral]),
    }


def side_view_shapes(state: np.ndarray, params: RobotParams) -> dict[str, np.ndarray]:
    """Points [m] of the side view at ``state``: axle, body centre, the spoke's end."""
    alpha = state[4]
    axle = np.array([0.0, params.R])
    body = axle + params.l * np.array([math.sin(alpha), -math.cos(alpha)])
    rolled = 0.5 * (state[2] + state[3]) + alpha  # mean ground angle; forward = clockwise
    spoke = axle + params.R * np.array([math.sin(rolled), math.cos(rolled)])
    return {"axle": axle, "body": body, "spoke": spoke}


class _Scene:
    """The figure and the artists that each frame moves."""

    def __init__(self, result: SimulationResult, params: RobotParams,
                 options: AnimationOptions, title: str):
        self.result, self.params, self.options = result, params, options
        width = options.width - options.width % 4  # even width and height (for H.264)
        self.fig, (self.top, self.side) = plt.subplots(
            1, 2, figsize=(width / 100, width / 200), dpi=100,
            gridspec_kw={"width_ratios": (1.6, 1)}, constrained_layout=True)
        self._top_view(title)
        self._side_view()
        self.moving = [self.trail, self.target, *self.wheels, self.axle, self.body, self.arrow,
                       self.clock, self.spoke, self.rod, self.cylinder, self.swing]
        for artist in self.moving:
            artist.set_animated(True)
        # Lay the figure out once: the artists move, the layout does not (and redoing it for
        # every frame would take most of the time).
        self.fig.canvas.draw()
        self.fig.set_layout_engine("none")

    def _top_view(self, title: str) -> None:
        result, params, ax = self.result, self.params, self.top
        reference = planned_reference(result)
        ax.plot(reference[:, 0], reference[:, 1], "k--", lw=0.8)
        points = np.r_[reference[:, :2], result.states[:, :2]]
        margin = params.R + params.d
        lo, hi = points.min(axis=0) - margin, points.max(axis=0) + margin
        center, half = (lo + hi) / 2, (hi - lo) / 2
        # Widen the narrower side so that the box is about as wide as the panel (1.2 : 1).
        half = np.maximum(half, half[::-1] * np.array([TOP_ASPECT, 1 / TOP_ASPECT]))
        ax.set_xlim(center[0] - half[0], center[0] + half[0])
        ax.set_ylim(center[1] - half[1], center[1] + half[1])
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x [m]", fontsize=8)
        ax.set_ylabel("y [m]", fontsize=8)
        ax.set_title(title, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        self.trail, = ax.plot([], [], "C0", lw=1.0)
        self.target, = ax.plot([], [], "o", color="k", ms=3)
        self.wheels = [ax.add_patch(Polygon(np.zeros((4, 2)), closed=True, color="0.25"))
                       for _ in range(2)]
        self.axle, = ax.plot([], [], color="0.4", lw=1.5)
        self.body = ax.add_patch(Polygon(np.zeros((4, 2)), closed=True, color="C1"))
        self.arrow = ax.add_patch(Polygon(np.zeros((3, 2)), closed=True, color="C3"))
        self.clock = ax.text(0.02, 0.98, "", transform=ax.transAxes, va="top", fontsize=8)

    def _side_view(self) -> None:
        params, ax = self.params, self.side
        span = params.R + params.l + params.rc
        ax.set_xlim(-1.2 * span, 1.2 * span)
        ax.set_ylim(-0.1 * span, 2 * params.R + 0.3 * span)
        ax.set_aspect("equal", adjustable="box")
        ax.axhline(0.0, color="0.3", lw=1)
        ax.add_patch(Circle((0.0, params.R), params.R, fill=False, color="0.25", lw=1.5))
        ax.set_title("side view (forward to the right)", fontsize=8)
        ax.set_xlabel("forward [m]", fontsize=8)
        ax.set_ylabel("height [m]", fontsize=8)
        ax.tick_params(labelsize=7)
        self.spoke, = ax.plot([], [], color="0.25", lw=1)
        self.rod, = ax.plot([], [], color="C1", lw=1.5)
        self.cylinder = ax.add_patch(Circle((0.0, 0.0), params.rc, color="C1"))
        self.swing = ax.text(0.02, 0.98, "", transform=ax.transAxes, va="top", fontsize=8)

    def draw(self, row: int) -> None:
        """Move every artist to the run's ``row``."""
        result, params = self.result, self.params
        state = result.states[row]
        first = 0
        if self.options.trail is not None:
            first = int(np.searchsorted(result.t, result.t[row] - self.options.trail))
        self.trail.set_data(result.states[first:row + 1, 0], result.states[first:row + 1, 1])
        self.target.set_data([result.ref[row, 0]], [result.ref[row, 1]])
        shapes = top_view_shapes(state, params)
        self.wheels[0].set_xy(shapes["wheel_left"])
        self.wheels[1].set_xy(shapes["wheel_right"])
        self.axle.set_data(shapes["axle"][:, 0], shapes["axle"][:, 1])
        self.body.set_xy(shapes["body"])
        self.arrow.set_xy(shapes["heading"])
        status = "" if row < len(result.t) - 1 or result.completed else "\nstopped: " + (
            result.failure or "").split(":")[0]
        self.clock.set_text(f"t = {result.t[row]:5.2f} s  (x{self.options.speed:g}){status}")
        side = side_view_shapes(state, params)
        self.spoke.set_data([side["axle"][0], side["spoke"][0]], [side["axle"][1], side["spoke"][1]])
        self.rod.set_data([side["axle"][0], side["body"][0]], [side["axle"][1], side["body"][1]])
        self.cylinder.center = tuple(side["body"])
        self.swing.set_text(f"alpha = {math.degrees(state[4]):+6.1f} deg")


def _gif(frames: list[np.ndarray], path: str, fps: float) -> None:
    """Frames (RGBA) as a looping GIF through Pillow, on one palette, without dithering (line
    art stays crisp; Pillow stores each frame as the rectangle that changed)."""
    images = [Image.fromarray(frame[:, :, :3]) for frame in frames]
    sample = Image.new("RGB", (images[0].width, images[0].height * min(len(images), 4)))
    for i, image in enumerate(images[:: max(1, len(images) // 4)][:4]):
        sample.paste(image, (0, i * image.height))
    palette = sample.quantize(colors=64, dither=Image.Dither.NONE)
    paletted = [image.quantize(palette=palette, dither=Image.Dither.NONE) for image in images]
    paletted[0].save(path, format="GIF", save_all=True, append_images=paletted[1:],
                     duration=round(1000 / fps), loop=0)


def _mp4(frames: list[np.ndarray], path: str, fps: float) -> None:
    """Frames (RGBA) as H.264 MP4 through ffmpeg (argument list, frames on its stdin)."""
    height, width = frames[0].shape[:2]
    command = [shutil.which("ffmpeg") or "ffmpeg", "-y", "-loglevel", "error", "-f", "rawvideo",
               "-pix_fmt", "rgba", "-s", f"{width}x{height}", "-r", f"{fps:g}", "-i", "-",
               "-an", "-vcodec", "libx264", "-pix_fmt", "yuv420p", "-crf", "28", "-f", "mp4",
               path]
    proc = subprocess.run(command, input=b"".join(f.tobytes() for f in frames),
                          capture_output=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"ffmpeg failed: {proc.stderr.decode(errors='replace').strip()}")


def render_frames(result: SimulationResult, title: str = "",
                  options: AnimationOptions = AnimationOptions(),
                  params: RobotParams | None = None) -> list[np.ndarray]:
    """The frames of ``result`` as RGBA arrays ``(height, width, 4)``.

    The still parts (axes, reference, wheel outline) are drawn once; each frame restores that
    background and draws only the moving artists on it (matplotlib's blitting).
    """
    scene = _Scene(result, params or RobotParams(), options, title)
    canvas = scene.fig.canvas
    try:
        canvas.draw()
        background = canvas.copy_from_bbox(scene.fig.bbox)
        frames = []
        for row in bar(frame_rows(result.t, options), desc="animate", unit="frame"):
            canvas.restore_region(background)
            scene.draw(int(row))
            for artist in scene.moving:
                artist.axes.draw_artist(artist)
            frames.append(np.asarray(canvas.buffer_rgba()).copy())
    finally:
        plt.close(scene.fig)
    return frames


def write_animation(result: SimulationResult, path: str | Path, title: str = "",
                    options: AnimationOptions = AnimationOptions(),
                    params: RobotParams | None = None) -> int:
    """Render ``result`` into ``path`` (.gif or .mp4, by extension); return the frame count.

    The file appears whole or not at all: it is written to a temporary file in the same
    folder and renamed into place.

    Raises
    ------
    ValueError
        For an extension other than .gif or .mp4.
    RuntimeError
        For .mp4 without ffmpeg, or when ffmpeg fails.
    """
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in FORMATS:
        raise ValueError(f"{path}: extension must be .gif or .mp4")
    if fmt == "mp4" and not ffmpeg_available():
        raise RuntimeError("MP4 needs ffmpeg, which is not installed")
    frames = render_frames(result, title, options, params)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=f".{fmt}")
    os.close(fd)
    try:
        (_gif if fmt == "gif" else _mp4)(frames, tmp, options.fps)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)
    return len(frames)


__all__ = ["AnimationOptions", "FORMATS", "ffmpeg_available", "frame_rows", "render_frames",
           "side_view_shapes", "top_view_shapes", "write_animation"]
