"""The options of one closed-loop run, validated at construction, and their flat key form.

Every option has one key (``sample_time``, ``torque_limit`` ...): the key of a study spec's
scenario and grid, of the JSON record of a run, and, with ``-`` for ``_``, the option of
``mkrobot simulate``. :func:`options_from_mapping` and :func:`options_to_mapping` convert.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Callable, Mapping  # noqa: F401  (Callable: in Ellipse's inherited annotations)

import casadi as ca
import numpy as np

from mkrobot.control import extended
from mkrobot.control.trajectories import OMEGA, TRAJECTORIES, Trajectory, get_trajectory, initial_state
from mkrobot.model import STATE_NAMES
from mkrobot.model.mechanics.description import RobotDescription, description_from_dict
from mkrobot.outputs.tracked import AXLE, OUTPUT_NAMES, AxleOutput, BodyPointOutput, Output, OutputError
from mkrobot.params import ORIGINAL, Damping, Gains, ParamsError, RobotParams, params_from_mapping
from mkrobot.simulation.conditions import Conditions, require_sampling
from mkrobot.simulation.validate import OptionError, integer, non_negative, positive, real, vector

LAWS = ("original", "robust")
BACKENDS = ("c", "casadi")
PRECISIONS = ("f64", "f32")
#: A run records at most this many bytes of rows (about 4 million rows): see
#: :meth:`SimulationOptions.check_memory`.
MEMORY_LIMIT_BYTES = 2 << 30
#: Bytes per recorded row, rows and their reference kept, with the CSV text when asked.
BYTES_PER_ROW = 512
#: The most steps (or samples) of a run: 2^53, up to which every step index is exact in a
#: double (the loop computes t = k h).
MAX_STEPS = 2**53
#: Tolerance of "a whole number of steps" [relative].
_WHOLE = 1e-9


@dataclass(frozen=True, eq=False)
class Ellipse(Trajectory):
    """``(a cos(w t), b sin(w t))`` [m], ``w = pi/12`` rad/s; the spec's ``{ellipse = [a, b]}``."""

    semi_axes: tuple[float, float] = (0.0, 0.0)

    def __eq__(self, other):
        return isinstance(other, Ellipse) and self.semi_axes == other.semi_axes

    def __hash__(self):
        return hash(("ellipse", self.semi_axes))


@lru_cache(maxsize=None)
def ellipse(a: float, b: float) -> Ellipse:
    """The ellipse with semi-axes ``a`` (x) and ``b`` (y) [m]."""
    return Ellipse(f"ellipse_{a:g}_{b:g}",
                   lambda t: (a * ca.cos(OMEGA * t), b * ca.sin(OMEGA * t)), (a, b))


def sensors_of(value):
    """A sensor description from its key value: None, a
    :class:`~mkrobot.sensors.SensorDescription`, or a mapping of its tables."""
    from mkrobot.sensors.description import SensorDescription, SensorError, sensors_from_mapping

    if value is None or isinstance(value, SensorDescription):
        return value
    if isinstance(value, Mapping):
        try:
            return sensors_from_mapping(dict(value))
        except SensorError as exc:
            raise OptionError("sensors", "...", str(exc)) from None
    raise OptionError("sensors", value, "must be a sensor description (a table)")


def trajectory_of(value) -> Trajectory:
    """A trajectory from its key value: a built-in name, ``{"ellipse": [a, b]}``,
    ``{"path": PATH.toml's content, or its file name}`` (docs/paths.md) or a
    :class:`Trajectory`."""
    if isinstance(value, Trajectory):
        return value
    if isinstance(value, Mapping) and set(value) == {"path"}:
        from mkrobot.paths import PathError, load_path, path_from_dict

        try:
            content = value["path"]
            return load_path(content) if isinstance(content, str) else path_from_dict(content)
        except PathError as exc:
            raise OptionError("trajectory", "{path = ...}", str(exc)) from None
    if isinstance(value, str):
        if value not in TRAJECTORIES:
            raise OptionError("trajectory", value,
                              f"unknown (valid: {', '.join(TRAJECTORIES)}, {{ellipse = [a, b]}} "
                              "or {path = \"PATH.toml\"})")
        return get_trajectory(value)
    if isinstance(value, Mapping) and set(value) == {"ellipse"}:
        a, b = vector("trajectory", value["ellipse"], 2, positive, " (ellipse = [a, b] in m)")
        return ellipse(a, b)
    raise OptionError("trajectory", value, "must be a built-in name, {ellipse = [a, b]} or "
                      "{path = \"PATH.toml\"}")


def trajectory_value(trajectory: Trajectory):
    """The key value of a trajectory, or None for one that only Python can describe."""
    if isinstance(trajectory, Ellipse):
        return {"ellipse": list(trajectory.semi_axes)}
    from mkrobot.paths import PolynomialPath, path_to_dict

    if isinstance(trajectory, PolynomialPath):
        return {"path": path_to_dict(trajectory)}
    if TRAJECTORIES.get(trajectory.name) is trajectory:
        return trajectory.name
    return None


@dataclass(frozen=True)
class SimulationOptions:
    """One closed-loop run. Vectors may be given as lists, tuples or numpy arrays.

    Attributes
    ----------
    trajectory : a built-in name, ``{"ellipse": [a, b]}`` or a :class:`Trajectory`.
    law : ``"original"`` or ``"robust"``.
    eps : damping of the robust law, a :class:`Damping` or two numbers.
    initial_state : s(0), 8 numbers; None takes the paper's for the trajectory.
    q0 : q(0) [m/s^2].
    t_end : duration [s]; a whole number of steps (or samples).
    step : RK4 step [s].
    sample_time : None for the controller inside every RK4 stage; else the controller period
        [s] (zero-order hold on u, q advanced by Euler once per sample).
    backend : ``"c"`` or ``"casadi"`` (the Python reference loop).
    precision : controller precision, ``"f64"`` or ``"f32"`` (f32 needs backend c).
    output : the tracked output (``mkrobot.outputs``): an :class:`~mkrobot.outputs.Output`,
        ``"axle"``, or ``{"output": "body_point", "rho": .., "nu": .., "kappa": ..}``; None:
        the controller model's default (:func:`mkrobot.outputs.design.default_design`).
    gains : a :class:`Gains` or six numbers ``(k10, k11, k12, k20, k21, k22)``; None: the
        default design's (the paper's for the axle).
    divergence_limit : a run fails when any |s_i| or |q| exceeds it.
    error_limit : a run fails when the tracking error exceeds it [m] (it has lost the path).
    metrics_after : the ``*_after`` metrics use the rows with t > this [s].
    record_every : keep every k-th row (and the last); the metrics use every row.
    integral : the extended law's integral action (docs/extended-law.md).
    integral_pole : its pole [1/s]: the error polynomial is the cubic of ``gains`` times
        ``(s + pole)``; None: by rule, the slowest decay rate of the cubic's roots (0.5176
        for the paper's gains). Needs ``integral``.
    observer : the extended law's disturbance observer (docs/extended-law.md).
    observer_bandwidth : its triple pole [rad/s]; None: by rule, 4 x the fastest root of the
        error polynomial (75.86 for the paper's gains). Needs ``observer``.
    antiwindup_residual : the integral is frozen while ``|D v - (w - g)| > r |w - g|`` (and
        while a torque is at ``torque_limit``). Needs ``integral`` when not the default.
    sensors : what the controller reads (a :class:`~mkrobot.sensors.SensorDescription`, or its
        mapping): encoders and a body IMU through the state estimator (``mkrobot.estimation``;
        needs a sample time, which the description may give, as its delay; the conditions'
        ``encoder_counts``, when given, sets its encoders' counts per turn); None or an ideal
        description: the controller sees the state (``conditions``' noise and encoders apply).
    sensor_noise_scale : the sensors' noise densities and bias random walk times this.
    predict_delay : compute each command at the state predicted through the commands in
        flight (``delay_samples`` of them; the model, RK4 per sample), so that a delayed
        command acts where it was meant to; needs a sample time.
    conditions : the real robot's :class:`Conditions` (or a mapping of them).
    plant : the plant: :class:`RobotParams` of the paper's printed model, a model derived
        from the controller's description (``DerivedModel``, its quantities at their values;
        the C loop integrates it), or another robot's description (the plant derived from
        it, :func:`plant_model`; backend casadi only); None: the
        controller's model is the plant.
    """

    trajectory: object = "wide_ellipse"
    law: str = "robust"
    eps: Damping = field(default_factory=Damping)
    initial_state: tuple[float, ...] | None = None
    q0: float = 0.0
    t_end: float = 25.0
    step: float = 1e-3
    sample_time: float | None = None
    backend: str = "c"
    precision: str = "f64"
    output: Output | None = None
    gains: Gains | None = None
    divergence_limit: float = 1e6
    error_limit: float = 10.0
    metrics_after: float = 10.0
    record_every: int = 1
    integral: bool = False
    integral_pole: float | None = None
    observer: bool = False
    observer_bandwidth: float | None = None
    antiwindup_residual: float = extended.ANTIWINDUP_RESIDUAL
    sensors: object = None
    sensor_noise_scale: float = 1.0
    predict_delay: bool = False
    conditions: Conditions = field(default_factory=Conditions)
    plant: RobotParams | RobotDescription | object | None = None

    def __post_init__(self) -> None:
        def put(name, value):
            object.__setattr__(self, name, value)

        put("trajectory", trajectory_of(self.trajectory))
        for name, valid in (("law", LAWS), ("backend", BACKENDS), ("precision", PRECISIONS)):
            if getattr(self, name) not in valid:
                raise OptionError(name, getattr(self, name), f"unknown (valid: {', '.join(valid)})")
        if not isinstance(self.eps, Damping):
            eps = vector("eps", self.eps, 2, non_negative, " (E1 E2)")
            try:
                put("eps", Damping(*eps))
            except ParamsError as exc:
                raise OptionError("eps", eps, str(exc).split(": ", 1)[-1]) from None
        if self.law == "robust" and self.eps == ORIGINAL:
            raise OptionError("eps", self.eps.as_tuple(),
                              "the robust law needs eps1, eps2 > 0 (eps = 0 is law original)")
        if self.backend == "casadi" and self.precision == "f32":
            raise OptionError("precision", "f32", "needs backend c (CasADi evaluates in double)")
        if self.initial_state is not None:
            put("initial_state", vector("initial_state", self.initial_state, 8, real,
                                        f" ({' '.join(STATE_NAMES)})"))
        put("q0", real("q0", self.q0))
        if self.gains is not None and not isinstance(self.gains, Gains):
            put("gains", Gains(*vector("gains", self.gains, 6, real,
                                       " (k10 k11 k12 k20 k21 k22)")))
        put("output", output_of(self.output))
        for name in ("t_end", "step", "divergence_limit", "error_limit"):
            put(name, positive(name, getattr(self, name)))
        if self.sample_time is not None:
            put("sample_time", positive("sample_time", self.sample_time))
        put("metrics_after", non_negative("metrics_after", self.metrics_after))
        put("record_every", integer("record_every", self.record_every, 1))
        self._check_extended(put)
        if isinstance(self.conditions, Mapping):
            put("conditions", Conditions(**self.conditions))
        elif not isinstance(self.conditions, Conditions):
            raise OptionError("conditions", self.conditions, "must be Conditions")
        self._check_sensors(put)
        require_sampling(self.conditions, self.sample_time)
        if self.extended and self.conditions.delay_samples > 1 and not self.predict_delay:
            raise OptionError("delay_samples", self.conditions.delay_samples,
                              "the extended law's observer accounts for at most 1 sample of "
                              "delay by itself: add predict_delay")
        if isinstance(self.plant, RobotDescription):
            if self.backend != "casadi":
                raise OptionError(PLANT_ROBOT, self.plant.name,
                                  "needs backend casadi (the C loop integrates the controller's "
                                  "own model or its family)")
        elif self.plant is not None and not (isinstance(self.plant, RobotParams)
                                             or hasattr(self.plant, "quantity_values")):
            raise OptionError("plant_params", self.plant,
                              "must be RobotParams or a model derived from a description")
        self.grid()

    def _check_sensors(self, put) -> None:
        """The sensors, their sample time and delay, the predictor."""
        put("sensors", sensors_of(self.sensors))
        put("sensor_noise_scale", non_negative("sensor_noise_scale", self.sensor_noise_scale))
        if not isinstance(self.predict_delay, (bool, np.bool_)):
            raise OptionError("predict_delay", self.predict_delay, "must be true or false")
        put("predict_delay", bool(self.predict_delay))
        sensors = self.sensors
        if sensors is not None and sensors.sample_time is not None:
            if self.sample_time is None:
                put("sample_time", sensors.sample_time)
            elif self.sample_time != sensors.sample_time:
                raise OptionError("sample_time", self.sample_time, "the sensor description "
                                  f"says {sensors.sample_time:g} s")
        if sensors is not None and sensors.delay_samples is not None:
            delay = self.conditions.delay_samples
            if delay == 0:
                put("conditions", dataclasses.replace(self.conditions,
                                                      delay_samples=sensors.delay_samples))
            elif delay != sensors.delay_samples:
                raise OptionError("delay_samples", delay, "the sensor description says "
                                  f"{sensors.delay_samples}")
        measured = self.measured_by_sensors
        for name, on in (("sensors", measured), ("predict_delay", self.predict_delay)):
            if on and self.sample_time is None:
                raise OptionError(name, True if name == "predict_delay" else sensors.name,
                                  "needs sample_time (the sensors are read once per sample)")
            if on and self.backend != "c":
                raise OptionError(name, True if name == "predict_delay" else sensors.name,
                                  "needs backend c (the sensors and the estimator run in "
                                  "the C loop)")
        if measured:
            sensors.check_rates(self.sample_time)
            if self.conditions.noise_std != (0.0, 0.0, 0.0):
                raise OptionError("noise_std", self.conditions.noise_std,
                                  "acts on the measured state: with sensors, the sensor "
                                  "description's noise applies")
            counts = self.conditions.encoder_counts
            if counts is not None:   # with sensors: the encoders' counts per turn
                put("sensors", dataclasses.replace(sensors, encoders=dataclasses.replace(
                    sensors.encoders, counts_per_turn=counts)))
                put("conditions", dataclasses.replace(self.conditions, encoder_counts=None))
        elif self.sensor_noise_scale != 1.0:
            raise OptionError("sensor_noise_scale", self.sensor_noise_scale,
                              "needs sensors (not the ideal robot)")

    @property
    def measured_by_sensors(self) -> bool:
        """Whether the controller reads encoders and an IMU (through the estimator)."""
        return self.sensors is not None and not self.sensors.ideal

    def _check_extended(self, put) -> None:
        for name in ("integral", "observer"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise OptionError(name, getattr(self, name), "must be true or false")
            put(name, bool(getattr(self, name)))
        for name, switch in (("integral_pole", "integral"), ("observer_bandwidth", "observer")):
            if getattr(self, name) is not None:
                put(name, positive(name, getattr(self, name)))
                if not getattr(self, switch):
                    raise OptionError(name, getattr(self, name), f"needs {switch}")
        put("antiwindup_residual", non_negative("antiwindup_residual", self.antiwindup_residual))
        if self.antiwindup_residual != extended.ANTIWINDUP_RESIDUAL and not self.integral:
            raise OptionError("antiwindup_residual", self.antiwindup_residual, "needs integral")

    @property
    def extended(self) -> bool:
        """Whether the extended law runs (integral action or observer)."""
        return self.integral or self.observer

    def _cubic(self, axis: int) -> tuple[float, float, float]:
        return self.effective_gains.as_tuple()[3 * axis: 3 * axis + 3]

    @property
    def effective_gains(self) -> Gains:
        """The gains; unresolved (None), the paper's (what the axle's design gives: resolve the
        options for a model for its own, :func:`resolved`)."""
        return self.gains if self.gains is not None else Gains()

    @property
    def tracked(self) -> Output:
        """The tracked output (the axle when it is not resolved)."""
        return self.output if self.output is not None else AXLE

    @property
    def integral_poles(self) -> tuple[float, float]:
        """The integral's pole of each axis [1/s] (0 without integral action)."""
        if not self.integral:
            return (0.0, 0.0)
        return tuple(self.integral_pole if self.integral_pole is not None
                     else extended.default_integral_pole(self._cubic(i)) for i in range(2))

    @property
    def extended_gains(self) -> tuple[float, ...]:
        """``(k10, k11, k12, k13, k20, ...)`` of the extended law (``k_i0 = 0`` without
        integral action)."""
        poles = self.integral_poles
        return tuple(k for i in range(2) for k in extended.integral_gains(self._cubic(i),
                                                                          poles[i]))

    @property
    def observer_bandwidths(self) -> tuple[float, float]:
        """The observer's bandwidth of each axis [rad/s] (0 without the observer)."""
        if not self.observer:
            return (0.0, 0.0)
        gains = self.extended_gains
        return tuple(self.observer_bandwidth if self.observer_bandwidth is not None
                     else extended.default_bandwidth(gains[4 * i + (0 if self.integral else 1):
                                                          4 * i + 4]) for i in range(2))

    @property
    def damping(self) -> tuple[float, float]:
        """The ``eps`` passed to the controller: (0, 0) for the original law."""
        return ORIGINAL.as_tuple() if self.law == "original" else self.eps.as_tuple()

    @property
    def start(self) -> np.ndarray:
        """s(0)."""
        return np.array(self.initial_state or initial_state(self.trajectory), dtype=float)

    def grid(self) -> tuple[int, float, int]:
        """``(n, h, substeps)``: steps (or samples), RK4 step and RK4 steps per sample.

        Raises
        ------
        OptionError
            When ``t_end`` is not a whole number of steps (or samples), or one step (or
            sample) is longer than the run.
        """
        key, period = ("step", self.step) if self.sample_time is None else ("sample_time",
                                                                             self.sample_time)
        count = self.t_end / period
        if not count <= MAX_STEPS:   # also inf: a step's index and time must be exact
            culprit = "t_end" if self.t_end / 25.0 > 1e-3 / period else key
            raise OptionError(culprit, getattr(self, culprit),
                              f"{self.t_end:g} s in steps of {period:g} s is {count:.3g} "
                              "steps, more than 2^53 (each index k of t = k h must be "
                              "exact in a double)")
        n = round(count)
        if n < 1:
            raise OptionError(key, period, f"longer than the run (t_end {self.t_end:g} s)")
        if abs(count - n) > _WHOLE * n:
            raise OptionError("t_end", self.t_end, f"must be a whole number of {key} "
                              f"{period:g} s ({self.t_end:g} / {period:g} = {count:.6g})")
        if self.sample_time is None:
            return n, self.step, 1
        ratio = self.sample_time / self.step
        substeps = max(1, math.ceil(ratio - 1e-9)) if ratio < 2**31 else 2**31
        if substeps > 2**31 - 1:
            raise OptionError("step", self.step, "too small for the sample time "
                              f"({self.sample_time:g} s)")
        return n, self.sample_time / substeps, substeps

    def recorded_rows(self) -> int:
        """Rows a run records at most: every ``record_every``-th and the last."""
        return self.grid()[0] // self.record_every + 2

    def check_memory(self) -> None:
        """OptionError when the rows of this run would pass :data:`MEMORY_LIMIT_BYTES`."""
        rows = self.recorded_rows()
        if rows * BYTES_PER_ROW <= MEMORY_LIMIT_BYTES:
            return
        needed = math.ceil(self.grid()[0] * BYTES_PER_ROW / MEMORY_LIMIT_BYTES)
        key = ("record_every" if self.record_every > 1
               else "step" if self.sample_time is None else "sample_time")
        raise OptionError(key, getattr(self, key),
                          f"{rows} rows (~{rows * BYTES_PER_ROW / 2**30:.1f} GiB) pass the "
                          f"{MEMORY_LIMIT_BYTES / 2**30:g} GiB limit of recorded rows: "
                          f"record_every >= {needed}, or a coarser step")


def output_of(value) -> Output | None:
    """An output from its key value: None, an :class:`~mkrobot.outputs.Output`, ``"axle"``,
    or a table ``{"output": name, ...its parameters}``."""
    if value is None or isinstance(value, (AxleOutput, BodyPointOutput)):
        return value
    if isinstance(value, str):
        if value == "axle":
            return AXLE
        raise OptionError("output", value, f"unknown, or needs its parameters (valid: "
                          f"{', '.join(OUTPUT_NAMES)}; body_point as {{output = "
                          f"\"body_point\", rho = .., nu = .., kappa = ..}})")
    if isinstance(value, Mapping):
        table = dict(value)
        name = table.pop("output", None)
        try:
            if name == "axle" and not table:
                return AXLE
            if name == "body_point" and set(table) == {"rho", "nu", "kappa"}:
                return BodyPointOutput(**table)
        except OutputError as exc:
            raise OptionError("output", dict(value), str(exc)) from None
        raise OptionError("output", dict(value), "must be {output = \"axle\"} or {output = "
                          "\"body_point\", rho = .., nu = .., kappa = ..}")
    raise OptionError("output", value, "must be a name or a table")


def output_value(output: Output | None):
    """The key value of an output (None stays None)."""
    if output is None:
        return None
    return output.name if output == AXLE else output.description()


def resolved(options: "SimulationOptions", model) -> "SimulationOptions":
    """``options`` with the output and the gains that are None replaced by ``model``'s
    default design (:func:`mkrobot.outputs.design.default_design`; the gains of the design
    of the output given), and a path's start state (:func:`with_start`)."""
    options = with_start(options, model)
    if options.output is not None and options.gains is not None:
        return options
    from mkrobot.outputs.design import default_design

    name = options.output.name if options.output is not None else None
    design = default_design(model, name)
    return dataclasses.replace(options, output=options.output or design.output,
                               gains=options.gains or design.gains)


def with_start(options: "SimulationOptions", model) -> "SimulationOptions":
    """``options`` with the start state of a path (docs/paths.md: on its first point,
    heading along it) for ``model`` when none is given; other options as they are."""
    from mkrobot.paths import PolynomialPath, start_state

    if options.initial_state is not None or not isinstance(options.trajectory, PolynomialPath):
        return options
    return dataclasses.replace(options, initial_state=start_state(options.trajectory, model))


#: The keys of :class:`SimulationOptions` itself, in order.
OPTION_KEYS = tuple(f.name for f in dataclasses.fields(SimulationOptions)
                    if f.name not in ("conditions", "plant"))
#: The keys of :class:`Conditions`.
CONDITION_KEYS = tuple(f.name for f in dataclasses.fields(Conditions))
#: Every key of a run: options, conditions, the plant's parameters.
RUN_KEYS = OPTION_KEYS + CONDITION_KEYS + ("plant_params",)
#: The key of a plant derived from a description (a run's JSON; not a study's key).
PLANT_ROBOT = "plant_robot"


@lru_cache(maxsize=8)
def _derived(description: RobotDescription):
    from mkrobot.model.mechanics import DerivedModel

    return DerivedModel(description)


def plant_model(plant):
    """The model a plant value integrates: ``MKModel(params)``, a derived model itself, or the
    model derived from a description (once per description)."""
    if isinstance(plant, RobotDescription):
        return _derived(plant)
    if hasattr(plant, "quantity_values"):
        return plant
    from mkrobot.model import MKModel

    return MKModel(plant)


def plant_from_value(value, controller):
    """The plant from a key value: a mapping of parameters (missing ones are the
    controller's: the :class:`RobotParams` of the paper's printed model, or the quantities of
    a model derived from a description), a plant as :class:`SimulationOptions` takes it, or
    None (the controller's model)."""
    if value is None or isinstance(value, RobotParams) or hasattr(value, "quantity_values"):
        return value
    if not isinstance(value, Mapping):
        raise OptionError("plant_params", value, "must be a table of parameters")
    if hasattr(controller, "quantity_values"):
        return _quantities(controller, value)
    try:
        return params_from_mapping({**controller.as_dict(), **value})
    except ParamsError as exc:
        raise OptionError("plant_params", dict(value), str(exc)) from None


def _quantities(model, value: Mapping):
    """``model`` (derived from a description) with the quantities of ``value``: finite
    numbers, of the robot's sign but for the parts' centres of mass (``x_ y_ z_<part>``)."""
    known = model.quantity_values()
    for name, number in value.items():
        if name not in known:
            raise OptionError("plant_params", dict(value), f"{name}: not a quantity of the "
                              f"robot (its quantities: {' '.join(known)})")
        if (isinstance(number, bool) or not isinstance(number, (int, float))
                or not (abs(number) < 1e300)):
            raise OptionError("plant_params", dict(value), f"{name}: must be a finite number")
        centre = name.split("_")[0] in ("x", "y", "z")
        if not centre and known[name] != 0 and number * known[name] <= 0:
            raise OptionError("plant_params", dict(value),
                              f"{name}: must keep the sign of the robot's {known[name]:g}")
    return model.with_quantities(dict(value))


def options_from_mapping(values: Mapping, controller=RobotParams(),
                         base: SimulationOptions | None = None) -> SimulationOptions:
    """Options from flat keys (:data:`RUN_KEYS`) over ``base`` (default: the defaults).

    Raises
    ------
    OptionError
        For an unknown key or a value that breaks its rule.
    """
    base = base or SimulationOptions()
    unknown = [k for k in values if k not in RUN_KEYS and k != PLANT_ROBOT]
    if unknown:
        raise OptionError(unknown[0], values[unknown[0]],
                          f"unknown option (known: {' '.join(RUN_KEYS)})")
    direct = {k: v for k, v in values.items() if k in OPTION_KEYS}
    conditions = {k: v for k, v in values.items() if k in CONDITION_KEYS}
    if conditions:
        merged = {**dataclasses.asdict(base.conditions), **conditions}
        if merged.get("encoder_counts") == 0:
            merged["encoder_counts"] = None
        direct["conditions"] = Conditions(**merged)
    if "plant_params" in values:
        direct["plant"] = plant_from_value(values["plant_params"], controller)
    robot = values.get(PLANT_ROBOT)
    if robot is not None:
        if direct.get("plant") is not None:
            raise OptionError(PLANT_ROBOT, robot.get("name") if isinstance(robot, Mapping)
                              else robot.name, "and plant_params: one plant")
        try:
            direct["plant"] = (robot if isinstance(robot, RobotDescription)
                               else description_from_dict(robot))
        except (KeyError, TypeError, ParamsError) as exc:
            raise OptionError(PLANT_ROBOT, "...", f"not a robot description ({exc})") from None
    return dataclasses.replace(base, **direct)


def options_to_mapping(options: SimulationOptions) -> dict:
    """Every key of ``options``, JSON-ready (the trajectory as its key value, or its name
    when only Python can describe it; the initial state resolved)."""
    values = {}
    for key in OPTION_KEYS:
        value = getattr(options, key)
        if key == "trajectory":
            value = trajectory_value(value) or value.name
        elif key == "eps":
            value = list(options.damping)
        elif key == "initial_state":
            value = options.start.tolist()
        elif key == "gains":
            value = None if value is None else list(value.as_tuple())
        elif key == "output":
            value = output_value(value)
        elif key == "sensors":
            value = None if value is None else value.as_dict()
        values[key] = value
    for key in CONDITION_KEYS:
        value = getattr(options.conditions, key)
        values[key] = list(value) if isinstance(value, tuple) else value
    if isinstance(options.plant, RobotDescription):
        values["plant_params"], values[PLANT_ROBOT] = None, options.plant.as_dict()
    else:
        values["plant_params"] = (None if options.plant is None
                                  else dict(options.plant.quantities)
                                  if hasattr(options.plant, "quantity_values")
                                  else options.plant.as_dict())
    return values


__all__ = ["SimulationOptions", "Ellipse", "ellipse", "trajectory_of", "trajectory_value",
           "options_from_mapping", "options_to_mapping", "with_start", "plant_from_value", "plant_model",
           "OptionError", "PLANT_ROBOT", "output_of", "output_value", "resolved",
           "RUN_KEYS", "OPTION_KEYS", "CONDITION_KEYS", "LAWS", "BACKENDS", "PRECISIONS",
           "MEMORY_LIMIT_BYTES"]
