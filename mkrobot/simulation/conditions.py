"""What a real robot adds between the controller and the plant: actuator limits, measurement
noise and quantization, a delay of the sampled controller, disturbance torques.

Every condition runs in the C loop (``runtime/csrc/mk_sim.c``); this is its description. The
defaults are the ideal robot, and a run with the defaults is exactly the run without them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from mkrobot.simulation.validate import OptionError, integer, non_negative, positive, real, vector

#: Longest delay the loop holds [samples].
MAX_DELAY_SAMPLES = 64
#: Options that act on a sampled controller only (they need ``sample_time``).
SAMPLED_ONLY = ("noise_std", "encoder_counts", "delay_samples", "torque_rate_limit")


@dataclass(frozen=True)
class Conditions:
    """The conditions of one run.

    Attributes
    ----------
    torque_limit : each applied wheel torque clipped to ``|u_i| <= torque_limit`` [N m]; None:
        no limit.
    torque_rate_limit : ``|u_i(t_k) - u_i(t_k-1)| <= torque_rate_limit * Ts`` [N m/s]; None: no
        limit. The actuator starts at zero torque.
    noise_std : standard deviations of Gaussian measurement noise on (x, y) [m], on
        (phi1, phi2, alpha) [rad] and on (eta1, eta2, eta3) [m/s]; drawn once per sample.
    noise_seed : seed of the noise stream, 0 <= seed < 2**64.
    encoder_counts : counts per revolution of the wheel encoders; phi1 and phi2 are measured
        rounded to the nearest count (after the noise). None: exact.
    delay_samples : the torque computed from the measurement of sample k is applied from
        sample k + delay_samples on (zero torque before the first arrives).
    disturbance : torques on the body, on wheel 1 and on wheel 2 against the ground [N m].
    disturbance_start : the disturbance acts from this time on [s] (0: constant).
    """

    torque_limit: float | None = None
    torque_rate_limit: float | None = None
    noise_std: tuple[float, float, float] = (0.0, 0.0, 0.0)
    noise_seed: int = 0
    encoder_counts: int | None = None
    delay_samples: int = 0
    disturbance: tuple[float, float, float] = (0.0, 0.0, 0.0)
    disturbance_start: float = 0.0

    def __post_init__(self) -> None:
        def put(name, value):
            object.__setattr__(self, name, value)

        for name in ("torque_limit", "torque_rate_limit"):
            if getattr(self, name) is not None:
                put(name, positive(name, getattr(self, name)))
        put("noise_std", vector("noise_std", self.noise_std, 3, non_negative,
                                " (POS ANGLE SPEED)"))
        put("noise_seed", integer("noise_seed", self.noise_seed, 0, 2**64 - 1))
        if self.encoder_counts is not None:
            put("encoder_counts", integer("encoder_counts", self.encoder_counts, 1, 2**31 - 1))
        put("delay_samples", integer("delay_samples", self.delay_samples, 0, MAX_DELAY_SAMPLES))
        put("disturbance", vector("disturbance", self.disturbance, 3, real,
                                  " (BODY WHEEL1 WHEEL2)"))
        put("disturbance_start", non_negative("disturbance_start", self.disturbance_start))

    @property
    def sampled_only_set(self) -> tuple[str, ...]:
        """The options set here that need a sampled controller."""
        default = Conditions.__dataclass_fields__
        return tuple(name for name in SAMPLED_ONLY
                     if getattr(self, name) != default[name].default)

    @property
    def disturbed(self) -> bool:
        """Whether a disturbance torque acts."""
        return any(v != 0.0 for v in self.disturbance)

    def c_values(self) -> dict:
        """The loop's configuration fields (``mk_sim_config``) of these conditions."""
        return {
            "torque_limit": math.inf if self.torque_limit is None else self.torque_limit,
            "torque_rate_limit": (math.inf if self.torque_rate_limit is None
                                  else self.torque_rate_limit),
            "noise_std": self.noise_std, "noise_seed": self.noise_seed,
            "encoder_counts": self.encoder_counts or 0, "delay_samples": self.delay_samples,
            "disturbance": self.disturbance, "disturbance_start": self.disturbance_start,
        }


def require_sampling(conditions: Conditions, sample_time) -> None:
    """OptionError when a sampled-only condition is set without a sample time."""
    if sample_time is None and conditions.sampled_only_set:
        name = conditions.sampled_only_set[0]
        raise OptionError(name, getattr(conditions, name),
                          "needs sample_time (the controller sees one measurement per sample)")


__all__ = ["Conditions", "MAX_DELAY_SAMPLES", "OptionError", "require_sampling"]
