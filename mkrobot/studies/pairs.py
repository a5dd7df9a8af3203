"""Paired comparisons of a study's cases: two laws run on the same draws (common random
numbers: run r of every grid point sees the same robot, start and noise), so each pair of
runs tells which law survived that the other did not.

For each grid combination and each pair of cases ``(a, b)`` with as many runs,
``only_a`` counts the replicates that ``a`` survives and ``b`` does not, ``only_b`` the
reverse, and ``p`` is McNemar's exact two-sided p-value: the binomial test of ``only_a``
among the ``only_a + only_b`` discordant pairs at 1/2 (SciPy's ``binomtest``; 1 when no
pair is discordant).
"""
from __future__ import annotations

import itertools

import numpy as np
import pyarrow as pa
from scipy.stats import binomtest

from mkrobot.studies.spec import StudySpec


def mcnemar_p(only_a: int, only_b: int) -> float:
    """McNemar's exact two-sided p-value of the discordant counts."""
    n = only_a + only_b
    return 1.0 if n == 0 else float(binomtest(only_a, n, 0.5).pvalue)


def paired_comparisons(spec: StudySpec, table: pa.Table) -> list[dict]:
    """``[{"a": point, "b": point, "only_a": n, "only_b": n, "p": float}, ...]`` for every
    pair of cases at each grid combination (see the module's docstring); empty without
    cases."""
    if len(spec.cases) < 2:
        return []
    columns = table.select(["point", "replicate", "survived"]).to_pydict()
    survived: dict[int, dict[int, bool]] = {}
    for point, replicate, ok in zip(columns["point"], columns["replicate"], columns["survived"]):
        survived.setdefault(int(point), {})[int(replicate)] = bool(ok)
    combos: dict[tuple, list] = {}
    for p in spec.points:
        rest = tuple((k, _key(v)) for k, v in p.values if k != "case")
        combos.setdefault(rest, []).append(p)
    out = []
    for points in combos.values():
        for a, b in itertools.combinations(points, 2):
            ra, rb = survived.get(a.index, {}), survived.get(b.index, {})
            common = sorted(set(ra) & set(rb))
            if a.runs != b.runs or not common:
                continue
            sa = np.array([ra[r] for r in common])
            sb = np.array([rb[r] for r in common])
            only_a, only_b = int((sa & ~sb).sum()), int((sb & ~sa).sum())
            out.append({"a": dict(a.values), "b": dict(b.values), "only_a": only_a,
                        "only_b": only_b, "p": mcnemar_p(only_a, only_b)})
    return out


def _key(value):
    return value if isinstance(value, (str, int, float, bool)) else repr(value)


def pairs_markdown(pairs: list[dict]) -> str:
    """A table of the paired comparisons (``summary.md``)."""
    if not pairs:
        return ""
    lines = ["| a | b | runs only a survives | runs only b survives | McNemar p |",
             "|---|---|---|---|---|"]
    for pair in pairs:
        lines.append(f"| {_label(pair['a'])} | {_label(pair['b'])} | {pair['only_a']} | "
                     f"{pair['only_b']} | {pair['p']:.3g} |")
    return "\n".join(lines) + "\n"


def _label(point: dict) -> str:
    import json

    return ", ".join(f"{k} {v if isinstance(v, str) else json.dumps(v)}"
                     for k, v in point.items())


__all__ = ["paired_comparisons", "mcnemar_p", "pairs_markdown"]
