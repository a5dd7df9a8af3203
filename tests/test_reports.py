"""Reports layer: the signals recomputed at a run's rows, the scenario figures, animations."""
import dataclasses
import fcntl
import os
import pty
import shutil
import struct
import subprocess
import sys
import termios

import matplotlib
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from matplotlib.lines import Line2D
from matplotlib.quiver import Quiver
from PIL import Image

from mkrobot.cli import main
from mkrobot.control import laws
from mkrobot.params import RobotParams
from mkrobot.reports import animate, figures, plots
from mkrobot.reports.signals import input_projections, plot_rows, run_signals
from mkrobot.simulation.simulate import SimulationOptions, simulate


@pytest.fixture(scope="module")
def narrow_robust():
    return simulate(SimulationOptions("narrow_ellipse", "robust", t_end=8.0))


@pytest.fixture(scope="module")
def resting_original():
    return simulate(SimulationOptions("line", "original"))


def test_plot_rows_keep_first_and_last():
    assert list(plot_rows(5, 10)) == [0, 1, 2, 3, 4]
    rows = plot_rows(25001, 2500)
    assert rows[0] == 0 and rows[-1] == 25000 and np.all(np.diff(rows) > 0) and rows.size <= 2501


def test_q_is_recovered_from_the_logged_torque(narrow_robust):
    """Eq. 4: q = P M^-1 B u wherever the logged u was computed; the rows line up."""
    sig = run_signals(narrow_robust)
    np.testing.assert_allclose(sig.q_from_u, narrow_robust.q[sig.rows], rtol=0, atol=1e-12)
    assert np.all(sig.codes == 0) and np.isfinite(sig.v1).all() and np.isfinite(sig.v2).all()


def test_the_q_identity_fails_on_misaligned_rows(narrow_robust):
    """The control for the test above: u shifted by one row breaks the identity."""
    shifted = dataclasses.replace(narrow_robust, u=np.roll(narrow_robust.u, 1, axis=0))
    sig = run_signals(shifted)
    assert np.nanmax(np.abs(sig.q_from_u - narrow_robust.q[sig.rows])) > 1e-4


def test_virtual_inputs_match_the_symbolic_law(narrow_robust, terms):
    """v from the plain derivation: v = D^T (D D^T + eps)^-1 (w - g), with D, g from
    derivation.decoupling and w from the regulator -- no torque, no input map, no C."""
    sig = run_signals(narrow_robust, max_points=60)
    options = narrow_robust.options
    gains, eps = options.effective_gains.as_tuple(), options.damping
    for k, row in enumerate(sig.rows):
        s, q, ref = narrow_robust.states[row], narrow_robust.q[row], narrow_robust.ref[row]
        D = np.array(terms.decoupling_matrix(s))
        g = np.array(terms.drift(s, q)).ravel()
        w = np.array(laws.regulator(s[:2], np.array(terms.output_velocity(s)).ravel(),
                                    np.array(terms.output_acceleration(s, q)).ravel(), ref,
                                    gains)).ravel()
        v = np.linalg.solve(D @ D.T + np.diag(eps), w - g) @ D
        assert sig.v1[k] == pytest.approx(v[0], rel=1e-8, abs=1e-9)
        assert sig.v2[k] == pytest.approx(v[1], rel=1e-8, abs=1e-9)
        assert sig.sigma_min[k] == pytest.approx(np.linalg.svd(D, compute_uv=False)[-1],
                                                 rel=1e-9)


def test_input_projections_invert_the_input_map(terms):
    rng = np.random.default_rng(4)
    alphas = rng.uniform(-1.5, 1.5, 7)
    proj = input_projections(RobotParams(), alphas)
    for alpha, pq in zip(alphas, proj):
        s = np.zeros(8)
        s[4] = alpha
        np.testing.assert_allclose(pq @ np.array(terms.input_map(s)), np.eye(2), atol=1e-12)


def test_failed_run_stops_at_t0_with_the_singular_code(resting_original):
    sig = run_signals(resting_original)
    assert len(resting_original.t) == 1 and sig.codes.tolist() == [2]
    assert np.isnan(sig.v1).all() and np.isnan(sig.v2).all()


def _panels(fig):
    return [ax for ax in fig.axes if ax.get_label() != "inset_axes"]


def _time_panels(fig):
    return [ax for ax in _panels(fig) if ax.get_xlabel() == "t [s]"]


def test_path_panel_to_scale_with_inset_markers_and_arrows(narrow_robust):
    fig = plots.scenario_figure(narrow_robust, "test")
    try:
        path = next(ax for ax in fig.axes if ax.get_xlabel() == "x [m]")
        assert path.get_aspect() == 1.0
        assert any(isinstance(c, Quiver) for c in path.get_children())
        labels = [text.get_text() for text in path.get_legend().get_texts()]
        assert {"reference", "robot", "start", "end", "heading"} <= set(labels)
        insets = path.child_axes
        assert len(insets) == 1 and insets[0].get_aspect() == 1.0
        assert len(_time_panels(fig)) == 9
    finally:
        matplotlib.pyplot.close(fig)


def test_no_inset_for_the_line():
    result = simulate(SimulationOptions("line", "robust", t_end=2.0))
    fig = plots.scenario_figure(result, "test")
    try:
        path = next(ax for ax in fig.axes if ax.get_xlabel() == "x [m]")
        assert path.child_axes == []
    finally:
        matplotlib.pyplot.close(fig)


def test_legends_sit_off_the_data(narrow_robust):
    fig = plots.scenario_figure(narrow_robust, "test")
    try:
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        legends = [ax for ax in fig.axes if ax.get_legend() is not None]
        assert len(legends) >= 4
        for ax in legends:
            box = ax.get_legend().get_window_extent(renderer)
            assert box.y0 >= ax.get_window_extent(renderer).y1 - 0.5, ax.get_title()
    finally:
        matplotlib.pyplot.close(fig)


def test_singularity_panel_marks_the_damping_or_the_tolerance(narrow_robust, resting_original):
    for result, level in ((narrow_robust, np.sqrt(0.01)), (resting_original, 1e-9)):
        fig = plots.scenario_figure(result, "test")
        try:
            ax = next(a for a in fig.axes if a.get_legend() is not None
                      and a.get_legend().get_title().get_text() == "singularity of D")
            assert ax.get_yscale() == "log"
            flat = [line for line in ax.get_lines() if len(set(line.get_ydata())) == 1
                    and len(line.get_ydata()) == 2]
            assert [line.get_ydata()[0] for line in flat] == [pytest.approx(level)]
        finally:
            matplotlib.pyplot.close(fig)


def test_failed_run_draws_what_it_reached(resting_original):
    fig = plots.scenario_figure(resting_original, "test")
    try:
        assert "stopped at t = 0" in fig.get_suptitle()
        path = next(ax for ax in fig.axes if ax.get_xlabel() == "x [m]")
        assert any(line.get_marker() == "X" for line in path.get_lines())
        for ax in _time_panels(fig):
            assert ax.get_xlim() == (0.0, 25.0)
            texts = [t.get_text() for t in ax.texts]
            drawn = [line for line in ax.get_lines() if isinstance(line, Line2D)
                     and line.get_marker() == "o" and np.isfinite(line.get_ydata()).any()]
            assert drawn or texts, ax.get_title()
    finally:
        matplotlib.pyplot.close(fig)


@pytest.mark.parametrize("paper_completes,completed,expected", [
    (False, True, "The paper's run fails here; this one completes"),
    (False, False, "As in the paper: the run fails"),
    (True, True, "As in the paper: the run completes"),
    (True, False, "The paper's run completes here; this one fails"),
])
def test_comparison_note_follows_the_run(paper_completes, completed, expected):
    scenario = figures.Scenario("x", "Fig. 4", SimulationOptions("narrow_ellipse", "original"),
                                paper_completes)
    assert figures.comparison_note(scenario, completed, None).startswith(expected)


def test_fig4_is_the_paper_failure():
    fig4 = next(s for s in figures.PAPER_SCENARIOS if s.paper == "Fig. 4")
    assert fig4.paper_completes is False
    assert [s.paper_completes for s in figures.PAPER_SCENARIOS].count(False) == 1


def _stderr_of(args, terminal):
    """stderr of ``python -m mkrobot ARGS``, on a pseudo-terminal or on a pipe."""
    command = [sys.executable, "-m", "mkrobot", *args]
    if not terminal:
        return subprocess.run(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              text=True, timeout=300).stderr
    master, slave = pty.openpty()
    # A terminal of 30 rows and 120 columns (a new pty has 0 x 0, where tqdm draws nothing).
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 30, 120, 0, 0))
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=slave)
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:  # EIO: the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    proc.wait(timeout=300)
    os.close(master)
    return b"".join(chunks).decode(errors="replace")


CASADI_RUN = ("simulate", "--trajectory", "wide_ellipse", "--law", "robust", "--backend",
              "casadi", "--t-end", "1")


def test_progress_bar_shows_on_a_terminal():
    err = _stderr_of(CASADI_RUN, terminal=True)
    assert "casadi backend:" in err and "%|" in err, err


def test_progress_bar_quiet_without_a_terminal_or_with_quiet():
    piped = _stderr_of(CASADI_RUN, terminal=False)
    assert "simulating wide_ellipse" in piped and "casadi backend" not in piped, piped
    quiet = _stderr_of(("--quiet", *CASADI_RUN), terminal=True)
    assert quiet.strip() == "", quiet          # --quiet: no progress lines either


# --- animations -------------------------------------------------------------------------------

@given(st.lists(st.floats(-3, 3), min_size=8, max_size=8))
def test_top_view_has_the_robots_dimensions(state):
    params = RobotParams()
    s = np.array(state)
    shapes = animate.top_view_shapes(s, params)
    left, right = shapes["wheel_left"].mean(axis=0), shapes["wheel_right"].mean(axis=0)
    assert np.linalg.norm(left - right) == pytest.approx(2 * params.d)
    assert np.linalg.norm(shapes["wheel_left"][0] - shapes["wheel_left"][1]) == pytest.approx(
        2 * params.R)
    theta = params.R / (2 * params.d) * (s[3] - s[2])
    forward = np.array([np.cos(theta), np.sin(theta)])
    shift = shapes["body"].mean(axis=0) - s[:2]
    assert shift @ forward == pytest.approx(params.l * np.sin(s[4]), abs=1e-12)
    assert (shapes["heading"][0] - s[:2]) @ forward == pytest.approx(1.6 * params.R)
    side = animate.side_view_shapes(s, params)
    assert np.linalg.norm(side["body"] - side["axle"]) == pytest.approx(params.l)
    assert np.linalg.norm(side["spoke"] - side["axle"]) == pytest.approx(params.R)


@pytest.mark.parametrize("speed,fps,frames", [(1.0, 5.0, 11), (2.0, 5.0, 6), (0.5, 2.0, 9)])
def test_frame_rows_follow_speed_and_fps(speed, fps, frames):
    t = np.arange(2001) * 1e-3
    rows = animate.frame_rows(t, animate.AnimationOptions(speed=speed, fps=fps))
    assert len(rows) == frames and rows[0] == 0 and rows[-1] == 2000
    np.testing.assert_allclose(np.diff(t[rows]), speed / fps, atol=1e-3)


def test_animate_writes_a_gif_of_the_run(tmp_path, capsys):
    out = tmp_path / "robot.gif"
    assert main(["animate", "--trajectory", "narrow_ellipse", "--law", "robust", "--t-end", "2",
                 "--fps", "5", "--width", "480", "--out", str(out)]) == 0
    with Image.open(out) as gif:
        assert gif.format == "GIF" and gif.size == (480, 240) and gif.n_frames == 11
        gif.seek(0)
        first = np.asarray(gif.convert("RGB")).copy()
        gif.seek(10)
        last = np.asarray(gif.convert("RGB"))
    assert (first != last).any()
    assert out.stat().st_size < 200_000
    assert "11 frames" in capsys.readouterr().out
    assert not [p for p in tmp_path.iterdir() if p.name != "robot.gif"]


@pytest.mark.skipif(not animate.ffmpeg_available(), reason="ffmpeg not installed (apt: ffmpeg)")
def test_animate_writes_an_mp4(tmp_path):
    out = tmp_path / "robot.mp4"
    assert main(["animate", "--trajectory", "line", "--law", "robust", "--t-end", "2", "--speed",
                 "2", "--fps", "5", "--out", str(out)]) == 0
    assert out.read_bytes()[4:8] == b"ftyp"
    if shutil.which("ffprobe"):
        probe = subprocess.run(["ffprobe", "-v", "error", "-count_frames", "-select_streams", "v:0",
                                "-show_entries", "stream=nb_read_frames,width,height", "-of",
                                "csv=p=0", str(out)], capture_output=True, text=True, check=True)
        assert probe.stdout.strip() == "640,320,6"


def test_animate_mp4_without_ffmpeg_is_a_one_line_error(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(animate, "ffmpeg_available", lambda: False)
    out = tmp_path / "robot.mp4"
    assert main(["animate", "--trajectory", "line", "--law", "robust", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "MP4 needs ffmpeg" in err[0] and "--out" in err[0]
    assert not out.exists()


@pytest.mark.parametrize("args,fragment", [
    (["--speed", "0"], "speed: must be a positive number"),
    (["--fps", "100"], "fps: must be in (0, 60]"),
    (["--width", "wide"], "not a whole number of pixels"),
    (["--out", "robot.avi"], "extension must be one of .gif, .mp4"),
])
def test_animate_bad_options_exit_2(tmp_path, capsys, args, fragment):
    argv = ["animate", "--trajectory", "line", "--law", "robust", "--out", str(tmp_path / "r.gif")]
    if args[0] == "--out":
        argv[-1] = str(tmp_path / args[1])
    else:
        argv += args
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0], err


def test_animate_failed_run_ends_where_it_stopped(tmp_path):
    out = tmp_path / "stopped.gif"
    assert main(["animate", "--trajectory", "line", "--law", "original", "--out", str(out)]) == 1
    with Image.open(out) as gif:
        assert gif.n_frames == 1


from mkrobot.emission.manifest import GenerateError  # noqa: E402


def _fast_figures(monkeypatch):
    """write_figures without the runs: one fixed PNG per scenario and a one-line study."""
    import mkrobot.reports.figures as figs

    monkeypatch.setattr(figs, "paper_figures", lambda progress=None: (
        [], {f"{s.stem}.png": b"\x89PNG\r\n\x1a\nfake" for s in figs.PAPER_SCENARIOS}))
    monkeypatch.setattr(figs, "conditions_study", lambda progress=None: "study\n")
    return figs


def test_figures_folder_keeps_foreign_files_and_refuses_to_replace_them(tmp_path, monkeypatch):
    figs = _fast_figures(monkeypatch)
    out = tmp_path / "figs"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    (out / "results.md").write_text("my own results")
    with pytest.raises(GenerateError, match="results.md"):
        figs.check_figures_folder(out)
    with pytest.raises(GenerateError, match="results.md"):
        figs.write_figures(out)
    assert (out / "results.md").read_text() == "my own results"
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "results.md"]
    figs.write_figures(out, force=True)
    assert (out / "notes.txt").read_text() == "mine"
    assert (out / "results.md").read_text().startswith("# Paper scenarios")
    assert (out / ".mkrobot-generated").is_file()
    figs.check_figures_folder(out)          # its own files may be replaced now
    figs.write_figures(out)
    (out / "conditions.md").write_text("edited by hand")
    with pytest.raises(GenerateError, match="conditions.md"):
        figs.check_figures_folder(out)


def test_figures_cli_refuses_before_the_work(tmp_path, monkeypatch, capsys):
    from mkrobot.cli import main

    figs = _fast_figures(monkeypatch)
    ran = []
    monkeypatch.setattr(figs, "paper_figures", lambda progress=None: ran.append(1) or ([], {}))
    out = tmp_path / "figs"
    out.mkdir()
    (out / "fig3_wide_ellipse_original.png").write_bytes(b"user's picture")
    assert main(["figures", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "fig3_wide_ellipse_original.png" in err[0] and not ran
    assert (out / "fig3_wide_ellipse_original.png").read_bytes() == b"user's picture"
