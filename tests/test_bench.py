"""Benchmark layer: the bridge replays the derivation exactly, every contender agrees with the
reference before it is timed, the harness builds and counts. No timing asserts."""
import shutil

import casadi as ca
import numpy as np
import pytest

from codegen.emit import count_operations
from mkrobot.emission.exports import exported_kernels, reference_functions
from mkrobot.model import MKModel
from mkrobot.reports import bench
from mkrobot.reports.peers import (casadi as casadi_peer, closed_loop, cortex_m4f, hand, harness,
                                   natural, symforce, wrenfold)
from mkrobot.reports.peers.bridge import BridgeError, SymbolicOps, translate
from mkrobot.runtime.compiled import DEFAULT_GENERATED
from mkrobot.simulation.simulate import SimulationOptions

CASADI_OPS = SymbolicOps(constant=ca.SX, sin=ca.sin, cos=ca.cos, sqrt=ca.sqrt)


@pytest.fixture(scope="module")
def reference():
    return reference_functions(MKModel())


def _replayed(fn, ops):
    args = [ca.SX.sym(fn.name_in(i), fn.nnz_in(i)) for i in range(fn.n_in())]
    outs = translate(fn, [[a[j] for j in range(a.numel())] for a in args], ops)
    return ca.Function("replayed", args, [ca.vertcat(*o) for o in outs])


@pytest.mark.parametrize("name", ["decoupling", "control_robust", "dynamics"])
def test_bridge_replays_the_derivation_exactly(reference, name):
    fn = reference[name]
    replayed = _replayed(fn, CASADI_OPS)
    broken = _replayed(fn, SymbolicOps(constant=ca.SX, sin=ca.cos, cos=ca.sin, sqrt=ca.sqrt))
    rows = harness.input_rows(20, seed=3)
    worst_broken = 0.0
    for row in rows:
        args = harness.arguments(row, name)
        want = np.concatenate([np.ravel(np.array(o)) for o in fn.call(args)])
        got = np.concatenate([np.ravel(np.array(o)) for o in replayed.call(args)])
        np.testing.assert_array_equal(got, want)
        bad = np.concatenate([np.ravel(np.array(o)) for o in broken.call(args)])
        worst_broken = max(worst_broken, float(np.abs(bad - want).max()))
    assert worst_broken > 1e-3  # the comparison sees a wrong translation


def test_bridge_rejects_what_it_cannot_translate():
    x = ca.SX.sym("x")
    with pytest.raises(BridgeError, match="operation"):
        translate(ca.Function("f", [x], [ca.exp(x)]), [[x]], CASADI_OPS)
    with pytest.raises(BridgeError, match="needs 1"):
        translate(ca.Function("f", [x], [x]), [[x, x]], CASADI_OPS)


def _casadi_algebra(ops=CASADI_OPS):
    def jacobian(exprs, variables):
        J = ca.jacobian(ca.vertcat(*exprs), ca.vertcat(*variables))
        return [[J[i, j] for j in range(J.size2())] for i in range(J.size1())]

    return natural.Algebra(ops, symbols=lambda name, n: [ca.SX.sym(f"{name}{i}") for i in range(n)],
                           jacobian=jacobian,
                           subs=lambda e, pairs: ca.substitute(e, ca.vertcat(*[p for p, _ in pairs]),
                                                               ca.vertcat(*[v for _, v in pairs])))


@pytest.mark.parametrize("name", natural.FUNCTIONS)
def test_natural_derivation_is_the_plain_one(reference, name):
    """The derivation the peers get (Jacobians, adjugate inverses: ``peers.natural``), run on
    CasADi's own symbols, computes the plain derivation (jtimes, solve) to 1e-12; with sin and
    cos swapped in the model's closed forms it does not."""
    fn = reference[name]
    worst = {}
    for label, algebra in (("ok", _casadi_algebra()), ("broken", _casadi_algebra(
            SymbolicOps(constant=ca.SX, sin=ca.cos, cos=ca.sin, sqrt=ca.sqrt)))):
        args = [ca.SX.sym(fn.name_in(i), fn.nnz_in(i)) for i in range(fn.n_in())]
        outs = natural.derive_function(MKModel(), algebra, name,
                                       [[a[j] for j in range(a.numel())] for a in args])
        mine = ca.Function("mine", args, [ca.vertcat(*o) for o in outs])
        worst[label] = 0.0
        for row in harness.input_rows(30, seed=5):
            a = harness.arguments(row, name)
            want = np.concatenate([np.ravel(np.array(o)) for o in fn.call(a)])
            got = np.concatenate([np.ravel(np.array(o)) for o in mine.call(a)])
            worst[label] = max(worst[label], float(np.max(np.abs(got - want) / (1 + np.abs(want)))))
    assert worst["ok"] <= 1e-12 and worst["broken"] > 1e-3, worst


def test_hand_floor_is_for_the_printed_model_only(tmp_path):
    from mkrobot.model.mechanics import DerivedModel
    from mkrobot.model.mechanics.examples import paper_robot

    assert [e.symbol for e in hand.write_sources(MKModel(), tmp_path).entries] == [
        "bench_hand_control_robust_f64", "bench_hand_control_robust_f32"]
    with pytest.raises(ValueError, match="printed model"):
        hand.write_sources(DerivedModel(paper_robot()), tmp_path)


def test_casadi_peer_is_the_same_law(reference):
    peer = casadi_peer.peer_function(reference["control_robust"])
    for row in harness.input_rows(20, seed=9):
        args = harness.arguments(row, "control_robust")
        for got, want in zip(peer.call(args), reference["control_robust"].call(args)):
            np.testing.assert_allclose(np.array(got), np.array(want), rtol=1e-12, atol=1e-12)


def test_control_step_divisions():
    kernels = {k.name: k.function for k in exported_kernels(MKModel())}
    for name in ("control_original", "control_robust"):
        assert count_operations(kernels[name])["div"] <= 4


def test_missing_peer_is_reported_as_skipped(tmp_path, monkeypatch):
    monkeypatch.setattr(wrenfold, "available", lambda: "wrenfold not installed")
    monkeypatch.setattr(symforce, "available", lambda: "symforce not installed")
    sources, skipped = bench.contender_sources(MKModel(), tmp_path)
    assert skipped == {"wrenfold": "wrenfold not installed", "symforce": "symforce not installed"}
    assert {e.contender for s in sources for e in s.entries} == {
        "mkrobot_api", "mkrobot_kernel", "casadi", "hand"}


@pytest.fixture(scope="module")
def built(tmp_path_factory, reference):
    folder = tmp_path_factory.mktemp("bench")
    sources, skipped = bench.contender_sources(MKModel(), folder)
    exe, entries = harness.build(folder, sources, DEFAULT_GENERATED)
    rows = harness.input_rows()
    rows_file = harness.write_rows(rows, folder / "rows.txt")
    return exe, entries, rows_file, harness.reference_outputs(reference, rows), skipped


@pytest.mark.slow
def test_every_contender_agrees_with_the_reference(built):
    exe, entries, rows_file, expected, skipped = built
    contenders = {e.contender for e in entries}
    assert {"mkrobot_api", "mkrobot_kernel", "casadi"} <= contenders
    assert contenders | set(skipped) >= {"wrenfold", "symforce"}
    for a in harness.check(exe, rows_file, entries, expected):
        assert a.agrees, (a.entry.symbol, a.relative_error)


@pytest.mark.slow
def test_a_disagreeing_entry_is_caught(built):
    exe, entries, rows_file, expected, _ = built
    wrong = {k: v * (1 + 1e-6) + 1e-6 for k, v in expected.items()}
    f64 = [e for e in entries if e.precision == "f64"]
    assert not any(a.agrees for a in harness.check(exe, rows_file, f64, wrong))


@pytest.mark.slow
def test_harness_times_every_entry(built):
    exe, entries, rows_file, _, _ = built
    names = [e.symbol for e in entries]
    times = harness.time_per_call(exe, rows_file, names, calls=200)
    assert set(times) == set(names) and all(t > 0 for t in times.values())


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind not installed (apt)")
@pytest.mark.slow
def test_callgrind_counts_are_deterministic(built):
    exe, entries, rows_file, _, _ = built
    names = ["bench_mkrobot_api_control_robust_f64", "bench_casadi_control_original_f64"]
    a = harness.callgrind_instructions(exe, rows_file, names, calls=200)
    b = harness.callgrind_instructions(exe, rows_file, names, calls=200)
    assert a == b and all(v > 100 for v in a.values())


def test_ratios_pick_the_best_peer():
    row = {"casadi": {"instructions": 1200.0, "ns": 100.0},
           "wrenfold": {"instructions": 1000.0, "ns": 90.0},
           "mkrobot_api": {"instructions": 800.0, "ns": 60.0},
           "mkrobot_kernel": {"instructions": 700.0, "ns": 50.0}}
    bench._add_ratios(row)
    assert row["best_peer"] == "wrenfold"
    assert row["mkrobot_api/best instructions"] == pytest.approx(0.8)
    assert row["mkrobot_kernel/best time"] == pytest.approx(50 / 90)


@pytest.mark.slow
def test_closed_loop_peer_runs_the_same_loop(tmp_path):
    """The peer and mkrobot's loop (its fused kernel) give the same states to 1e-9; both are
    timed and, with valgrind, counted (deterministic: the same count twice)."""
    options = SimulationOptions("wide_ellipse", "robust", t_end=2.0)
    c = closed_loop.compare(tmp_path, options, repeats=1)
    assert c.steps == 2000
    assert c.max_state_difference <= 1e-9
    assert c.peer_s > 0 and c.mkrobot_s > 0
    if shutil.which("valgrind"):
        assert c.peer_instructions > 1000 and c.mkrobot_instructions > 1000
        again = closed_loop.instructions(tmp_path, options, MKModel())
        assert again == (c.peer_instructions, c.mkrobot_instructions)


def test_closed_loop_peer_refs_are_the_stage_samples():
    options = SimulationOptions("wide_ellipse", "robust", t_end=0.01)
    refs = closed_loop.stage_references(options)
    assert refs.shape == (24, 10)
    np.testing.assert_array_equal(refs[16:, 0], refs[:8, 1])  # ref at t + h starts step 2


@pytest.mark.slow
def test_broken_symmetry_section_counts_both_models_against_their_own_references():
    """The section builds the paper's generated/ and a broken-symmetry model's beside it,
    checks each against its own plain derivation and reports the control step's ratio; a
    model fed the wrong reference (the paper's C counted as the lateral model's) disagrees."""
    from mkrobot.model.lateral import LateralOffsetModel
    from mkrobot.reports import bench_symmetry

    result = bench_symmetry.run()
    assert result["disagreeing"] == []
    entries = {row["entry"]: row for row in result["rows"]}
    assert {"mkrobot_api control_robust f64", "mkrobot_kernel dynamics f32"} <= entries.keys()
    if shutil.which("valgrind"):
        ratio = result["control_step_ratio"]["f64"]
        assert ratio == entries["mkrobot_api control_robust f64"]["ratio"] and ratio > 1.0
        assert result["meets_target"]["f64"] == (ratio <= bench_symmetry.TARGET)
    lines = bench_symmetry.format_lines(result)
    assert any(line.startswith("control step f64") for line in lines)
    with __import__("tempfile").TemporaryDirectory() as tmp:
        _, bad = bench_symmetry._counts(LateralOffsetModel(), DEFAULT_GENERATED,
                                        __import__("pathlib").Path(tmp))
    assert bad


@pytest.mark.slow
@pytest.mark.skipif(cortex_m4f.missing() is not None, reason=str(cortex_m4f.missing()))
def test_m4f_table_checks_every_entry_on_the_target(tmp_path, reference):
    """Every f32 entry built for the Cortex-M4F agrees with the reference on the target and is
    counted at every row, deterministically; a wrong expected output makes it disagree."""
    sources, _ = bench.contender_sources(MKModel(), tmp_path)
    robust = [_only(s, "control_robust") for s in sources
              if {e.contender for e in s.entries} & {"mkrobot_api", "casadi", "hand"}]
    first = cortex_m4f.counts(robust, DEFAULT_GENERATED, reference, n_rows=3)
    again = cortex_m4f.counts(robust, DEFAULT_GENERATED, reference, n_rows=3)
    assert {c.entry.contender for c in first} >= {"mkrobot_api", "casadi", "hand"}
    assert all(c.agrees and c.worst >= c.mean > 50 for c in first)
    assert [(c.worst, c.mean) for c in first] == [(c.worst, c.mean) for c in again]
    table = cortex_m4f.report(first, bench.PEERS, "mkrobot_api", "mkrobot_kernel", "hand")
    (row,) = table["table"]
    assert row["best_peer"] in bench.PEERS and row["mkrobot_api/best"] < 1

    wrong = {**reference}
    scaled = ca.Function("scaled", reference["control_robust"].sx_in(),
                         [2 * o for o in reference["control_robust"].call(
                             reference["control_robust"].sx_in())])
    wrong["control_robust"] = scaled
    bad = cortex_m4f.counts(robust[:1], DEFAULT_GENERATED, wrong, n_rows=2)
    assert bad and not any(c.agrees for c in bad)


def _only(sources, function):
    """``sources`` with only the f32 entries of ``function``."""
    import dataclasses

    return dataclasses.replace(sources, entries=tuple(
        e for e in sources.entries if e.function == function and e.precision == "f32"))


def test_performance_page_tables_are_compared_with_a_bench_run():
    """The bench's docs section compares every cell of performance.md's instruction tables
    with its own counts: a run that measured the page's numbers agrees, one that measured one
    instruction more somewhere is reported there, a contender it did not run is not compared."""
    from mkrobot.reports import doc_checks

    tables = doc_checks.performance_tables()
    assert set(tables) == {"x86-64 f64", "M4F f32"}
    assert tables["x86-64 f64"]["control_robust"]["mkrobot_api"] > 0
    peers = {"table": [{"function": f, "precision": "f64",
                        **{c: {"instructions": float(v)} for c, v in cells.items()}}
                       for f, cells in tables["x86-64 f64"].items()],
             "m4f": {"table": [{"function": f, **{c: {"worst": v} for c, v in cells.items()}}
                               for f, cells in tables["M4F f32"].items()]}}
    assert doc_checks.performance_differences(peers) == []
    peers["m4f"]["table"][0]["mkrobot_api"]["worst"] += 1
    del peers["table"][0]["casadi"]
    found = doc_checks.performance_differences(peers)
    assert len(found) == 1 and found[0].startswith("M4F f32 decoupling mkrobot_api")
