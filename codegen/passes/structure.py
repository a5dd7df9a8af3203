"""Structure of a symbolic square matrix found from its expressions, and a solve that uses it.

What is decided, and how:

* **equal** (and **zero**) entries: the difference of the two entries has the zero canonical
  form of :mod:`codegen.passes.simplify` (exact rational coefficients, reduced modulo ``sin^2 + cos^2
  = 1``). This is a proof: every step of the canonical form is an identity of real
  arithmetic, so the entries agree wherever both are defined. With ``coefficient_rtol > 0`` entries also count as
  equal when every coefficient of the difference is at most ``coefficient_rtol`` times the
  largest coefficient of the two entries: equal *up to the rounding of their coefficients*
  (for matrices whose coefficients were computed along different paths), stated as such.
* **different** entries: a random point where the two entries, evaluated in long double,
  differ by more than ``witness_rtol`` relative (1e-9: far above the rounding of a matrix
  entry's evaluation) proves that they are not equal.
* entries that neither test separates are **undecided** and treated as different (a missed
  structure costs operations, never correctness).

A **symmetric permutation** ``p`` has ``M[p[i], p[j]] = M[i, j]`` for all ``i, j`` (``P M P^T =
M``). From commuting involutions among them, the **symmetry-adapted basis** ``V`` (integer
columns, joint eigenvectors of the permutation matrices) puts ``V^T M V`` in block-diagonal
form; the off-block zeros are then proven like any zero entry, and blocks split further along
proven zeros. :class:`BlockSolve` solves ``M x = b`` as ``x = V K^-1 V^T b`` with ``K = V^T M
V``, each block by its adjugate: one division per block, or one for all.

A matrix without a symmetric permutation may still have a **near symmetry**: with ``e_i +
e_j, e_i - e_j`` in place of ``e_i, e_j``, entries of ``V^T M V`` can be proven constant (e.g.
``M_ii - M_jj``); the pair whose basis proves the most zero, then constant entries is taken
(constant pivots first), the identity when none gains.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Sequence

import casadi as ca
import numpy as np

from codegen.interpret import evaluate
from codegen.passes.canonical import Algebra, Poly, SimplifyOptions, add_scaled
from codegen.passes.simplify import rebuild, simplify

#: Verdicts of :meth:`MatrixStructure.relation`.
EQUAL, DIFFERENT, UNDECIDED = "equal", "different", "undecided"


@dataclass(frozen=True)
class StructureOptions:
    """How entries are compared.

    Attributes
    ----------
    coefficient_rtol : 0 for exact equality of canonical forms; else the relative size of the
        difference's coefficients accepted as rounding of the coefficients (the blocks then
        drop off-block entries of that size: a change at the level of that rounding).
    witness_points : random points tried to prove two entries different.
    witness_rtol : relative difference (to the entries' magnitude) that counts as different.
    seed : seed of the witness points.
    scale : the witness points are uniform in ``[-scale, scale]`` per symbol element.
    """

    coefficient_rtol: float = 0.0
    witness_points: int = 8
    witness_rtol: float = 1e-9
    seed: int = 0
    scale: float = 3.0
    simplify: SimplifyOptions = field(default_factory=SimplifyOptions)


@dataclass(frozen=True)
class MatrixStructure:
    """The structure of an ``n x n`` matrix.

    Attributes
    ----------
    size : ``n``.
    relations : ``relations[(i, j), (k, l)]`` for each pair of entries (``(i, j) <= (k, l)``
        in row-major order), one of ``"equal"``, ``"different"``, ``"undecided"``.
    zero : proven zero entries.
    symmetric : ``M = M^T`` proven.
    permutations : proven symmetric permutations other than the identity.
    basis : ``V`` (``n x n`` integers), columns grouped by block.
    blocks : the column indices of ``V`` of each diagonal block of ``V^T M V``.
    """

    size: int
    relations: dict
    zero: frozenset
    symmetric: bool
    permutations: tuple[tuple[int, ...], ...]
    basis: np.ndarray
    blocks: tuple[tuple[int, ...], ...]

    def relation(self, a: tuple[int, int], b: tuple[int, int]) -> str:
        """Verdict on entries ``a`` and ``b`` (``"equal"``, ``"different"``, ``"undecided"``)."""
        if a == b:
            return EQUAL
        return self.relations[(a, b) if a < b else (b, a)]


class _Entries:
    """Canonical values and witness evaluations of a matrix's entries."""

    def __init__(self, matrix: ca.SX, symbols: Sequence[ca.SX], options: StructureOptions):
        self.options = options
        self.algebra = Algebra(options.simplify)
        fn = ca.Function("entries", list(symbols), [ca.densify(ca.vec(matrix))])
        (self.values,) = self.algebra.convert([ca.vec(matrix)], symbols)
        n = matrix.shape[0]
        self.n = n
        rng = np.random.default_rng(options.seed)
        points = [rng.uniform(-options.scale, options.scale, (options.witness_points, s.numel()))
                  for s in symbols]
        (self.samples,) = evaluate(fn, points, np.longdouble)  # (points, n*n), column-major

    def poly(self, i: int, j: int):
        return self.values[j * self.n + i]

    def sample(self, i: int, j: int) -> np.ndarray:
        return self.samples[:, j * self.n + i]

    def compare(self, a: tuple[int, int], b: tuple[int, int]) -> str:
        """Verdict on ``M[a] = M[b]``."""
        p, q = self.poly(*a), self.poly(*b)
        diff = add_scaled(p, q, Fraction(-1))
        if self.algebra.is_zero(diff):
            return EQUAL
        rtol = self.options.coefficient_rtol
        if rtol > 0:
            reduced = self.algebra.trig_normal_form(diff)
            biggest = max([abs(c) for c in list(p.values()) + list(q.values())] or [0])
            if all(abs(c) <= rtol * biggest for c in reduced.values()):
                return EQUAL
        x, y = self.sample(*a), self.sample(*b)
        gap = np.abs(x - y)
        size = np.maximum(np.abs(x), np.abs(y))
        if np.any(gap > self.options.witness_rtol * np.maximum(size, 1e-300)) and np.any(gap > 0):
            return DIFFERENT
        return UNDECIDED


def analyze(matrix: ca.SX, symbols: Sequence[ca.SX],
            options: StructureOptions = StructureOptions()) -> MatrixStructure:
    """The structure of the square SX ``matrix`` whose free symbols are ``symbols``."""
    n = matrix.shape[0]
    if matrix.shape != (n, n):
        raise ValueError(f"matrix: must be square, got shape {matrix.shape}")
    entries = _Entries(matrix, symbols, options)
    cells = [(i, j) for i in range(n) for j in range(n)]
    relations = {(a, b): entries.compare(a, b) for a, b in itertools.combinations(cells, 2)}
    zero = frozenset(c for c in cells if entries.algebra.is_zero(entries.poly(*c)))

    def equal(a, b):
        return a == b or relations[(a, b) if a < b else (b, a)] == EQUAL

    symmetric = all(equal((i, j), (j, i)) for i in range(n) for j in range(i + 1, n))
    permutations = tuple(p for p in itertools.permutations(range(n))
                         if p != tuple(range(n))
                         and all(equal((p[i], p[j]), (i, j)) for i, j in cells))
    basis, groups = _adapted_basis(n, permutations)
    if symmetric and not permutations:
        basis = _pair_basis(matrix, symbols, options, basis)
    blocks = _split_blocks(matrix, symbols, basis, groups, options) if symmetric else (
        tuple(range(n)),)
    order = [c for block in blocks for c in block]
    return MatrixStructure(n, relations, zero, symmetric, permutations,
                           basis[:, order], tuple(tuple(range(k, k + len(b))) for k, b in
                                                  zip(np.cumsum([0] + [len(b) for b in
                                                                       blocks])[:-1], blocks)))


def _commuting_involutions(permutations) -> list[tuple[int, ...]]:
    chosen: list[tuple[int, ...]] = []
    for p in permutations:
        if any(p[p[i]] != i for i in range(len(p))):
            continue
        if all(all(p[c[i]] == c[p[i]] for i in range(len(p))) for c in chosen):
            chosen.append(p)
    return chosen


def _independent_columns(columns: list[list[Fraction]]) -> list[list[Fraction]]:
    """The columns that are linearly independent of the ones before them (exact)."""
    kept, reduced = [], []
    for col in columns:
        v = list(col)
        for pivot, r in reduced:
            if v[pivot]:
                f = v[pivot] / r[pivot]
                v = [a - f * b for a, b in zip(v, r)]
        nz = [k for k, a in enumerate(v) if a]
        if nz:
            reduced.append((nz[0], v))
            kept.append(col)
    return kept


def _primitive(column: list[int]) -> list[Fraction]:
    """An integer column divided by the gcd of its entries."""
    g = int(np.gcd.reduce([abs(x) for x in column])) or 1
    return [Fraction(x // g) for x in column]


def _adapted_basis(n: int, permutations) -> tuple[np.ndarray, list[list[int]]]:
    """Integer joint eigenvectors of commuting involutions, grouped by their signs."""
    involutions = _commuting_involutions(permutations)
    columns, groups = [], []
    for signs in itertools.product((1, -1), repeat=len(involutions)):
        # projector onto the joint eigenspace, times 2^k (integer)
        proj = np.eye(n, dtype=object)
        for sign, p in zip(signs, involutions):
            perm = np.zeros((n, n), dtype=object)
            for i in range(n):
                perm[p[i], i] = 1
            proj = proj.dot(np.eye(n, dtype=object) + sign * perm)
        cols = _independent_columns([_primitive([int(x) for x in proj[:, j]]) for j in range(n)])
        if cols:
            groups.append(list(range(len(columns), len(columns) + len(cols))))
            columns.extend(cols)
    basis = np.array([[int(c[i]) for c in columns] for i in range(n)], dtype=np.int64)
    return basis, groups


def _constant_entries(matrix, symbols, basis, options) -> list[list[Poly | None]]:
    """The entries of ``V^T M V`` proven constant (canonical form without atoms; ``{}`` for
    zero), None for the others."""
    V = ca.DM(basis.astype(float))
    entries = _Entries(ca.mtimes(ca.mtimes(V.T, matrix), V), symbols, options)
    n = basis.shape[1]
    forms = [[entries.algebra.trig_normal_form(entries.poly(i, j)) for j in range(n)]
             for i in range(n)]
    return [[p if all(m == () for m in p) else None for p in row] for row in forms]


def _pair_basis(matrix, symbols, options, identity) -> np.ndarray:
    """For a matrix without a symmetric permutation: of the bases that replace ``e_i, e_j``
    by ``e_i + e_j, e_i - e_j`` (one pair ``i < j``), the one whose ``V^T M V`` has the most
    entries proven zero, then the most proven constant (upper triangle), if that is more
    than ``M`` has (so a zero pattern is never traded for constants); its columns
    with constant diagonal entries first (a factorization that pivots on them divides by
    constants). A near symmetry, e.g. ``M11 - M22`` constant: the pair's entries of ``V^T M
    V`` are constants. Else ``identity`` as given. Any invertible ``V`` gives ``M^-1 = V
    (V^T M V)^-1 V^T`` exactly: the choice changes the cost only."""
    n = identity.shape[0]

    def score(basis):
        const = _constant_entries(matrix, symbols, basis, options)
        upper = [const[i][j] for i in range(n) for j in range(i, n)]
        return (sum(c == {} for c in upper), sum(c is not None for c in upper)), const

    best, (best_score, best_const) = identity, score(identity)
    for i, j in itertools.combinations(range(n), 2):
        basis = np.eye(n, dtype=np.int64)
        basis[:, i] = 0
        basis[:, j] = 0
        basis[i, i], basis[j, i], basis[i, j], basis[j, j] = 1, 1, 1, -1
        got, const = score(basis)
        if got > best_score:
            best, best_score, best_const = basis, got, const
    if best is identity:
        return identity
    order = sorted(range(n), key=lambda k: (best_const[k][k] is None, k))
    return best[:, order]


def _split_blocks(matrix, symbols, basis, groups, options) -> tuple[tuple[int, ...], ...]:
    """Blocks of ``V^T M V``: the symmetry groups, proven block-diagonal, split further into
    the connected components of the entries not proven zero."""
    V = ca.DM(basis.astype(float))
    K = ca.mtimes(ca.mtimes(V.T, matrix), V)
    entries = _Entries(K, symbols, options)
    n = basis.shape[1]
    polys = [[entries.algebra.trig_normal_form(entries.poly(i, j)) for j in range(n)]
             for i in range(n)]
    scale = max([abs(c) for row in polys for p in row for c in p.values()] or [0])
    rtol = options.coefficient_rtol

    def negligible(p):  # zero, or (asked for) zero up to the rounding of coefficients
        return not p or (rtol > 0 and all(abs(c) <= rtol * scale for c in p.values()))

    nonzero = [[not negligible(polys[i][j]) for j in range(n)] for i in range(n)]
    for g, h in itertools.combinations(groups, 2):
        if any(nonzero[i][j] for i in g for j in h):  # cannot happen: P M P^T = M was proven
            raise AssertionError("symmetry-adapted basis: off-block entry not zero")
    seen, blocks = set(), []
    for start in range(n):
        if start in seen:
            continue
        component, stack = [], [start]
        while stack:
            i = stack.pop()
            if i in seen:
                continue
            seen.add(i)
            component.append(i)
            stack.extend(j for j in range(n) if nonzero[i][j] and j not in seen)
        blocks.append(tuple(sorted(component)))
    return tuple(blocks)


# --------------------------------------------------------------------------- the solve


def _adjugate_and_det(K: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Adjugate and determinant of a small symmetric block (cofactor expansion, n <= 3)."""
    n = K.shape[0]
    if n == 1:
        return ca.SX.ones(1, 1), K[0, 0]
    if n == 2:
        adj = ca.vertcat(ca.horzcat(K[1, 1], -K[0, 1]), ca.horzcat(-K[1, 0], K[0, 0]))
        return adj, K[0, 0] * K[1, 1] - K[0, 1] * K[1, 0]
    if n == 3:
        cof = ca.SX(3, 3)
        for i in range(3):
            for j in range(i, 3):  # K symmetric: so is its cofactor matrix
                r = [k for k in range(3) if k != i]
                c = [k for k in range(3) if k != j]
                minor = K[r[0], c[0]] * K[r[1], c[1]] - K[r[0], c[1]] * K[r[1], c[0]]
                cof[i, j] = cof[j, i] = minor if (i + j) % 2 == 0 else -minor
        det = K[0, 0] * cof[0, 0] + K[0, 1] * cof[0, 1] + K[0, 2] * cof[0, 2]
        return cof.T, det
    raise ValueError(f"block of size {n}: adjugate solve supports blocks up to 3x3")


def _ldl_factors(Kb: ca.SX, define=lambda name, x: x):
    """``(L, r)`` with ``Kb = L diag(1 / r) L^T``, ``L`` unit lower triangular (no pivoting:
    for a symmetric positive definite block the pivots are positive), each pivot's reciprocal
    and each multiplier passed through ``define(name, value)``."""
    n = Kb.shape[0]
    L = ca.SX.eye(n)
    unscaled = [[None] * n for _ in range(n)]   # u[i][j] = L[i, j] d_j
    r = ca.SX(n, 1)
    for j in range(n):
        for i in range(j, n):
            value = Kb[i, j]
            for k in range(j):
                value = value - L[i, k] * unscaled[j][k]
            unscaled[i][j] = value
        r[j] = define(f"ldl_r{j}", 1 / unscaled[j][j])
        for i in range(j + 1, n):
            unscaled[i][j] = define(f"ldl_u{i}{j}", unscaled[i][j])
            L[i, j] = define(f"ldl_l{i}{j}", unscaled[i][j] * r[j])
    return L, r


def _ldl_solve(L: ca.SX, r: ca.SX, c: ca.SX) -> ca.SX:
    """``(L diag(1/r) L^T)^-1 c``: forward and back substitution, columns of ``c``."""
    n = L.shape[0]
    z = [None] * n
    for i in range(n):
        z[i] = c[i, :]
        for k in range(i):
            if not L[i, k].is_zero():
                z[i] = z[i] - L[i, k] * z[k]
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = z[i] * r[i]
        for k in range(i + 1, n):
            if not L[k, i].is_zero():
                x[i] = x[i] - L[k, i] * x[k]
    return ca.vertcat(*x)


@dataclass(frozen=True)
class BlockSolve:
    """``M^-1 b`` through the blocks of ``K = V^T M V``: ``M^-1 = V K^-1 V^T``.

    Each block is inverted by its adjugate, ``K_b^-1 = adj(K_b) r_b`` with ``r_b = 1 /
    det(K_b)``: one division per block, or one for all blocks when ``shared``. With
    ``ldl_from`` set, blocks of at least that size are solved by ``K_b = L D L^T`` instead
    (forward and back substitution, one division per pivot, no inverse formed): fewer
    operations for a dense 3x3 block with a few right-hand sides.

    Attributes
    ----------
    basis : ``V`` as a DM.
    blocks : column indices of each block.
    block_matrices : ``K`` restricted to each block.
    adjugates, determinants, reciprocals : of each block.
    shared : whether the reciprocals share one division.
    inverses : ``K_b^-1`` of each block when it is to be used as given (see :meth:`staged`);
        else None and ``K_b^-1 c`` is ``(adj c) r``.
    factors : per block, ``(L, r)`` of its ``L D L^T`` factorization, or None (adjugate).
    """

    basis: ca.DM
    blocks: tuple[tuple[int, ...], ...]
    block_matrices: tuple[ca.SX, ...]
    adjugates: tuple[ca.SX, ...]
    determinants: tuple[ca.SX, ...]
    reciprocals: tuple[ca.SX, ...]
    shared: bool = False
    inverses: tuple[ca.SX, ...] | None = None
    factors: tuple | None = None

    @staticmethod
    def from_blocks(basis: ca.DM, blocks: tuple[tuple[int, ...], ...], adapted: ca.SX,
                    shared: bool = False, ldl_from: int | None = None) -> "BlockSolve":
        """The solve for a given block-diagonal ``K = V^T M V`` (``adapted``, e.g. in symbols
        standing for its entries); ``ldl_from``: the block size from which ``L D L^T`` is
        used (None: never)."""
        mats, adjs, dets = [], [], []
        for block in blocks:
            Kb = adapted[list(block), list(block)]
            adj, det = _adjugate_and_det(Kb)
            mats.append(Kb)
            adjs.append(adj)
            dets.append(det)
        shared = shared and len(dets) > 1
        factors = None
        if ldl_from is not None:
            factors = tuple(_ldl_factors(Kb) if Kb.shape[0] >= ldl_from else None
                            for Kb in mats)
        return BlockSolve(basis, tuple(blocks), tuple(mats), tuple(adjs), tuple(dets),
                          tuple(_reciprocals(dets, shared, lambda name, x: x)), shared,
                          factors=factors)

    @staticmethod
    def build(matrix: ca.SX, structure: MatrixStructure, symbols: Sequence[ca.SX],
              shared: bool = False) -> "BlockSolve":
        """The solve of ``matrix`` (proven symmetric) with ``structure`` from :func:`analyze`;
        the blocks of ``K`` simplified in ``symbols``."""
        if not structure.symmetric:
            raise ValueError("matrix: BlockSolve needs a matrix proven symmetric")
        V = ca.DM(structure.basis.astype(float))
        K = ca.mtimes(ca.mtimes(V.T, matrix), V)
        adapted = ca.SX(K.shape[0], K.shape[1])
        for block in structure.blocks:
            Kb = simplify(K[list(block), list(block)], symbols)
            adapted[list(block), list(block)] = ca.triu(Kb) + ca.triu(Kb, False).T  # symmetric
        return BlockSolve.from_blocks(V, structure.blocks, adapted, shared)

    def staged(self, define, inverses: bool = True) -> "BlockSolve":
        """The same solve with its adjugates, determinants, reciprocals (and, with
        ``inverses``, the block inverses) — or its ``L D L^T`` factors — replaced by
        ``define(name, value)``, e.g. fresh symbols standing for them, so that later
        expressions use them unexpanded."""
        ldl = self.factors or (None,) * len(self.blocks)
        adjs, dets, factors = [], [], []
        for k, (Kb, adj, det, f) in enumerate(zip(self.block_matrices, self.adjugates,
                                                  self.determinants, ldl)):
            if f is not None:   # the factors are staged; adjugate and det stay unused
                factors.append(_ldl_factors(
                    Kb, lambda name, x, k=k: define(f"{name}_b{k}", x)))
                adjs.append(adj)
                dets.append(det)
                continue
            factors.append(None)
            adj = define(f"adj{k}", adj)
            adjs.append(adj)
            # det by the first row of K against the adjugate: K adj = det I
            dets.append(define(f"det{k}", ca.mtimes(Kb[0, :], adj[:, 0])))
        recips = _reciprocals(dets, self.shared, define)
        invs = (tuple(None if f is not None else define(f"inv{k}", adj * r)
                      for k, (adj, r, f) in enumerate(zip(adjs, recips, factors)))
                if inverses else None)
        return BlockSolve(self.basis, self.blocks, self.block_matrices, tuple(adjs),
                          tuple(dets), tuple(recips), self.shared, invs,
                          tuple(factors) if self.factors else None)

    def to_adapted(self, b: ca.SX) -> ca.SX:
        """``V^T b``: right-hand sides in the adapted basis (columns of ``b``)."""
        return ca.mtimes(self.basis.T, b)

    def solve_adapted(self, c: ca.SX) -> ca.SX:
        """``K^-1 c``: the solve in the adapted basis (columns of ``c``)."""
        out = ca.SX(c.shape[0], c.shape[1])
        ldl = self.factors or (None,) * len(self.blocks)
        for k, (block, adj, r, f) in enumerate(zip(self.blocks, self.adjugates,
                                                  self.reciprocals, ldl)):
            rows = list(block)
            if f is not None:
                out[rows, :] = _ldl_solve(f[0], f[1], c[rows, :])
            elif self.inverses is not None:
                out[rows, :] = ca.mtimes(self.inverses[k], c[rows, :])
            else:
                out[rows, :] = ca.mtimes(adj, c[rows, :]) * r
        return out

    def from_adapted(self, y: ca.SX) -> ca.SX:
        """``V y``."""
        return ca.mtimes(self.basis, y)

    def solve(self, b: ca.SX) -> ca.SX:
        """``M^-1 b`` (columns of ``b``)."""
        return self.from_adapted(self.solve_adapted(self.to_adapted(b)))

    def adapted_matrix(self) -> ca.SX:
        """``K = V^T M V`` assembled from its blocks."""
        n = self.basis.shape[0]
        K = ca.SX(n, n)
        for block, Kb in zip(self.blocks, self.block_matrices):
            K[list(block), list(block)] = Kb
        return K


def _reciprocals(dets, shared: bool, define) -> list:
    """``1 / det`` of each block: one division each, or with ``shared`` one for all,
    ``r = 1 / prod(det)`` and ``1 / det_k = r prod_(j != k) det_j`` (CasADi rewrites
    ``(1 / (a b)) b`` into ``1 / a`` on construction: with exactly two blocks the emitted
    code keeps two divisions)."""
    if not shared:
        return [define(f"r{k}", 1 / det) for k, det in enumerate(dets)]
    r = define("r", 1 / _product(dets))
    return [define(f"r{k}", r * _product(dets[:k] + dets[k + 1:])) for k in range(len(dets))]


def _product(items):
    out = items[0]
    for x in items[1:]:
        out = out * x
    return out


def factor_through(J: ca.SX, T: ca.DM, symbols, options: StructureOptions = StructureOptions()):
    """``L`` with ``J = L T`` for a constant ``T`` of full row rank, or None when the rows of
    ``J`` are not proven to lie in the row space of ``T``.

    ``L = J T^+`` is computed in the exact rational form, and ``J - L T = 0`` is proven there;
    the returned SX has ``L``'s coefficients rounded once to double.
    """
    m, n = J.shape
    k = T.shape[0]
    t = [[Fraction(float(T[a, j])) for j in range(n)] for a in range(k)]
    gram = [[sum(t[a][j] * t[b][j] for j in range(n)) for b in range(k)] for a in range(k)]
    inv = _rational_inverse(gram)
    if inv is None:
        raise ValueError("T: must have full row rank")
    pinv = [[sum(t[a][j] * inv[a][b] for a in range(k)) for b in range(k)] for j in range(n)]
    algebra = Algebra(options.simplify)
    (values,) = algebra.convert([ca.vec(J)], symbols)
    entry = lambda i, j: values[j * m + i]
    L = [[{} for _ in range(k)] for _ in range(m)]
    for i in range(m):
        for b in range(k):
            for j in range(n):
                if pinv[j][b]:
                    L[i][b] = add_scaled(L[i][b], entry(i, j), pinv[j][b])
        for j in range(n):
            residual = dict(entry(i, j))
            for b in range(k):
                if t[b][j]:
                    residual = add_scaled(residual, L[i][b], -t[b][j])
            if not algebra.is_zero(residual):
                return None
    flat = [L[i][b] for b in range(k) for i in range(m)]  # column-major
    (out,) = rebuild(algebra, [flat], [(m, k)])
    return out


def _rational_inverse(a: list[list[Fraction]]) -> list[list[Fraction]] | None:
    """Exact inverse by Gauss-Jordan elimination, None if singular."""
    n = len(a)
    aug = [list(row) + [Fraction(int(i == j)) for j in range(n)] for i, row in enumerate(a)]
    for col in range(n):
        pivot = next((r for r in range(col, n) if aug[r][col]), None)
        if pivot is None:
            return None
        aug[col], aug[pivot] = aug[pivot], aug[col]
        p = aug[col][col]
        aug[col] = [x / p for x in aug[col]]
        for r in range(n):
            if r != col and aug[r][col]:
                f = aug[r][col]
                aug[r] = [x - f * y for x, y in zip(aug[r], aug[col])]
    return [row[n:] for row in aug]
