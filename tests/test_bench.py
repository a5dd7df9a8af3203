"""Benchmark layer: the peer is the same law, the harness builds and counts. No timing asserts."""
import shutil

import numpy as np
import pytest

from codegen.emit import count_operations
from mkrobot.reports import bench
from mkrobot.emission.exports import exported_kernels, reference_functions
from mkrobot.model import MKModel


def test_peer_is_the_same_law(model):
    peers = bench.peer_functions(model)
    ref = reference_functions(model)
    rng = np.random.default_rng(9)
    for _ in range(20):
        s, q, r = rng.uniform(-1, 1, 8), rng.uniform(-2, 2), rng.uniform(-1, 1, 8)
        gains, eps = np.array([7.0, 20, 20, 7, 20, 20]), np.array([0.01, 0.02])
        for got, want in zip(peers["robust"](s, q, r, gains, eps), ref["control_robust"](s, q, r, gains, eps)):
            np.testing.assert_allclose(np.array(got), np.array(want), rtol=1e-12, atol=1e-12)


def test_control_step_divisions(model):
    kernels = {k.name: k.function for k in exported_kernels(model)}
    for name in ("control_original", "control_robust"):
        assert count_operations(kernels[name])["div"] <= 4


@pytest.fixture(scope="module")
def harness(tmp_path_factory):
    return bench.build_harness(tmp_path_factory.mktemp("bench"), MKModel())


def test_harness_times_every_entry(harness):
    times = bench.time_per_call(harness, calls=500)
    assert set(times) == set(bench.TIMED)
    assert all(t > 0 for t in times.values())


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind not installed (apt)")
def test_callgrind_counts_are_deterministic(harness):
    a = bench.callgrind_instructions(harness, "mk_control_f64", calls=200)
    b = bench.callgrind_instructions(harness, "mk_control_f64", calls=200)
    peer = bench.callgrind_instructions(harness, "peer_control_original_f64", calls=200)
    assert a == b and a > 100 and peer > 100
