"""The experiment log of a simulated run: what its controller saw and what it applied.

With sensors (``--sensors``) the controller saw the state estimator's output, which the loop
records (``seen``), and the log carries the raw readings beside it. Without them, the C loop records the true state and the applied torque of every sample; what the
controller saw is the true state with the run's noise (its seeded stream, drawn in the
loop's order: per sample, one deviate per state component whose group has noise) and the
encoders' rounding (``simulation/conditions.py``, ``runtime/csrc/mk_sim.c``, ``measure``).
:func:`measured_states` replays that from the conditions, with the loop's own generator
(its Python twin, ``simulation.reference_loop.Xoshiro``); the tests check the replay against
the controller's torque.
"""
from __future__ import annotations

import math

import numpy as np

from mkrobot.identification.log import ExperimentLog
from mkrobot.simulation.conditions import Conditions
from mkrobot.simulation.reference_loop import Xoshiro

#: Noise group of each state component: position, angle, speed (``mk_sim.c``).
NOISE_GROUP = (0, 0, 1, 1, 1, 2, 2, 2)


class RecordError(ValueError):
    """A run whose log cannot be written (not sampled, rows skipped); one line."""


def measured_states(states: np.ndarray, sample_index: np.ndarray,
                    conditions: Conditions) -> np.ndarray:
    """What a sampled controller saw of ``states`` (rows at samples ``sample_index``,
    increasing, from 0) under ``conditions``."""
    std = np.array([conditions.noise_std[g] for g in NOISE_GROUP])
    noisy = np.flatnonzero(std > 0)
    meas = np.array(states, dtype=float, copy=True)
    if len(noisy):
        rng = Xoshiro(conditions.noise_seed)
        count = (int(sample_index[-1]) + 1) * len(noisy)
        deviates = np.array([rng.normal() for _ in range(count)]).reshape(-1, len(noisy))
        meas[:, noisy] += std[noisy] * deviates[sample_index]
    if conditions.encoder_counts:
        count = 2 * math.pi / conditions.encoder_counts
        meas[:, 2:4] = np.floor(meas[:, 2:4] / count + 0.5) * count
    return meas


def log_of_run(result, source: str = "simulation") -> ExperimentLog:
    """The log of a :class:`~mkrobot.simulation.simulate.SimulationResult`: every sample's
    time, applied torque, measured and true state.

    Raises
    ------
    RecordError
        For a run without a sample time (the torque is not held between samples), or one
        that kept only every k-th row.
    """
    options = result.options
    if options.sample_time is None:
        raise RecordError("a log needs a sampled controller (--sample-time): its torque is "
                          "held from sample to sample")
    if options.record_every != 1:
        raise RecordError("a log needs every sample (--record-every 1)")
    raw = None
    if options.measured_by_sensors and result.seen is not None:
        # with sensors the controller saw the estimator's state, and the raw readings are
        # the loop's own (counts, gyro, accelerometer)
        measured = np.asarray(result.seen, dtype=float)
        raw = np.asarray(result.raw, dtype=float)
    else:
        index = np.rint(result.t / options.sample_time).astype(np.int64)
        measured = measured_states(result.states, index, options.conditions)
    return ExperimentLog(np.asarray(result.t, dtype=float), np.asarray(result.u, dtype=float),
                         measured, np.asarray(result.states, dtype=float), (), source, raw)


__all__ = ["RecordError", "log_of_run", "measured_states"]
