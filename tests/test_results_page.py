"""docs/results.md and docs/figures against a fresh ``mkrobot figures`` run: the tables and
figures are what the command writes today, and every number the page quotes is rebuilt from
those tables or from a short run (the long CVODES runs of its last section: ``mkrobot bench``,
section ``docs``). Each check is shown to fail on a planted change."""
import math
from pathlib import Path

import numpy as np
import pytest

from mkrobot.reports import doc_checks as dc

ROOT = Path(__file__).resolve().parent.parent
FIGURES = ROOT / "docs" / "figures"
PAGE = ROOT / "docs" / "results.md"

pytestmark = pytest.mark.slow

#: Numbers of the page that are not measurements (figure and equation numbers, parameters,
#: definitions); each phrase is removed before the page is searched for unquoted numbers.
EXEMPT = (
    "IFAC, 2003", "Figs. 3-7", "Fig. 3", "Fig. 4", "Figs. 5, 6", "Fig. 6", "Fig. 7",
    "eq. 8", "3x3", "k_i2 (y'' - y_d'')", "e''' + 20 e' + 20 e = 0",
    "`reltol = 1e-11` to within 1e-8 m", "except two of the last section", "`omega / 60", "N = 60", "| 60 (Fig. 4) |",
    "| 90 |", "| 120 |", "| 240 |", "| 1000 |", "from 90 up", "N = 90 to 240 at the second turnaround, t = 18 s",
    "h = 1, 10, 50 ms", "Ts = 1, 10, 20 ms", "reltol 1e-10, 1e-3, 1e-2", "reltol 3e-2",
    "(rtol 1e-3, atol 1e-6)", "RK45",
    "eps = 1e-4, 1e-3, 1e-2 and 1e-1", "The paper's eps = 0.01",
    "det D = eta123 = 0", "`cos(alpha) = -(l^2 + rc^2/2) / (R l)`",
    "P M^-1 (e1 + e2) = 0", "for alpha in (2.085, 0.0):", "s = np.zeros(8)", "s[4] = alpha",
    "[:, 0].round(4)", "alpha = 2.085: q column [1249.8757 1249.8757]",
    "alpha = 0.0: q column [0.3682 0.3682]", "alpha = 0", "np.zeros(8)",
    "section 2", "`mc (rc^2/2 + lc^2/3)`", "`mc (rc^2/4 + lc^2/3)`",
    "M11, M12, M21, M22", "M13, M23, M31, M32, M33", "`M33 - M13`", "`R l > l^2 + rc^2/2`",
    "within 1e-12 relative at 1000 states", "all five scenarios", "RK4 with a 1 ms step",
    "25 s, the paper's parameters", "`eps = 0.01`", "1.5x narrower",
)


def _quotes(results: dict, conditions: dict, line_run, probe, compare) -> list[str]:
    """Every quote of the page (but the long runs'), rebuilt from the regenerated tables
    (``results``, ``conditions``: ``{label: [status, *values]}``) and short runs."""
    R = {label.split(":")[0]: row for label, row in results.items()}
    # results.md columns after the status: t_end, final, max error, max u, max alpha,
    # min eta123, wheel reversals, direction reversals, theta change, theta travel
    final, maxerr, maxu, alpha, mineta = (lambda k, i=i: R[k][i] for i in (2, 3, 4, 5, 6))
    wheels, direction, change = (lambda k, i=i: R[k][i] for i in (7, 8, 9))
    f3, f4, f5, f6, f7 = "Fig. 3", "Fig. 4", "Fig. 5", "Fig. 6", "Fig. 7"
    C = {label: row for label, row in conditions.items()}
    cfinal = lambda label: float(C[label][2])  # noqa: E731
    rk4 = [label for label in C if label.startswith("RK4 h =")]
    zoh = [label for label in C if label.startswith("ZOH Ts =")]
    narrower = {n: (C[f"N = {n}, original"], C[f"N = {n}, robust"]) for n in (60, 90, 120, 240, 1000)}
    eps = [C[f"eps = {e:g}"] for e in (1e-4, 1e-3, 1e-2, 1e-1)]
    sf = lambda cell: dc.sci(float(cell))  # noqa: E731
    theta0, after = line_run
    assert after < 0.1 and R[f6][7] == R[f5][7] and R[f6][8] == R[f5][8]
    assert R[f4][7] == R[f3][7] and R[f4][8] == R[f3][8] == "0"
    from mkrobot.control.trajectories import OMEGA
    from mkrobot.emission.singularity import singular_angles
    from mkrobot.model import MKModel
    from mkrobot.params import RobotParams

    (alpha_star,) = [a for a in singular_angles(MKModel()) if a > 0]
    from mkrobot.derivation import hand_derived as H

    s = np.zeros(8)
    s[4] = 2.085
    near = H.input_map(s, RobotParams())[0, 0]
    s[4] = 0.0
    at_zero = H.input_map(s, RobotParams())[0, 0]
    ok_orig = [C[label] for label in C if label.startswith("CVODES reltol") and
               not label.endswith("0.03")]
    assert all(row[0] == "yes" for row in ok_orig) and "CV_TOO_MUCH_WORK" in C["CVODES reltol 0.03"][0]
    assert all(row[0] == "yes" for label in rk4 + zoh for row in [C[label]])
    failing = [narrower[n][0] for n in (90, 120, 240, 1000)]
    assert all(row[0].startswith("no: MK_SIM_DIVERGED") for row in failing)
    assert all(row[0] == "yes" for n in narrower for row in [narrower[n][1]])
    assert max(float(narrower[n][1][4]) for n in narrower) < 3.9
    peaks = [float(row[4]) for row in failing]
    assert [round(float(row[1]), 0) for row in failing[:3]] == [18.0] * 3
    return [
        f"final error {sf(final(f3))} m; max abs u {maxu(f3)} N m",
        f"final error {sf(final(f4))} m, but max abs u {maxu(f4)} N m and max abs alpha "
        f"{alpha(f4)} rad",
        f"final error {sf(final(f5))} m (wide), {sf(final(f6))} m (narrow); max error "
        f"{maxerr(f5)} / {maxerr(f6)} m",
        f"max abs u {maxu(f5)} vs {maxu(f3)} N m (wide), {maxu(f6)} vs {maxu(f4)} N m (narrow)",
        f"max abs alpha {alpha(f5)} vs {alpha(f3)} rad (wide), {alpha(f6)} vs {alpha(f4)} rad "
        "(narrow)",
        "(ground rotation changes sign {} and {} times) and the axle's direction reverses {} "
        "times".format(*wheels(f5).split(", "), direction(f5)),
        f"only the inner wheel reverses ({wheels(f3)}), the axle never ({direction(f3)})",
        f"theta changes by {change(f3)} rad (wide) and {change(f4)} rad (narrow) monotonically "
        f"(travel equals change) against {change(f5)} and {change(f6)} rad for the robust law",
        f"final error {sf(final(f7))} m; {direction(f7)} reversals; theta moves {theta0:.2f} -> "
        "pi/2 in the first second",
        "then stays within 0.1 rad",
        "stops at t = {} with `MK_ERR_SINGULAR`".format(
            "0" if float(R["(not in the paper)"][1]) == 0 and
            "MK_ERR_SINGULAR" in R["(not in the paper)"][0] else "?"),
        f"= {OMEGA / 60 * 1e3:.2f} mm/s`",
        f"smallest `|eta123|` is {float(mineta(f4)) * 1e3:.2f} mm/s",
        f"are {maxu(f4)} N m, {float(maxu(f4)) / float(maxu(f3)):.0f}x the wide ellipse's and "
        f"{float(maxu(f4)) / float(maxu(f6)):.0f}x the robust law's",
        f"completes; final error {dc.sci(min(cfinal(x) for x in rk4), 2)} to "
        f"{dc.sci(max(cfinal(x) for x in rk4), 2)} m |",
        f"completes; final error {dc.sci(min(cfinal(x) for x in zoh), 2)} to "
        f"{dc.sci(max(cfinal(x) for x in zoh), 2)} m; max abs u "
        f"{min(float(C[x][4]) for x in zoh):.0f} to {max(float(C[x][4]) for x in zoh):.0f} N m |",
        "CVODES gives up (`CV_TOO_MUCH_WORK`)",
        f"completes; final error {dc.sci(probe[0], 2)} m; min abs eta123 {probe[1] * 1e3:.2f} mm/s",
        f"N = 1000 at t = {float(narrower[1000][0][1]):.2f} s",
        f"completes, max abs u {narrower[60][0][4]} N m | completes, max abs u "
        f"{narrower[60][1][4]} N m |",
        *[f"diverges at t = {float(narrower[n][0][1]):.2f} s | completes, final error "
          f"{dc.sci(float(narrower[n][1][2]), 2)} m |" for n in (90, 120, 240, 1000)],
        f"with final errors {dc.sci(min(float(r[2]) for r in eps), 2)} to "
        f"{dc.sci(max(float(r[2]) for r in eps), 2)} m",
        f"falls as eps grows: {eps[0][4]}, {eps[1][4]}, {eps[2][4]} and {eps[3][4]} N m",
        f"at alpha = +-{alpha_star:.4f} rad (about {round(math.degrees(alpha_star), -1):.0f} "
        "degrees of body swing)",
        f"(max abs alpha {max(float(row[5]) for row in R.values())} rad)",
        f"It is {near:.2e} N m per m/s^2 there, {at_zero:.2f} at alpha = 0.".replace("e+03", "e3"),
        f"(M11, M12, M21, M22 differ by {dc.sci(compare['moment'], 2)} kg m^2)",
        f"controller derived for that plant fails within {compare['derived_fails']:.2f} s",
        f"reproduces every entry of the print to {compare['printed']:.0e} relative",
        f"with torques of 1e{math.floor(math.log10(min(peaks)))} to "
        f"1e{math.floor(math.log10(max(peaks)))} N m",
        f"max abs u below {math.ceil(max(float(narrower[n][1][4]) for n in narrower) * 10) / 10:g}"
        " N m",
    ]


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    """A fresh ``mkrobot figures`` folder, the Fig. 7 run, the RK45 probe and the model
    comparisons (about a minute)."""
    from mkrobot.reports.figures import write_figures
    from mkrobot.simulation.simulate import SimulationOptions, simulate

    out = tmp_path_factory.mktemp("figures")
    write_figures(out)
    line = dc.first_second_heading(simulate(SimulationOptions("line", "robust")))
    return out, line, _rk45_probe(), _comparisons()


def _rk45_probe() -> tuple[float, float]:
    """The original law on the narrow ellipse by SciPy's RK45 at ode45's defaults: (final
    error [m], min |eta123| [m/s])."""
    integrate = pytest.importorskip("scipy.integrate")
    import casadi as ca

    from mkrobot.control.trajectories import get_trajectory
    from mkrobot.model import MKModel
    from mkrobot.simulation.reference_loop import closed_loop_function
    from mkrobot.simulation.simulate import SimulationOptions

    o = SimulationOptions("narrow_ellipse", "original")
    loop = closed_loop_function(MKModel(), "original")
    z, t = ca.SX.sym("z", 9), ca.SX.sym("t")
    path = get_trajectory("narrow_ellipse")
    sdot, qdot, _ = loop(z[:8], z[8], path.reference_function()(t), ca.DM(o.effective_gains.as_tuple()),
                         ca.DM(o.damping))
    rate = ca.Function("rate", [t, z], [ca.vertcat(sdot, qdot)])
    sol = integrate.solve_ivp(lambda tt, zz: np.array(rate(tt, zz)).ravel(), (0.0, o.t_end),
                              np.r_[o.start, o.q0], method="RK45", rtol=1e-3, atol=1e-6)
    assert sol.status == 0
    S, ref = sol.y.T, path.sample(sol.t)
    return (float(np.hypot(*(S[-1, :2] - ref[-1, :2]))),
            float(np.abs(S[:, 5:8].sum(axis=1)).min()))


def _comparisons() -> dict:
    """The print against the derived models, and where the derived controller of the axle
    fails (the rigid robot's default, the body point, does not: docs/outputs.md)."""
    from mkrobot.model import MKModel
    from mkrobot.model.mechanics import DerivedModel
    from mkrobot.model.mechanics.compare import compare_models
    from mkrobot.model.mechanics.examples import paper_printed_robot, paper_robot
    from mkrobot.simulation.simulate import SimulationOptions, simulate

    physical = DerivedModel(paper_robot())
    moments = [d.max_abs_difference for d in compare_models(physical, MKModel())
               if d.term == "M" and d.index in ((0, 0), (0, 1), (1, 0), (1, 1))]
    printed = max(d.max_rel_difference for d in compare_models(
        DerivedModel(paper_printed_robot()), MKModel()))
    ends = [simulate(SimulationOptions(trajectory, law, output="axle"), model=physical)
            for trajectory, law in (("wide_ellipse", "original"), ("narrow_ellipse", "original"),
                                    ("wide_ellipse", "robust"), ("narrow_ellipse", "robust"),
                                    ("line", "robust"))]
    assert not any(r.completed for r in ends)
    assert max(moments) - min(moments) < 1e-12 * max(moments)
    return {"moment": max(moments), "printed": printed,
            "derived_fails": max(float(r.t[-1]) for r in ends)}


def _tables(folder: Path) -> tuple[dict, dict]:
    return (dc.parse_table((folder / "results.md").read_text(), 10),
            dc.parse_table((folder / "conditions.md").read_text(), 5))


def test_tables_are_what_mkrobot_figures_writes(fresh):
    out, *_ = fresh
    for name in ("results.md", "conditions.md"):
        assert (out / name).read_text() == (FIGURES / name).read_text(), (
            f"docs/figures/{name} differs from mkrobot figures: rerun "
            "mkrobot figures --out docs/figures")


def _skip_unless_drawn_by_this_matplotlib(pngs) -> None:
    """The figures are compared pixel for pixel with the matplotlib that drew the checked-in
    ones (its version is in each PNG); another version may draw the same data a few pixels
    apart."""
    import matplotlib
    from PIL import Image

    drawn_by = {Image.open(FIGURES / name).info.get("Software", "") for name in pngs}
    if drawn_by != {f"Matplotlib version{matplotlib.__version__}, https://matplotlib.org/"}:
        pytest.skip(f"docs/figures drawn by {drawn_by}, this is matplotlib "
                    f"{matplotlib.__version__}")


def test_figures_are_what_mkrobot_figures_writes(fresh):
    from PIL import Image

    out, *_ = fresh
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert len(pngs) == 6
    _skip_unless_drawn_by_this_matplotlib(pngs)
    for name in pngs:
        a = np.asarray(Image.open(out / name).convert("RGB"))
        b = np.asarray(Image.open(FIGURES / name).convert("RGB"))
        assert a.shape == b.shape and np.array_equal(a, b), (
            f"docs/figures/{name} differs from mkrobot figures in "
            f"{int(np.any(a != b, axis=-1).sum()) if a.shape == b.shape else 'shape'} pixels")


def test_every_number_of_the_page_is_rebuilt(fresh):
    """Each quote rebuilt from the fresh tables and runs stands in the page; no number of
    the page is outside a quote or an exempt phrase; the page's RK4-CVODES bound is the
    test's."""
    import inspect

    import test_simulation

    source = inspect.getsource(test_simulation.test_rk4_matches_cvodes)
    assert "reltol=1e-11" in source and "diff[:, :2].max() < 1e-8" in source
    out, line, probe, compare = fresh
    quotes = _quotes(*_tables(out), line, probe, compare)
    page = PAGE.read_text()
    assert dc.missing_quotes(page, quotes) == []
    assert dc.missing_quotes(page, dc.LONG_RUN_QUOTES) == []
    left = dc.unquoted_numbers(page, [*quotes, *dc.LONG_RUN_QUOTES], EXEMPT)
    assert left == [], dc.unquoted_numbers(page, [*quotes, *dc.LONG_RUN_QUOTES], EXEMPT, 40)


def test_a_changed_number_or_an_unchecked_one_is_found(fresh):
    """The control: one digit changed in a quote, and a number outside every quote."""
    out, line, probe, compare = fresh
    quotes = _quotes(*_tables(out), line, probe, compare)
    page = PAGE.read_text()
    changed = page.replace("max abs u 56.6 N m and", "max abs u 56.7 N m and")
    assert changed != page and dc.missing_quotes(changed, quotes) != []
    extra = page + "\nThe robot weighs 12.5 kg.\n"
    assert dc.unquoted_numbers(extra, [*quotes, *dc.LONG_RUN_QUOTES], EXEMPT) == ["12.5"]


def test_the_page_snippet_runs_as_written(tmp_path):
    from test_docs import run_walkthrough

    outputs = run_walkthrough(PAGE, tmp_path)
    assert len(outputs) == 1


def test_animations_are_what_mkrobot_animate_writes(tmp_path):
    """docs/animations, frame by frame and pixel for pixel (the README's command); an
    animation of another scenario in a file's place is found."""
    import shutil

    _skip_unless_drawn_by_this_matplotlib(sorted(p.name for p in FIGURES.glob("fig*.png")))
    assert dc.animation_differences() == {f"{stem}.gif": 0 for stem, _, _ in dc.ANIMATED}
    shutil.copy(dc.ANIMATIONS / "fig4_narrow_ellipse_original.gif",
                tmp_path / "fig3_wide_ellipse_original.gif")
    (wrong,) = dc.animation_differences(tmp_path, only=("fig3_wide_ellipse_original",)).values()
    assert wrong is None or wrong > 1000


def test_mechanics_table_rows_are_rebuilt_as_the_page_writes_them():
    """The bench's check of docs/mechanics.md's closed-loop table: rows rebuilt from outcomes
    with the page's values are the page's rows; one run a hundredth of a second later is not."""
    from types import SimpleNamespace as Run

    done = lambda e: Run(completed=True, final_error=e, t_end=25.0, max_error=0.1)  # noqa: E731
    fails = lambda t, m=0.2: Run(completed=False, final_error=0.1, t_end=t, max_error=m)  # noqa: E731
    outcomes = {
        "paper_printed.toml": [done(1.39e-6), done(1.40e-6), done(7.34e-3), done(1.49e-3),
                               done(1.36e-4)],
        "ablation/printed_sign.toml": [done(4.11e-6), done(1.61e-5), done(7.35e-3),
                                       done(1.49e-3), done(1.36e-4)],
        "ablation/printed_moments.toml": [fails(6.59), fails(6.55), fails(11.25), fails(11.64),
                                          fails(10.00)],
        "paper.toml": [fails(6.59, 0.2), fails(6.55, 0.2), fails(11.25, 0.38), fails(11.64, 0.32),
                       fails(10.00, 0.34)]}
    page = (ROOT / "docs" / "mechanics.md").read_text().splitlines()
    rows = [dc._mechanics_row(label, path, outcomes[path], k == 0)
            for k, (label, path) in enumerate(dc.MECHANICS_PLANTS)]
    assert all(row in page for row in rows), [r for r in rows if r not in page]
    outcomes["paper.toml"][0] = fails(6.60, 0.2)
    assert dc._mechanics_row("the paper's text", "paper.toml", outcomes["paper.toml"],
                             False) not in page
