"""Compare user-supplied (hand-derived) terms with the symbolic ones at random states."""
from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import casadi as ca
import numpy as np

from mkrobot.derivation.checks import random_points
from mkrobot.derivation.closed_forms import closed_form_side
from mkrobot.derivation.decoupling import derive_expressions
from mkrobot.model import RobotModel

#: Term name -> whether it takes q; the hand functions are ``name(s, [q,] p)``.
TERMS = {
    "inertia": False, "coriolis": False, "input_map": False, "h": False,
    "output_velocity": False, "output_acceleration": True,
    "decoupling_matrix": True, "drift": True,
}


class CompareError(ValueError):
    """A hand file that cannot be loaded or defines none of the known terms."""


@dataclass(frozen=True)
class TermComparison:
    """Worst disagreement of one term over the sample."""

    name: str
    max_abs_error: float
    max_rel_error: float
    worst_state: tuple[float, ...]
    worst_q: float
    passed: bool


def load_hand_module(path: str | Path) -> ModuleType:
    """Import a Python file as a module of hand-derived terms."""
    path = Path(path)
    if not path.is_file():
        raise CompareError(f"{path}: no such file")
    spec = importlib.util.spec_from_file_location("mkrobot_user_hand_terms", path)
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except Exception as exc:  # the user's file: report whatever it raised, in one line
        raise CompareError(f"{path}: cannot import ({type(exc).__name__}: {exc})") from None
    if not any(callable(getattr(module, name, None)) for name in TERMS):
        raise CompareError(f"{path}: defines none of {', '.join(TERMS)}")
    return module


def symbolic_terms(model: RobotModel) -> dict[str, ca.Function]:
    """The symbolic side of each term, as Functions of ``(s, q)``."""
    expr = derive_expressions(model)
    s, q = expr.s, expr.q
    values = {
        "inertia": model.inertia(s[4]), "coriolis": model.coriolis(s[4], s[5:8]),
        "input_map": expr.input_map, "h": expr.h, "output_velocity": expr.output_velocity,
        "output_acceleration": expr.output_acceleration,
        "decoupling_matrix": expr.decoupling_matrix, "drift": expr.drift,
    }
    return {k: ca.Function(k, [s, q], [v]) for k, v in values.items()}


def compare_terms(model: RobotModel, hand: ModuleType | None = None, samples: int = 1000,
                  seed: int = 0, tolerance: float = 1e-8) -> list[TermComparison]:
    """Compare every term ``hand`` defines with the symbolic one; relative error is
    ``|hand - symbolic| / (1 + |symbolic|)``.

    The hand functions get the paper's parameters for the paper's model, else a
    :class:`~mkrobot.derivation.closed_forms.ModelNumbers`; ``hand`` None takes the closed
    forms that fit the model (``closed_forms.closed_form_side``).
    """
    S, Q, _ = random_points(samples, seed)
    default_hand, p = closed_form_side(model)
    hand = default_hand if hand is None else hand
    results = []
    for name, fn in symbolic_terms(model).items():
        user = getattr(hand, name, None)
        if not callable(user):
            continue
        abs_err = np.empty(samples)
        rel_err = np.empty(samples)
        for i in range(samples):
            symbolic = np.array(fn(S[i], Q[i])).squeeze()
            args = (S[i].copy(), float(Q[i]), p) if TERMS[name] else (S[i].copy(), p)
            value = np.asarray(user(*args), dtype=float).squeeze()
            if value.shape != symbolic.shape:
                raise CompareError(f"{name}: returned shape {value.shape}, expected {symbolic.shape}")
            diff = np.abs(value - symbolic)
            abs_err[i] = np.max(diff) if np.all(np.isfinite(diff)) else np.inf
            rel_err[i] = np.max(diff / (1 + np.abs(symbolic))) if np.isfinite(abs_err[i]) else np.inf
        worst = int(np.argmax(rel_err))
        results.append(TermComparison(name, float(np.max(abs_err)), float(rel_err[worst]),
                                      tuple(float(x) for x in S[worst]), float(Q[worst]),
                                      bool(rel_err[worst] <= tolerance)))
    return results
