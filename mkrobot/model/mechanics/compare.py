"""Entry-by-entry comparison of two models' M, N and B over alpha and a box of eta.

Samples: ``alpha`` on a grid of [-pi, pi] (361 points) crossed with ``eta`` on a 5^3 grid of
the box ``[-box, box]^3`` (corners included). Per entry: the largest absolute difference,
where it occurs, and the relative difference ``max |a - b| / max |b|`` (the reference
entry's largest magnitude over the samples; the other model's when the reference entry is
identically zero; 0 when both are).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

#: Below this relative difference an entry counts as agreeing (rounding of the two forms).
AGREEMENT = 1e-12


@dataclass(frozen=True)
class EntryDifference:
    """One entry of M (3x3), N (3) or B (3x2)."""

    term: str
    index: tuple[int, ...]
    max_abs_difference: float
    max_rel_difference: float
    worst_at: dict[str, float]
    model_value: float        #: the compared model's entry at ``worst_at``
    reference_value: float    #: the reference's entry there

    @property
    def agrees(self) -> bool:
        return self.max_rel_difference <= AGREEMENT

    def as_json(self) -> dict:
        return {"term": self.term, "index": list(self.index),
                "max_abs_difference": self.max_abs_difference,
                "max_rel_difference": self.max_rel_difference, "worst_at": self.worst_at,
                "derived_value": self.model_value, "paper_value": self.reference_value}


def sample_points(box: float = 5.0, alphas: int = 361, per_axis: int = 5) -> np.ndarray:
    """``(alpha, eta1, eta2, eta3)`` rows: the alpha grid crossed with the eta grid."""
    alpha = np.linspace(-np.pi, np.pi, alphas)
    axis = np.linspace(-box, box, per_axis)
    etas = np.array(np.meshgrid(axis, axis, axis, indexing="ij")).reshape(3, -1).T
    return np.column_stack([np.repeat(alpha, len(etas)), np.tile(etas, (alphas, 1))])


def _entries(model, points: np.ndarray) -> dict[str, np.ndarray]:
    alpha, eta = ca.SX.sym("alpha"), ca.SX.sym("eta", 3)
    fn = ca.Function("terms", [alpha, eta], [ca.vec(model.inertia(alpha)),
                                             model.coriolis(alpha, eta),
                                             ca.vec(ca.DM(model.input_matrix()) + 0 * alpha)])
    n = len(points)
    M, N, B = (np.array(x).T for x in fn.map(n)(points[:, 0].reshape(1, -1), points[:, 1:].T))
    return {"M": M.reshape(n, 3, 3, order="F"), "N": N, "B": B.reshape(n, 3, 2, order="F")}


def compare_models(model, reference, box: float = 5.0) -> list[EntryDifference]:
    """Every entry of ``model``'s M, N, B against ``reference``'s (M row-major, then N, B)."""
    points = sample_points(box)
    mine, theirs = _entries(model, points), _entries(reference, points)
    out = []
    for term in ("M", "N", "B"):
        shape = mine[term].shape[1:]
        for index in np.ndindex(*shape):
            a = mine[term][(slice(None),) + index]
            b = theirs[term][(slice(None),) + index]
            diff = np.abs(a - b)
            k = int(np.argmax(diff))
            scale = float(np.abs(b).max()) or float(np.abs(a).max())
            rel = float(diff[k]) / scale if scale else 0.0
            at = {"alpha": float(points[k, 0])}
            if term == "N":
                at.update(eta1=float(points[k, 1]), eta2=float(points[k, 2]),
                          eta3=float(points[k, 3]))
            out.append(EntryDifference(term, tuple(int(i) for i in index), float(diff[k]), rel,
                                       at, float(a[k]), float(b[k])))
    return out
