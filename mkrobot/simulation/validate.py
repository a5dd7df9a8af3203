"""Checks of option values, shared by the option objects: each failure is an
:class:`OptionError` naming the key, the value and the rule."""
from __future__ import annotations

import math
import numbers
import re

import numpy as np


class OptionError(ValueError):
    """An option value that breaks a rule.

    Attributes
    ----------
    key : the option's name as a key (``sample_time``); the CLI shows ``--sample-time``.
    value : the value given.
    rule : what the value must be.
    """

    def __init__(self, key: str, value, rule: str):
        self.key, self.value, self.rule = key, value, rule
        super().__init__(f"{key} {show(value)}: {rule}")

    def message(self, label: str, rename=None) -> str:
        """The same message with ``label`` in place of the key (``--sample-time``), and each
        key named in the rule renamed by ``rename(key)`` when given (``sample_time`` ->
        ``--sample-time``)."""
        rule = self.rule
        if rename is not None:
            rule = re.sub(r"\b[a-z][a-z0-9]*(?:_[a-z0-9]+)+\b|\bstep\b|(?<=needs )(?:integral|observer)\b",
                          lambda m: rename(m.group(0)), rule)
        return f"{label} {show(self.value)}: {rule}"


def show(value) -> str:
    """A short text of a value for messages (numbers as given, vectors space-separated)."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return " ".join(show(v) for v in value)
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def real(key: str, value) -> float:
    """``value`` as a finite float (bool and non-numbers refused)."""
    if type(value) is float and math.isfinite(value):    # the common case, fast
        return value
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise OptionError(key, value, "must be a number")
    value = float(value)
    if not math.isfinite(value):
        raise OptionError(key, value, "must be finite")
    return value


def positive(key: str, value) -> float:
    """A finite number > 0."""
    value = real(key, value)
    if not value > 0:
        raise OptionError(key, value, "must be positive")
    return value


def non_negative(key: str, value) -> float:
    """A finite number >= 0."""
    value = real(key, value)
    if not value >= 0:
        raise OptionError(key, value, "must be non-negative")
    return value


def integer(key: str, value, low: int, high: int | None = None) -> int:
    """An integer in ``[low, high]`` (a float with an integral value is accepted)."""
    if isinstance(value, (bool, np.bool_)):
        raise OptionError(key, value, "must be an integer")
    if isinstance(value, numbers.Real) and not isinstance(value, numbers.Integral):
        if not (math.isfinite(value) and float(value).is_integer()):
            raise OptionError(key, value, "must be an integer")
        value = int(value)
    if not isinstance(value, numbers.Integral):
        raise OptionError(key, value, "must be an integer")
    value = int(value)
    if value < low or (high is not None and value > high):
        rule = f"must be >= {low}" if high is None else f"must be in {low}..{high}"
        raise OptionError(key, value, rule)
    return value


def vector(key: str, value, size: int, check=real, names: str = "") -> tuple[float, ...]:
    """A list, tuple or numpy array of ``size`` numbers, each passing ``check``, as a tuple."""
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
        raise OptionError(key, value, f"needs {size} numbers{names}")
    items = list(np.asarray(value, dtype=object).ravel()) if isinstance(value, np.ndarray) else list(value)
    if len(items) != size:
        raise OptionError(key, value, f"needs {size} numbers{names}")
    try:
        return tuple(check(key, v) for v in items)
    except OptionError as exc:
        raise OptionError(key, value, exc.rule + (names and f" ({names.strip(' ()')})")) from None
