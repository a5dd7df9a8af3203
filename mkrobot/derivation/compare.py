"""Compare user-supplied (hand-derived) terms with the symbolic ones at random states.

A hand file is a Python module defining any of the functions of :data:`TERMS`
(``docs/guide/hand-derived.md``): ``name(s, p)`` or, for the terms that take it,
``name(s, q, p)``, with ``s`` the state (8,), ``q`` [m/s^2] and ``p`` a
:class:`~mkrobot.params.RobotParams`. Everything the user's code does wrong (a file that is
not Python, raises on import, a wrong signature, a call that raises, a value of the wrong
type or shape) is a :class:`CompareError` naming the function and the exception.
"""
from __future__ import annotations

import difflib
import importlib.machinery
import importlib.util
import inspect
import sys
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Callable

import casadi as ca
import numpy as np

from mkrobot.derivation.checks import random_points
from mkrobot.derivation.closed_forms import closed_form_side
from mkrobot.derivation.decoupling import derive_expressions
from mkrobot.model import RobotModel


@dataclass(frozen=True)
class Term:
    """One comparable term: whether it takes q, and the shape it returns."""

    takes_q: bool
    shape: tuple[int, ...]

    def signature(self, name: str) -> str:
        return f"{name}(s, q, p)" if self.takes_q else f"{name}(s, p)"


#: Term name -> what it takes and returns (shapes after numpy's squeeze).
TERMS = {
    "inertia": Term(False, (3, 3)), "coriolis": Term(False, (3,)),
    "input_map": Term(False, (2, 2)), "h": Term(False, ()),
    "output_velocity": Term(False, (2,)), "output_acceleration": Term(True, (2,)),
    "decoupling_matrix": Term(True, (2, 2)), "drift": Term(True, (2,)),
}
#: Most random states ``--samples`` may ask for: every state costs one call of each hand
#: function (about a minute in all for the built-in terms at this count).
MAX_SAMPLES = 100_000
#: A public function whose name is this close to a term's (difflib ratio) is taken for a
#: misspelt term: an error, not a helper.
NEAR_MISS_RATIO = 0.8


class CompareError(ValueError):
    """A hand file that cannot be loaded or used; the message names the function and why."""


@dataclass(frozen=True)
class HandTerms:
    """The terms a hand file defines.

    Attributes
    ----------
    label : the file, for messages.
    functions : term name -> the user's function.
    unknown : public functions of the file that are no term (not compared), with the
        closest term names.
    """

    label: str
    functions: dict[str, Callable]
    unknown: tuple[tuple[str, tuple[str, ...]], ...] = ()


@dataclass(frozen=True)
class TermComparison:
    """Worst disagreement of one term over the sample.

    ``entry`` is the index of the worst matrix or vector entry (``()`` for a scalar);
    ``worst_q`` is None for the terms that do not take q; ``hand`` and ``symbolic`` are that
    entry's values at the worst state.
    """

    name: str
    max_abs_error: float
    max_rel_error: float
    entry: tuple[int, ...]
    worst_state: tuple[float, ...]
    worst_q: float | None
    hand: float
    symbolic: float
    passed: bool

    @property
    def entry_label(self) -> str:
        """``inertia[0, 2]``, ``coriolis[1]`` or ``h``."""
        return self.name + (f"[{', '.join(map(str, self.entry))}]" if self.entry else "")


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _short(value) -> str:
    """``str 'a'``: the type and a short repr of a value, for messages."""
    text = " ".join(repr(value).split())
    return f"{type(value).__name__} {text if len(text) <= 40 else text[:37] + '...'}"


def _check_signature(label: str, name: str, fn: Callable) -> None:
    term = TERMS[name]
    try:
        signature = inspect.signature(fn)
    except (TypeError, ValueError):
        return  # not introspectable (a builtin): the call will tell
    try:
        signature.bind(*range(3 if term.takes_q else 2))
    except TypeError as exc:
        raise CompareError(f"{label}: {name}{signature}: wrong signature ({exc}); expected "
                           f"{term.signature(name)}") from None


def hand_terms(module: ModuleType, label: str | None = None) -> HandTerms:
    """The terms ``module`` defines, checked (callable, signature) and the unknown names.

    Raises
    ------
    CompareError
        For a term that is not a function or has a wrong signature, a public function whose
        name is a near miss of a term's, or a module that defines no term.
    """
    label = label or module.__name__
    functions = {}
    for name in TERMS:
        if not hasattr(module, name):
            continue
        fn = getattr(module, name)
        if not callable(fn):
            raise CompareError(f"{label}: {name} = {_short(fn)} is not a function "
                               f"{TERMS[name].signature(name)}")
        _check_signature(label, name, fn)
        functions[name] = fn
    unknown = []
    for name, obj in sorted(vars(module).items()):
        if (name.startswith("_") or name in TERMS or not inspect.isfunction(obj)
                or obj.__module__ != module.__name__):
            continue
        close = tuple(difflib.get_close_matches(name, TERMS, n=2, cutoff=0.6))
        near = difflib.get_close_matches(name, TERMS, n=1, cutoff=NEAR_MISS_RATIO)
        if near:
            raise CompareError(f"{label}: {name} is not a term; did you mean {near[0]}? (rename "
                               "it, or start a helper's name with _)")
        unknown.append((name, close))
    if not functions:
        raise CompareError(f"{label}: defines none of {', '.join(TERMS)}")
    return HandTerms(label, functions, tuple(unknown))


def load_hand_module(path: str | Path) -> HandTerms:
    """Import a Python file of hand-derived terms.

    Raises
    ------
    CompareError
        For a missing file, one that is not Python or raises on import, and the cases of
        :func:`hand_terms`.
    """
    path = Path(path)
    if not path.is_file():
        raise CompareError(f"{path}: no such file")
    name = "mkrobot_user_hand_terms"
    spec = importlib.util.spec_from_loader(
        name, importlib.machinery.SourceFileLoader(name, str(path)))  # any extension
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # so that dataclasses and pickling in the file work
    try:
        spec.loader.exec_module(module)
    except (Exception, SystemExit) as exc:  # the user's file: whatever it raised, in one line
        raise CompareError(f"{path}: cannot import ({_one_line(exc)})") from None
    finally:
        sys.modules.pop(name, None)
    return hand_terms(module, str(path))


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


def _symbolic_values(fn: ca.Function, S: np.ndarray, Q: np.ndarray, shape) -> np.ndarray:
    """``fn`` at every state, shape (n, *shape) (CasADi stores matrices column-major)."""
    n = len(S)
    out = np.array(fn.map(n)(S.T, Q[None, :]))
    rows, cols = fn.size_out(0)
    return out.reshape(rows, n, cols).transpose(1, 0, 2).reshape((n, *shape))


def _hand_value(hand: HandTerms, name: str, s: np.ndarray, q: float, p) -> np.ndarray:
    term = TERMS[name]
    args = (s.copy(), q, p) if term.takes_q else (s.copy(), p)
    where = f"s = ({', '.join(f'{x:.6g}' for x in s)})" + (f", q = {q:.6g}" if term.takes_q else "")
    try:
        value = hand.functions[name](*args)
    except (Exception, SystemExit) as exc:
        raise CompareError(f"{hand.label}: {term.signature(name)} raised {_one_line(exc)} "
                           f"at {where}") from None
    expected = ("a real number" if not term.shape
                else f"an array of real numbers of shape {term.shape}")
    try:
        array = np.asarray(value)
        if np.iscomplexobj(array):
            raise TypeError("complex values")
        array = array.astype(float).squeeze()
    except (TypeError, ValueError) as exc:
        raise CompareError(f"{hand.label}: {term.signature(name)} returned {_short(value)} "
                           f"({_one_line(exc)}), expected {expected}") from None
    if array.shape != term.shape:
        raise CompareError(f"{hand.label}: {term.signature(name)} returned shape "
                           f"{np.shape(value)}, expected {expected}")
    return array


def compare_terms(model: RobotModel, hand: HandTerms | None = None, samples: int = 1000, seed: int = 0,
                  tolerance: float = 1e-8,
                  progress: Callable[[int], None] | None = None) -> list[TermComparison]:
    """Compare every term ``hand`` defines with the symbolic one at ``samples`` random states.

    The error of an entry is ``|hand - symbolic| / (1 + |symbolic|)`` (NaN or an infinity on
    one side only counts as infinite; the same non-finite value on both sides agrees).
    ``progress(k)`` is called after every k hand calls. The hand functions get the paper's
    parameters for the paper's model, else a
    :class:`~mkrobot.derivation.closed_forms.ModelNumbers`; ``hand`` None takes the closed
    forms that fit the model (``closed_forms.closed_form_side``).

    Raises
    ------
    CompareError
        When a hand function raises or returns a value of the wrong type or shape.
    ValueError
        For ``samples`` outside 1..MAX_SAMPLES.
    """
    if not 1 <= samples <= MAX_SAMPLES:
        raise ValueError(f"samples: must be from 1 to {MAX_SAMPLES}, got {samples}")
    S, Q, _ = random_points(samples, seed)
    default_hand, p = closed_form_side(model)
    hand = hand_terms(default_hand, "built-in closed forms") if hand is None else hand
    symbolic = symbolic_terms(model)
    results = []
    for name, fn in symbolic.items():
        if name not in hand.functions:
            continue
        shape = TERMS[name].shape
        want = _symbolic_values(fn, S, Q, shape)
        got = np.empty_like(want)
        for i in range(samples):
            got[i] = _hand_value(hand, name, S[i], float(Q[i]), p)
            if progress is not None:
                progress(1)
        results.append(_worst(name, got, want, S, Q, tolerance))
    return results


def _worst(name, got, want, S, Q, tolerance) -> TermComparison:
    n = len(S)
    with np.errstate(invalid="ignore"):
        diff = np.abs(got - want)
        same = (got == want) | (np.isnan(got) & np.isnan(want))
        diff = np.where(same, 0.0, np.where(np.isfinite(diff), diff, np.inf))
        rel = diff / (1 + np.where(np.isfinite(want), np.abs(want), 0.0))
    flat = rel.reshape(n, -1)
    index = int(np.argmax(flat))
    sample, position = divmod(index, flat.shape[1])
    entry = (tuple(int(i) for i in np.unravel_index(position, want.shape[1:]))
             if want.ndim > 1 else ())
    return TermComparison(
        name, float(diff.max()), float(flat[sample, position]), entry,
        tuple(float(x) for x in S[sample]), float(Q[sample]) if TERMS[name].takes_q else None,
        float(got[sample].reshape(-1)[position]), float(want[sample].reshape(-1)[position]),
        bool(flat[sample, position] <= tolerance))
