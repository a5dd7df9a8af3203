"""What a robot measures: a sensor description (TOML) of wheel encoders and a body IMU.

A description names the sensors the controller reads once per sample; none named is the
ideal robot, whose controller sees the true state (the toolkit's behaviour without
``--sensors``). With sensors, every sample the C loop reads

* **encoders**: each wheel's angle relative to the body, ``phi_i``, as a whole number of
  counts, ``floor(phi_i N / (2 pi))`` (N counts per turn, zero at ``phi_i = 0``);
* **gyro**: the body's angular velocity in the body's own frame (x forward, y along the
  axle toward wheel 1, z up at ``alpha = 0``) [rad/s], plus a constant bias, a bias random
  walk and white noise, clipped at the full scale and rounded to the resolution;
* **accelerometer**: the specific force of its mounting point on the body, in the same
  frame [m/s^2] (gravity reads as ``+g`` up at rest), plus a constant bias and white noise,
  clipped and rounded the same way;

and an estimator (``mkrobot.estimation``) turns them into the state the controller needs.
Noise densities are one-sided, as datasheets give them: a sensor read at its output data
rate ``f`` has a white noise of standard deviation ``density sqrt(f / 2)`` per reading.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from mkrobot.files import read_toml
from mkrobot.simulation.validate import OptionError, integer, non_negative, positive, real, vector


class SensorError(ValueError):
    """A sensor description that breaks a rule; the message names the key and the rule."""


def _finite_or_inf(key: str, value) -> float:
    if value == "inf" or (isinstance(value, float) and value == math.inf):
        return math.inf
    return positive(key, value)


@dataclass(frozen=True)
class Encoders:
    """Incremental encoders on both wheels' angles relative to the body.

    Attributes
    ----------
    counts_per_turn : N, counts per revolution of the wheel (quadrature edges included).
    """

    counts_per_turn: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "counts_per_turn",
                           integer("encoders.counts_per_turn", self.counts_per_turn, 1, 2**31 - 1))

    @property
    def quantum(self) -> float:
        """One count [rad]."""
        return 2 * math.pi / self.counts_per_turn


@dataclass(frozen=True)
class Gyro:
    """A three-axis rate gyro on the body.

    Attributes
    ----------
    noise_density : white rate noise, one-sided [(rad/s)/sqrt(Hz)].
    bias : constant bias per axis [rad/s].
    bias_random_walk : the bias's random walk [(rad/s)/sqrt(s)]: its change over t has the
        standard deviation ``bias_random_walk sqrt(t)``.
    full_scale : readings are clipped to +-full_scale [rad/s] (inf: none).
    resolution : readings are rounded to a multiple of this [rad/s] (0: none).
    rate : output data rate [Hz], at least the controller's (None: the controller's).
    """

    noise_density: float = 0.0
    bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    bias_random_walk: float = 0.0
    full_scale: float = math.inf
    resolution: float = 0.0
    rate: float | None = None

    def __post_init__(self) -> None:
        _imu_checks(self, "gyro")
        object.__setattr__(self, "bias_random_walk",
                           non_negative("gyro.bias_random_walk", self.bias_random_walk))


@dataclass(frozen=True)
class Accelerometer:
    """A three-axis accelerometer on the body.

    Attributes
    ----------
    noise_density : white noise, one-sided [(m/s^2)/sqrt(Hz)].
    bias : constant bias per axis [m/s^2].
    full_scale, resolution, rate : as :class:`Gyro`'s [m/s^2, m/s^2, Hz].
    position : its mounting point in the body's frame, from the axle's centre [m].
    """

    noise_density: float = 0.0
    bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    full_scale: float = math.inf
    resolution: float = 0.0
    rate: float | None = None
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _imu_checks(self, "accelerometer")
        object.__setattr__(self, "position", vector("accelerometer.position", self.position, 3,
                                                    real, " (x y z in m)"))


def _imu_checks(sensor, name: str) -> None:
    put = lambda key, value: object.__setattr__(sensor, key, value)  # noqa: E731
    put("noise_density", non_negative(f"{name}.noise_density", sensor.noise_density))
    put("bias", vector(f"{name}.bias", sensor.bias, 3, real, " (x y z)"))
    put("full_scale", _finite_or_inf(f"{name}.full_scale", sensor.full_scale))
    put("resolution", non_negative(f"{name}.resolution", sensor.resolution))
    if sensor.rate is not None:
        put("rate", positive(f"{name}.rate", sensor.rate))


#: Defaults of the estimator's design assumptions (``[estimator]``).
TORQUE_NOISE = 0.5
BIAS_WALK_FLOOR = 1e-4


@dataclass(frozen=True)
class EstimatorAssumptions:
    """What the estimator's design assumes beyond the sensors (``[estimator]``).

    Attributes
    ----------
    torque_noise : standard deviation of the torque the model does not know (its errors,
        disturbances), per sample, on each wheel and on the body [N m].
    bias_walk_floor : the least gyro bias random walk the design assumes
        [(rad/s)/sqrt(s)], so that a bias the description calls constant is still tracked.
    """

    torque_noise: float = TORQUE_NOISE
    bias_walk_floor: float = BIAS_WALK_FLOOR

    def __post_init__(self) -> None:
        object.__setattr__(self, "torque_noise",
                           positive("estimator.torque_noise", self.torque_noise))
        object.__setattr__(self, "bias_walk_floor",
                           positive("estimator.bias_walk_floor", self.bias_walk_floor))


@dataclass(frozen=True)
class SensorDescription:
    """The sensors of a robot, their rates, the controller's sample time and its delay.

    Attributes
    ----------
    name : a label.
    encoders, gyro, accelerometer : the sensors; all three or none (ideal: the controller
        sees the true state).
    estimator : the estimator's design assumptions.
    sample_time : the controller's sample time [s], or None (the run's).
    delay_samples : samples between a measurement and its torque, or None (the run's).
    """

    name: str = "ideal"
    encoders: Encoders | None = None
    gyro: Gyro | None = None
    accelerometer: Accelerometer | None = None
    estimator: EstimatorAssumptions = field(default_factory=EstimatorAssumptions)
    sample_time: float | None = None
    delay_samples: int | None = None

    def __post_init__(self) -> None:
        given = [s is not None for s in (self.encoders, self.gyro, self.accelerometer)]
        if any(given) and not all(given):
            missing = [n for n, g in zip(("encoders", "gyro", "accelerometer"), given) if not g]
            raise SensorError(f"{missing[0]}: missing: the estimator needs encoders, a gyro and "
                              "an accelerometer (or none of them: the ideal robot)")
        if self.sample_time is not None:
            object.__setattr__(self, "sample_time", positive("sample_time", self.sample_time))
        if self.delay_samples is not None:
            from mkrobot.simulation.conditions import MAX_DELAY_SAMPLES

            object.__setattr__(self, "delay_samples", integer(
                "delay_samples", self.delay_samples, 0, MAX_DELAY_SAMPLES))

    @property
    def ideal(self) -> bool:
        """Whether the controller sees the true state (no sensor named)."""
        return self.encoders is None

    def reading_std(self, sample_time: float) -> tuple[float, float]:
        """``(gyro, accelerometer)`` white noise per reading [rad/s, m/s^2] for a controller
        of ``sample_time`` [s]: ``density sqrt(rate / 2)``, the rate the sensor's own or the
        controller's."""
        out = []
        for sensor in (self.gyro, self.accelerometer):
            rate = sensor.rate or 1.0 / sample_time
            out.append(sensor.noise_density * math.sqrt(rate / 2))
        return out[0], out[1]

    def check_rates(self, sample_time: float) -> None:
        """OptionError when a sensor's rate is below the controller's (1 / sample_time)."""
        for key, sensor in (("gyro", self.gyro), ("accelerometer", self.accelerometer)):
            if sensor is not None and sensor.rate is not None and sensor.rate * sample_time < 1 - 1e-12:
                raise OptionError(f"{key}.rate", sensor.rate,
                                  f"below the controller's {1 / sample_time:g} Hz (a reading "
                                  "per sample: the sensor must be at least as fast)")

    def as_dict(self) -> dict:
        """The description as TOML-like tables (the inverse of :func:`sensors_from_mapping`)."""
        import dataclasses

        out: dict = {"name": self.name}
        for key in ("encoders", "gyro", "accelerometer"):
            sensor = getattr(self, key)
            if sensor is not None:
                out[key] = {k: (list(v) if isinstance(v, tuple) else
                                ("inf" if v == math.inf else v))
                            for k, v in dataclasses.asdict(sensor).items() if v is not None}
        out["estimator"] = dataclasses.asdict(self.estimator)
        if self.sample_time is not None:
            out["sample_time"] = self.sample_time
        if self.delay_samples is not None:
            out["delay_samples"] = self.delay_samples
        return out


#: The tables and top-level keys of a sensor file.
_TABLES = {"encoders": Encoders, "gyro": Gyro, "accelerometer": Accelerometer,
           "estimator": EstimatorAssumptions}
_TOP = ("name", "sample_time", "delay_samples", *_TABLES)


def sensors_from_mapping(values: dict) -> SensorDescription:
    """A :class:`SensorDescription` from parsed TOML (or :meth:`SensorDescription.as_dict`).

    Raises
    ------
    SensorError
        For an unknown key, a missing sensor, or a value that breaks its rule.
    """
    import dataclasses

    if not isinstance(values, dict):
        raise SensorError("must be a table of sensors")
    unknown = sorted(set(values) - set(_TOP))
    if unknown:
        raise SensorError(f"{unknown[0]}: unknown key (known: {' '.join(_TOP)})")
    args = {}
    try:
        for key, cls in _TABLES.items():
            if key not in values:
                continue
            table = values[key]
            if not isinstance(table, dict):
                raise SensorError(f"{key}: must be a table ([{key}])")
            known = [f.name for f in dataclasses.fields(cls)]
            bad = sorted(set(table) - set(known))
            if bad:
                raise SensorError(f"{key}.{bad[0]}: unknown key (known: {' '.join(known)})")
            if key == "encoders" and "counts_per_turn" not in table:
                raise SensorError("encoders.counts_per_turn: missing")
            args[key] = cls(**table)
        name = values.get("name", "sensors")
        if not isinstance(name, str):
            raise SensorError(f"name: must be a string, got {name!r}")
        return SensorDescription(name=name, sample_time=values.get("sample_time"),
                                 delay_samples=values.get("delay_samples"), **args)
    except OptionError as exc:
        raise SensorError(str(exc)) from None
    except TypeError as exc:
        raise SensorError(f"malformed sensor table ({exc})") from None


def load_sensors(path: str | Path) -> SensorDescription:
    """Load and validate a sensor description (TOML).

    Raises
    ------
    SensorError
        For a missing or malformed file, or a value that breaks its rule (the message names
        the file and the key).
    """
    path = Path(path)
    values = read_toml(path, SensorError)
    try:
        return sensors_from_mapping(values)
    except SensorError as exc:
        raise SensorError(f"{path}: {exc}") from None


__all__ = ["SensorDescription", "Encoders", "Gyro", "Accelerometer", "EstimatorAssumptions",
           "SensorError", "load_sensors", "sensors_from_mapping"]
