"""The C closed loop (``csrc/mk_sim.c``) through ctypes: the configuration and metrics
structs, and a :class:`Loop` whose calls are prepared once per library.

A run is fed the reference in chunks (:data:`CHUNK_STEPS` steps at a time), so its memory
does not grow with its length; rows are copied out only when asked.
"""
from __future__ import annotations

import ctypes
import time
from dataclasses import dataclass
from functools import lru_cache
from typing import Callable, Iterator

import numpy as np

from mkrobot.runtime.compiled import DEFAULT_GENERATED, load_controller

MAX_PLANT_PARAMS = 32
#: Entries of a row of raw readings (``MK_SIM_RAW``).
RAW = 8
#: Steps (or samples) per call into C when a run is long; a short run is one call.
CHUNK_STEPS = 1 << 16

_c_double_p = ctypes.POINTER(ctypes.c_double)
_c_int64_p = ctypes.POINTER(ctypes.c_int64)


class SensorConfig(ctypes.Structure):
    """``mk_sensor_config`` (``csrc/mk_sensors.h``)."""

    _fields_ = [
        ("counts_per_turn", ctypes.c_double), ("imu_geometry", ctypes.c_double * 7),
        ("gyro_std", ctypes.c_double), ("gyro_bias", ctypes.c_double * 3),
        ("gyro_walk_std", ctypes.c_double), ("gyro_full_scale", ctypes.c_double),
        ("gyro_resolution", ctypes.c_double), ("acc_std", ctypes.c_double),
        ("acc_bias", ctypes.c_double * 3), ("acc_full_scale", ctypes.c_double),
        ("acc_resolution", ctypes.c_double),
    ]


class SimConfig(ctypes.Structure):
    """``mk_sim_config`` (see ``csrc/mk_sim.h`` for each field's meaning and unit)."""

    _fields_ = [
        ("n_steps", ctypes.c_int64), ("record_every", ctypes.c_int64),
        ("use_f32", ctypes.c_int32), ("sampled", ctypes.c_int32),
        ("substeps", ctypes.c_int32), ("plant", ctypes.c_int32),
        ("delay_samples", ctypes.c_int32), ("encoder_counts", ctypes.c_int32),
        ("h", ctypes.c_double), ("divergence_limit", ctypes.c_double),
        ("error_limit", ctypes.c_double), ("metrics_after", ctypes.c_double),
        ("torque_limit", ctypes.c_double), ("torque_rate_limit", ctypes.c_double),
        ("noise_std", ctypes.c_double * 3), ("noise_seed", ctypes.c_uint64),
        ("disturbance", ctypes.c_double * 3), ("disturbance_start", ctypes.c_double),
        ("q0", ctypes.c_double), ("s0", ctypes.c_double * 8), ("gains", ctypes.c_double * 6),
        ("eps", ctypes.c_double * 2), ("plant_params", ctypes.c_double * MAX_PLANT_PARAMS),
        ("extended", ctypes.c_int32), ("pad", ctypes.c_int32), ("ext_gains", ctypes.c_double * 8),
        ("ext_bandwidth", ctypes.c_double * 2), ("antiwindup_residual", ctypes.c_double),
        ("sensors", ctypes.c_int32), ("predict", ctypes.c_int32), ("sensor", SensorConfig),
        ("est_gains", ctypes.c_double * 72), ("est_imu_position", ctypes.c_double * 3),
    ]


class SimMetrics(ctypes.Structure):
    """``mk_sim_metrics``: how a run ended and what it measured."""

    _fields_ = [
        ("last_index", ctypes.c_int64), ("rows", ctypes.c_int64), ("rows_after", ctypes.c_int64),
        ("fail_code", ctypes.c_int32), ("finished", ctypes.c_int32),
        ("t_last", ctypes.c_double), ("final_error", ctypes.c_double),
        ("max_error", ctypes.c_double), ("max_error_after", ctypes.c_double),
        ("sum_sq_error_after", ctypes.c_double), ("peak_torque", ctypes.c_double),
        ("max_abs_alpha", ctypes.c_double), ("min_abs_eta123", ctypes.c_double),
        ("sum_sq_torque", ctypes.c_double),
    ]

    def as_dict(self) -> dict:
        """The fields as a plain dictionary."""
        return {name: getattr(self, name) for name, _ in self._fields_}


def make_config(**values) -> SimConfig:
    """A :class:`SimConfig` from field values (sequences for the array fields, a mapping of
    field values for ``sensor``)."""
    config = SimConfig()
    _fill(config, values)
    return config


def _fill(config, values) -> None:
    for name, value in values.items():
        field = getattr(config, name)
        if isinstance(field, ctypes.Structure):
            _fill(field, value)
        elif isinstance(field, ctypes.Array):
            if len(value) > len(field):
                raise ValueError(f"{name}: at most {len(field)} values, got {len(value)}")
            for i, v in enumerate(value):
                field[i] = v
        else:
            setattr(config, name, value)


@dataclass
class Rows:
    """Rows copied out of a run: step index, state, q, applied torque, the tracked output's
    own controller states (``xi``; no columns for the axle), the raw readings and the state
    the controller saw (sampled runs; the true state in continuous ones)."""

    k: np.ndarray
    s: np.ndarray
    q: np.ndarray
    u: np.ndarray
    xi: np.ndarray = None
    raw: np.ndarray = None     #: raw readings (counts[2], gyro[3], acc[3]); 0 without sensors
    seen: np.ndarray = None    #: the state the controller saw (measured or estimated)


class Loop:
    """The closed loop of one compiled library; the ctypes calls are prepared once."""

    def __init__(self, library: ctypes.CDLL):
        sizeof = library.mk_sim_sizeof
        sizeof.restype, sizeof.argtypes = ctypes.c_size_t, [ctypes.c_int]
        for which, struct in ((0, SimConfig), (1, SimMetrics)):
            if sizeof(which) != ctypes.sizeof(struct):
                raise RuntimeError(f"{struct.__name__}: layout differs from mk_sim.h "
                                   f"({ctypes.sizeof(struct)} != {sizeof(which)} bytes)")
        self._state_size = sizeof(2)
        self._start = library.mk_sim_start
        self._start.restype = ctypes.c_int
        self._start.argtypes = [ctypes.POINTER(SimConfig), ctypes.c_void_p]
        self._advance = library.mk_sim_advance
        self._advance.restype = ctypes.c_int64
        self._advance.argtypes = [ctypes.POINTER(SimConfig), ctypes.c_void_p, _c_double_p,
                                  ctypes.c_int64, _c_int64_p, _c_double_p, _c_double_p,
                                  _c_double_p, _c_double_p, _c_double_p, _c_double_p,
                                  ctypes.c_int64]
        own = library.mk_sim_own_states
        own.restype, own.argtypes = ctypes.c_int, []
        self.own_states = int(own())
        self._read = library.mk_sim_read
        self._read.restype = None
        self._read.argtypes = [ctypes.c_void_p, ctypes.POINTER(SimMetrics)]

    def run(self, config: SimConfig, reference: Callable[[int, int], np.ndarray],
            capacity: int = 0, on_chunk: Callable[[int], None] | None = None
            ) -> tuple[SimMetrics, Rows | None, float]:
        """Run ``config`` to its end: ``(metrics, rows or None, seconds spent in C)``.

        Parameters
        ----------
        reference : ``(k0, count) -> table`` of the reference rows of steps ``k0 ..
            k0 + count`` (C-contiguous float64, 8 columns; see ``mk_sim_advance``).
        capacity : rows to copy out (0: none, metrics only).
        on_chunk : called with the steps done after each chunk (progress).

        Raises
        ------
        ValueError
            When the loop refuses the configuration (``MK_SIM_BAD_CONFIG``).
        """
        state = ctypes.create_string_buffer(self._state_size)
        if self._start(ctypes.byref(config), state) != 0:
            raise ValueError("the C loop refused the configuration (MK_SIM_BAD_CONFIG)")
        rows = None
        if capacity:
            rows = Rows(np.zeros(capacity, np.int64), np.zeros((capacity, 8)),
                        np.zeros(capacity), np.zeros((capacity, 2)),
                        np.zeros((capacity, self.own_states)), np.zeros((capacity, RAW)),
                        np.zeros((capacity, 8)))
        written, n, wall = 0, config.n_steps, 0.0
        for k0, count in _chunks(n):
            table = reference(k0, count)
            rows_needed = (count + 1) * (1 if config.sampled else 2) - (0 if config.sampled else 1)
            if (table.dtype != np.float64 or not table.flags.c_contiguous
                    or table.shape != (rows_needed, 8)):
                raise ValueError(f"reference: needs a C-contiguous float64 table of "
                                 f"({rows_needed}, 8), got {table.dtype} {table.shape}")
            if rows is None:
                out = (None, None, None, None, None, None, None, 0)
            else:
                out = (rows.k[written:].ctypes.data_as(_c_int64_p),
                       rows.s[written:].ctypes.data_as(_c_double_p),
                       rows.q[written:].ctypes.data_as(_c_double_p),
                       rows.u[written:].ctypes.data_as(_c_double_p),
                       rows.xi[written:].ctypes.data_as(_c_double_p) if self.own_states
                       else None, rows.raw[written:].ctypes.data_as(_c_double_p),
                       rows.seen[written:].ctypes.data_as(_c_double_p), capacity - written)
            start = time.perf_counter()
            written += self._advance(ctypes.byref(config), state,
                                     table.ctypes.data_as(_c_double_p), count, *out)
            wall += time.perf_counter() - start
            metrics = SimMetrics()
            self._read(state, ctypes.byref(metrics))
            if on_chunk is not None:
                on_chunk(k0 + count)
            if metrics.finished:
                break
        if rows is not None:
            rows = Rows(rows.k[:written], rows.s[:written], rows.q[:written], rows.u[:written],
                        rows.xi[:written], rows.raw[:written], rows.seen[:written])
        return metrics, rows, wall


def _chunks(n: int) -> Iterator[tuple[int, int]]:
    k0 = 0
    while k0 < n:
        count = min(CHUNK_STEPS, n - k0)
        yield k0, count
        k0 += count


@lru_cache(maxsize=None)
def loop_for(generated=DEFAULT_GENERATED, family=None) -> Loop:
    """The :class:`Loop` of the library built from ``generated`` (with the plant kernel of
    ``family``, a family emitted at run time, when given; built and loaded once)."""
    return Loop(load_controller(generated, "f64", family=family).library)


__all__ = ["Loop", "Rows", "SimConfig", "SensorConfig", "SimMetrics", "RAW", "make_config", "loop_for", "CHUNK_STEPS"]
