"""Closed-loop simulation: plant + controller + ``q' = v1``, through the generated C or CasADi.

Backend ``c`` runs the whole loop in C (``runtime/csrc/mk_sim.c``) against the compiled
``generated/`` API, with the conditions of a real robot and every metric computed there;
backend ``casadi`` runs the same loop in Python with CasADi Functions of the plain
derivation, as the reference. Both use classical RK4 with a fixed step.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

import mkrobot
from mkrobot.model import STATE_NAMES, MKModel, RobotModel
from mkrobot.params import RobotParams
from mkrobot.runtime.compiled import generated_for
from mkrobot.runtime.loop import CHUNK_STEPS, MAX_PLANT_PARAMS, loop_for, make_config
from mkrobot.runtime.plant_source import FAMILIES
from mkrobot.simulation.options import (BACKENDS, LAWS, PRECISIONS, OptionError,
                                        SimulationOptions, options_to_mapping, plant_model,
                                        resolved)
from mkrobot.simulation.outcome import SIM_ERRORS, RunOutcome, failure_kind
from mkrobot.simulation.observer_sizing import observer_bandwidths
from mkrobot.simulation.plant import plant_family
from mkrobot.simulation.reference_loop import closed_loop_function, run_reference

#: CSV columns (the first fourteen are pinned) and their units.
CSV_COLUMNS = ("t", *STATE_NAMES, "q", "u1", "u2", "x_d", "y_d", "theta")
CSV_UNITS = ("s", "m", "m", "rad", "rad", "rad", "m/s", "m/s", "m/s", "m/s^2", "N m", "N m",
             "m", "m", "rad")


@dataclass(frozen=True)
class SimulationResult:
    """Rows (every ``record_every``-th step or sample, and the last): t, s, q, u as applied,
    reference; the outcome over every step; ``xi``, the tracked output's own controller
    states (no columns for the axle); the C loop's ``raw`` readings (counts[2], gyro[3]
    [rad/s], acc[3] [m/s^2]; zero without sensors) and ``seen``, the state the controller saw
    (measured or estimated; the true state in a continuous run)."""

    options: SimulationOptions
    model: RobotModel
    t: np.ndarray
    states: np.ndarray
    q: np.ndarray
    u: np.ndarray
    ref: np.ndarray
    outcome: RunOutcome
    xi: np.ndarray = None
    raw: np.ndarray = None
    seen: np.ndarray = None

    @property
    def controller_states(self) -> np.ndarray:
        """``(q, xi)`` per row: the controller's state."""
        own = self.xi if self.xi is not None else np.zeros((len(self.q), 0))
        return np.column_stack([self.q, own])

    @property
    def params(self) -> RobotParams | None:
        """The controller's parameters (None for a model derived from a description)."""
        return self.model.params if isinstance(self.model, MKModel) else None

    @property
    def plant_model(self) -> RobotModel:
        """The model the plant was integrated with."""
        return plant_model(self.options.plant) if self.options.plant is not None else self.model

    @property
    def failure_code(self) -> int:
        return self.outcome.failure_code

    @property
    def sim_wall_s(self) -> float:
        return self.outcome.sim_wall_s

    @property
    def completed(self) -> bool:
        return self.outcome.completed

    @property
    def failure(self) -> str | None:
        return self.outcome.failure

    @property
    def error(self) -> np.ndarray:
        """Tracking error ``|(x, y) - (x_d, y_d)|`` [m] per row."""
        return np.hypot(self.states[:, 0] - self.ref[:, 0], self.states[:, 1] - self.ref[:, 1])

    @property
    def theta(self) -> np.ndarray:
        """Heading [rad] per row, from the plant's kinematics."""
        return np.asarray(self.plant_model.heading(self.states.T), dtype=float).ravel()

    def record(self) -> dict:
        """Everything needed to repeat the run (``mkrobot simulate --from-json``)."""
        controller = ({"params": self.params.as_dict()} if self.params is not None
                      else {"robot": self.model.description()})
        return {**options_to_mapping(self.options), **controller}

    def summary(self) -> dict:
        """The JSON summary: the run's settings, its outcome and metrics, and its record."""
        o = self.options
        return {"trajectory": o.trajectory.name, "law": o.law, "eps": list(o.damping),
                "output": o.tracked.description(),
                "backend": o.backend, "precision": o.precision, "step": o.step,
                "sample_time": o.sample_time, "extended": self.extended_summary(),
                **self.outcome.metrics(),
                "max_abs_u": self.outcome.peak_torque, "metrics_after": o.metrics_after,
                "mkrobot_version": mkrobot.__version__, "run": self.record()}

    def extended_summary(self) -> dict | None:
        """The extended law's resolved settings (gains, poles, bandwidths), or None."""
        o = self.options
        if not o.extended:
            return None
        return {"integral": o.integral, "observer": o.observer,
                "gains": list(o.extended_gains), "integral_pole": list(o.integral_poles),
                "observer_bandwidth": list(observer_bandwidths(o, self.model)),
                "antiwindup_residual": o.antiwindup_residual}

    def csv(self) -> str:
        """Rows as CSV: a header of :data:`CSV_COLUMNS`, a row of their units, then the rows."""
        table = np.column_stack([self.t, self.states, self.q, self.u, self.ref[:, :2],
                                 self.theta])
        lines = [",".join(CSV_COLUMNS), ",".join(CSV_UNITS)]
        lines += [",".join(f"{v:.10g}" for v in row) for row in table]
        return "\n".join(lines) + "\n"


# ---- reference tables ------------------------------------------------------------------

def _sample_times(sample_time, grid: tuple, k0: int, count: int) -> np.ndarray:
    _, h, substeps = grid
    if sample_time is None:
        return (2 * k0 + np.arange(2 * count + 1)) * (h / 2)
    return (k0 + np.arange(count + 1)) * (h * substeps)


@lru_cache(maxsize=32)
def _whole_table(trajectory, sample_time, grid: tuple) -> np.ndarray:
    table = np.ascontiguousarray(trajectory.sample(_sample_times(sample_time, grid, 0, grid[0])))
    table.flags.writeable = False
    return table


def reference_table(options: SimulationOptions, k0: int = 0, count: int | None = None) -> np.ndarray:
    """The reference rows of steps ``k0 .. k0 + count`` (the whole run by default): at
    ``t_k + j h / 2`` (continuous) or at the sample times. The whole table of a run of at
    most :data:`~mkrobot.runtime.loop.CHUNK_STEPS` steps is cached per trajectory and grid."""
    grid = options.grid()
    count = grid[0] - k0 if count is None else count
    if k0 == 0 and count == grid[0] and count <= CHUNK_STEPS:
        return _whole_table(options.trajectory, options.sample_time, grid)
    return np.ascontiguousarray(
        options.trajectory.sample(_sample_times(options.sample_time, grid, k0, count)))


def reference_rows(options: SimulationOptions, k: np.ndarray) -> np.ndarray:
    """The reference at the rows of step (or sample) indices ``k``."""
    n, h, substeps = options.grid()
    if n <= CHUNK_STEPS:
        return reference_table(options)[2 * k if options.sample_time is None else k]
    times = (2 * k) * (h / 2) if options.sample_time is None else k * (h * substeps)
    return options.trajectory.sample(times)


# ---- the C loop ------------------------------------------------------------------------

def _require_plant_family(options: SimulationOptions, model: RobotModel) -> None:
    """OptionError when a run needs a plant kernel (another plant, or a disturbance) that
    no family provides, or a description's with more quantities than the loop holds."""
    if options.plant is None and not options.conditions.disturbed:
        return
    family = _family(options, model)
    if len(family.parameter_names) > MAX_PLANT_PARAMS:
        raise OptionError("plant_params", None, f"the robot has {len(family.parameter_names)} "
                          f"quantities, more than the loop's {MAX_PLANT_PARAMS}")


def _family(options: SimulationOptions, model: RobotModel):
    """The plant family of the run's plant (the controller's model when none is given)."""
    plant = options.plant if options.plant is not None else (
        model.params if isinstance(model, MKModel) else model)
    try:
        return plant_family(plant)
    except ValueError as exc:
        raise OptionError("plant_params", None, str(exc)) from None


def plant_kernel_family(options: SimulationOptions, model: RobotModel):
    """The family whose kernel the run's library must hold beside the checked-in paper's
    (a description's), or None."""
    if options.plant is None and not options.conditions.disturbed:
        return None
    family = _family(options, model)
    return None if family in FAMILIES else family


def loop_config(options: SimulationOptions, model: RobotModel):
    """The ``mk_sim_config`` of a run of the controller for ``model`` (the options resolved for
    it: :func:`~mkrobot.simulation.options.resolved`)."""
    options = resolved(options, model)
    n, h, substeps = options.grid()
    conditions = options.conditions
    values = dict(
        n_steps=n, record_every=options.record_every, use_f32=int(options.precision == "f32"),
        sampled=int(options.sample_time is not None), substeps=substeps, plant=0, h=h,
        divergence_limit=options.divergence_limit, error_limit=options.error_limit,
        metrics_after=options.metrics_after, q0=options.q0, s0=options.start,
        gains=options.gains.as_tuple(), eps=options.damping, **conditions.c_values())
    if options.extended:
        values.update(extended=1, ext_gains=options.extended_gains,
                      ext_bandwidth=observer_bandwidths(options, model),
                      antiwindup_residual=options.antiwindup_residual)
    if options.measured_by_sensors or options.predict_delay:
        values.update(sensor_values(options, model))
    if options.plant is not None or conditions.disturbed:
        _require_plant_family(options, model)
        plant = options.plant if options.plant is not None else (
            model.params if isinstance(model, MKModel) else model)
        family = plant_family(plant)
        index = FAMILIES.index(family) + 1 if family in FAMILIES else len(FAMILIES) + 1
        values.update(plant=index, plant_params=family.vector(plant))
    return make_config(**values)


def sensor_values(options: SimulationOptions, model: RobotModel) -> dict:
    """The loop's sensor, estimator and predictor fields of a run (``mk_sim_config``): the
    plant's geometry for what its IMU reads, the estimator designed for the controller's
    model (``estimation.design``), the noise per reading times ``sensor_noise_scale``."""
    import math

    values = {"predict": int(options.predict_delay)}
    if not options.measured_by_sensors:
        return values
    from mkrobot.estimation.design import design_estimator
    from mkrobot.sensors.imu import geometry_of

    sensors, ts, scale = options.sensors, options.sample_time, options.sensor_noise_scale
    design = design_estimator(model, scaled_sensors(sensors, scale), ts)
    plant = plant_model(options.plant) if options.plant is not None else model
    gyro_std, acc_std = sensors.reading_std(ts)
    gyro, acc = sensors.gyro, sensors.accelerometer
    values.update(sensors=1, est_gains=design.gains, est_imu_position=acc.position, sensor=dict(
        counts_per_turn=float(sensors.encoders.counts_per_turn),
        imu_geometry=geometry_of(plant, acc.position),
        gyro_std=scale * gyro_std, gyro_bias=gyro.bias,
        gyro_walk_std=scale * gyro.bias_random_walk * math.sqrt(ts),
        gyro_full_scale=gyro.full_scale, gyro_resolution=gyro.resolution,
        acc_std=scale * acc_std, acc_bias=acc.bias, acc_full_scale=acc.full_scale,
        acc_resolution=acc.resolution))
    return values


def scaled_sensors(sensors, scale: float):
    """``sensors`` with its noise densities and bias random walk times ``scale``."""
    import dataclasses

    if scale == 1.0:
        return sensors
    return dataclasses.replace(
        sensors,
        gyro=dataclasses.replace(sensors.gyro, noise_density=scale * sensors.gyro.noise_density,
                                 bias_random_walk=scale * sensors.gyro.bias_random_walk),
        accelerometer=dataclasses.replace(
            sensors.accelerometer, noise_density=scale * sensors.accelerometer.noise_density))


def _outcome(metrics, wall: float) -> RunOutcome:
    after = metrics.rows_after > 0
    return RunOutcome(
        failure_code=int(metrics.fail_code), t_end=float(metrics.t_last),
        final_error=float(metrics.final_error), max_error=float(metrics.max_error),
        max_error_after=float(metrics.max_error_after) if after else None,
        rms_error_after=(float(np.sqrt(metrics.sum_sq_error_after / metrics.rows_after))
                         if after else None),
        peak_torque=float(metrics.peak_torque), max_abs_alpha=float(metrics.max_abs_alpha),
        min_abs_eta123=float(metrics.min_abs_eta123), sim_wall_s=wall,
        rms_torque=float(np.sqrt(metrics.sum_sq_torque / (2 * (metrics.last_index + 1)))))


def c_loop(options: SimulationOptions, model: RobotModel):
    """The C loop a run of ``options`` (resolved for ``model``) runs in: its controller's
    library, with the plant kernel it needs (built and loaded once per process)."""
    options = resolved(options, model)
    return loop_for(generated_for(model, options.output), plant_kernel_family(options, model))


def run_c(options: SimulationOptions, model: RobotModel, record: bool = True,
          on_chunk=None):
    """Run the C loop of the controller for ``model``: ``(outcome, rows or None)``;
    ``on_chunk(steps_done)`` after each chunk."""
    options = resolved(options, model)
    config = loop_config(options, model)
    loop = c_loop(options, model)
    metrics, rows, wall = loop.run(config, lambda k0, count: reference_table(options, k0, count),
                                   options.recorded_rows() if record else 0, on_chunk)
    return _outcome(metrics, wall), rows


def _controller(params: RobotParams | None, model: RobotModel | None) -> RobotModel:
    if model is not None and params is not None:
        raise ValueError("give the controller's params or its model, not both")
    return model if model is not None else MKModel(params or RobotParams())


def outcome_of(options: SimulationOptions, params: RobotParams | None = None, *,
               model: RobotModel | None = None) -> RunOutcome:
    """The outcome of a run without its rows (the fast path of a study)."""
    controller = _controller(params, model)
    options = resolved(options, controller)
    if options.backend != "c":
        return simulate(options, model=controller).outcome
    return run_c(options, controller, record=False)[0]


def simulate(options: SimulationOptions, params: RobotParams | None = None,
             on_chunk=None, *, model: RobotModel | None = None) -> SimulationResult:
    """Run one closed loop of the controller for ``params`` (default: the paper's), or for
    ``model`` (e.g. a :class:`~mkrobot.model.mechanics.DerivedModel`, which is then also the
    plant); never returns NaN rows (a failing run stops at its last good row).

    Raises
    ------
    OptionError
        When the rows would not fit the memory limit (``options.check_memory``), or a model
        from a description is asked to run another plant or a disturbance.
    """
    controller = _controller(params, model)
    options = resolved(options, controller)
    options.check_memory()
    if options.backend == "c":   # the C loop's plant kernel: a family's (the Python loop any)
        _require_plant_family(options, controller)
    n, h, substeps = options.grid()
    if options.backend == "c":
        outcome, rows = run_c(options, controller, True, on_chunk)
        k, S, Q, U, X, raw, seen = rows.k, rows.s, rows.q, rows.u, rows.xi, rows.raw, rows.seen
    else:
        k, S, Q, U, outcome, X = run_reference(options, controller, reference_table(options))
        raw, seen = np.zeros((len(k), 8)), S
    return SimulationResult(options, controller, k * h * substeps, S, Q, U,
                            reference_rows(options, k), outcome, X, raw, seen)


__all__ = ["SimulationOptions", "SimulationResult", "RunOutcome", "simulate", "outcome_of",
           "run_c", "loop_config", "reference_table", "reference_rows", "failure_kind",
           "closed_loop_function", "OptionError",
           "SIM_ERRORS", "LAWS", "BACKENDS", "PRECISIONS", "CSV_COLUMNS", "CSV_UNITS"]
