"""The kernels of :data:`exports.KERNEL_NAMES` for any model with the interface of ``MKModel``,
from the mathematics of the plain derivation and the general passes of ``codegen`` — a
prototype beside ``structured.py``; no expression of a particular model is typed in here.

The derivation is that of ``decoupling.py`` (``y = (x, y)``, ``T = [P; Q]`` of its rows,
``u = G (q, v2)`` with ``G = (T M^-1 B)^-1``), computed in stages whose values are simplified
(``codegen.simplify``) in terms of the symbols of the stages before, and substituted at the end:

1. ``M``'s structure is found from its expressions (``codegen.structure.analyze``): in the
   adapted basis ``V``, ``K = V^T M V`` is block diagonal and ``M^-1 b = V K^-1 V^T b``.
2. ``N`` is used as ``n~ = V^T N``, collected and factored (N's basis found by the emitter);
   ``B~ = V^T B`` and ``T~ = T V``.
3. In the symbols of ``K`` and ``n~``: ``y_N = K^-1 n~`` (``X = M^-1 N = V y_N``), ``W = K^-1
   B~``, ``G = (T~ W)^-1``, ``Omega~ = W G`` (``eta' = V (Omega~ (q, v2) - y_N)``), ``Z = T~ y_N =
   T M^-1 N`` and the rows ``R = T~ K^-1``; the passes cancel what the construction makes
   cancel (``T Omega = I`` holds exactly in the rational form).
4. Each output derivative ``F`` that depends on ``eta`` through ``T eta`` only (``dF/deta =
   L T``, proven by ``structure.factor_through``) takes ``eta'`` as ``T eta' = (q, v2) - Z``:
   exact, because ``T Omega = I``. ``y''' `` then needs ``Z' = R (n~' - K' y_N)`` (the
   derivative of a solve), with ``n~' `` and ``K'`` by ``jtimes`` of the simplified ``n~`` and
   ``K``.

Nothing else is special-cased: a model without ``M``'s symmetry gets one 3x3 block, a model
whose outputs do not factor through ``T`` gets ``dF/deta eta'`` in full.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from codegen.emit import Kernel
from codegen.simplify import Algebra, Simplifier, SimplifyOptions, operations
from codegen.structure import BlockSolve, StructureOptions, analyze, factor_through
from mkrobot.control import laws as control
from mkrobot.derivation.decoupling import P_ROW, Q_ROW
from mkrobot.emission.exports import KERNEL_NAMES, _functions, _symbols
from mkrobot.model import MKModel


@dataclass(frozen=True)
class GeneralOptions:
    """Options of the general emission path.

    Attributes
    ----------
    shared_division : one division for all blocks of ``M`` (else one per block).
    simplify : limits of the canonical form used by every stage.
    structure : how ``M``'s entries are compared.
    passes : apply ``codegen.simplify`` to the stages (else each stage is only cse'd).
    adapted_basis : use M's symmetry-adapted basis and blocks (else one block, ``V = I``).
    through_t : use ``dF/deta = L T`` where it is proven (else ``dF/deta eta'`` in full).
    """

    shared_division: bool = False
    passes: bool = True
    adapted_basis: bool = True
    through_t: bool = True
    simplify: SimplifyOptions = field(default_factory=SimplifyOptions)
    structure: StructureOptions = field(default_factory=StructureOptions)


class _Stages:
    """Intermediate values as fresh symbols, each simplified in the symbols it uses (one
    algebra per value: the canonical forms stay small)."""

    def __init__(self, options: SimplifyOptions, passes: bool = True):
        self.options = options
        self.passes = passes
        self._symbols: list[ca.SX] = []
        self._values: list[ca.SX] = []

    def define(self, name: str, value, inline: bool = False) -> ca.SX:
        """A matrix shaped like ``value``: its constant entries, and with ``inline`` its single
        terms (``c x / y``: kept visible, so that later stages can cancel them), as they are;
        the others as new symbols standing for the simplified entries (equal entries share
        one symbol)."""
        value = self.tidy(value)
        out = ca.SX(value.shape[0], value.shape[1])
        seen: dict[int, ca.SX] = {}
        for j in range(value.shape[1]):
            for i in range(value.shape[0]):
                entry = value[i, j]
                if entry.is_constant() or entry.is_symbolic() or (inline and _single_term(entry)):
                    out[i, j] = entry
                elif entry.element_hash() in seen:
                    out[i, j] = seen[entry.element_hash()]
                else:
                    sym = ca.SX.sym(f"{name}_{i}_{j}")
                    self._symbols.append(sym)
                    self._values.append(entry)
                    seen[entry.element_hash()] = out[i, j] = sym
        return out

    def tidy(self, value) -> ca.SX:
        """``value`` simplified in its own free symbols (stage symbols included)."""
        value = ca.densify(ca.SX(value))
        free = ca.symvar(value)
        if not free:
            return value
        return Simplifier(self.options)(value, free) if self.passes else ca.cse(value)

    def cheaper(self, *values) -> ca.SX:
        """The value, of several equal ones, with the fewest operations once simplified."""
        tidied = [self.tidy(v) for v in values]
        cost = [operations([t], ca.symvar(t)) if ca.symvar(t) else 0 for t in tidied]
        return tidied[cost.index(min(cost))]

    def expand(self, exprs: list[ca.SX]) -> list[ca.SX]:
        """``exprs`` with every stage symbol replaced by its value (latest stage first)."""
        exprs = list(exprs)
        for sym, val in zip(reversed(self._symbols), reversed(self._values)):
            exprs = ca.substitute(exprs, [sym], [val])
        return exprs


def _single_term(entry: ca.SX) -> bool:
    """Whether ``entry`` is one term ``c prod(x_i^k_i)`` of its free symbols."""
    algebra = Algebra()
    ((value,),) = algebra.convert([entry], ca.symvar(entry))
    return len(value) == 1 and all(algebra.atoms[a][0] == "input" for m in value for a, _ in m)


@dataclass(frozen=True)
class GeneralTerms:
    """Expressions in the base symbols: y', y'', g, D (2x2), det D and the input map G (in
    ``s``, ``q``), and ``sdot`` (in ``s``, ``u``)."""

    output_velocity: ca.SX
    output_acceleration: ca.SX
    drift: ca.SX
    decoupling_matrix: ca.SX
    det: ca.SX
    input_map: ca.SX
    state_rate: ca.SX


def _along_eta(stages, F, s, T, lead, Z, eta_rate, options):
    """``(dF/deta eta', proven)``: ``L (lead - Z)`` when ``dF/deta = L T`` is proven (exact,
    because ``T Omega = I``), else ``dF/deta eta'`` in full."""
    J = ca.jacobian(F, s[5:8])
    if not J.nnz():
        return ca.SX.zeros(F.shape), True
    L = factor_through(J, T, ca.symvar(J), options.structure) if options.through_t else None
    if L is None:
        return ca.mtimes(J, eta_rate), False
    return ca.mtimes(stages.tidy(L), lead - Z), True


def _third_derivative(stages, F2, s, q, v, T, lead, Z, R, K_alpha, n_alpha, y_N, eta_rate,
                      kin, options):
    """The third derivative of the outputs from ``y'' = F2(s, q, Z)``.

    ``Z' = T M^-1 (N' - M' X) = gamma eta' + (rows of R) (dn~/dalpha - K' y_N) alpha'`` with
    ``gamma = d(R n~)/deta``: one gradient for both parts of ``eta' = eta'_0 + eta'_v v2``.
    """
    alpha, eta, position = s[4], s[5:8], s[0:5]
    dF2_dZ = ca.jacobian(F2, Z)
    needed = [k for k in range(Z.numel()) if dF2_dZ[:, k].nnz() and not Z[k].is_constant()]
    rows = R[needed, :]
    projected = ca.mtimes(rows, n_alpha)
    gamma = stages.define("gam", ca.jacobian(projected, eta))
    K_prime = ca.jacobian(ca.vec(K_alpha), alpha).reshape(K_alpha.shape)
    slope = stages.define("slope", ca.jacobian(projected, alpha)
                          - ca.mtimes(rows, ca.mtimes(K_prime, y_N)))
    eta_rate0 = stages.define("etad", ca.substitute(eta_rate, v, ca.DM.zeros(2)))
    eta_rate_v = stages.define("etav", ca.jacobian(eta_rate, v[1]))
    Z_rate0 = ca.mtimes(gamma, eta_rate0) + slope * kin[4]
    Z_rate_v = ca.mtimes(gamma, eta_rate_v)
    along, _ = _along_eta(stages, F2, s, T, lead, Z, eta_rate, options)
    return (ca.mtimes(ca.jacobian(F2, position), kin) + along + ca.jacobian(F2, q) * v[0]
            + ca.mtimes(dF2_dZ[:, needed], Z_rate0 + Z_rate_v * v[1]))


def general_terms(model: MKModel, s: ca.SX, q: ca.SX, u: ca.SX,
                  options: GeneralOptions = GeneralOptions()) -> GeneralTerms:
    """The decoupling terms and the dynamics of ``model`` at symbols ``s`` (8), ``q``, ``u`` (2)."""
    stages = _Stages(options.simplify, options.passes)
    alpha, eta = s[4], s[5:8]   # the state layout of MKModel, as in decoupling.py
    v = ca.SX.sym("v", 2)
    T = ca.vertcat(ca.DM(P_ROW).T, ca.DM(Q_ROW).T / model.half_track)

    # 1-2: the structure of M, the adapted basis; N, B and T in it
    M = model.inertia(alpha)
    structure = analyze(M, [alpha], options.structure)
    if not options.adapted_basis:
        n = M.shape[0]
        structure = dataclasses.replace(structure, basis=np.eye(n, dtype=np.int64),
                                        blocks=(tuple(range(n)),))
    V = ca.DM(structure.basis.astype(float))
    K_alpha = BlockSolve.build(M, structure, [alpha]).adapted_matrix()
    K = stages.define("K", K_alpha)
    solver = BlockSolve.from_blocks(V, structure.blocks, K, options.shared_division)
    solver = solver.staged(stages.define)
    n_alpha = stages.tidy(ca.mtimes(V.T, model.coriolis(alpha, eta)))
    n_t = stages.define("n", n_alpha)
    B_t = stages.define("B", ca.mtimes(V.T, ca.SX(model.input_matrix())))
    T_t = ca.mtimes(T, V)

    # 3: the solve and the input map, in the symbols of K^-1 and n~
    y_N = stages.define("yN", solver.solve_adapted(n_t))
    W = solver.solve_adapted(B_t)
    G_value = _inverse2(ca.mtimes(T_t, W))
    G = stages.define("G", G_value)
    # from G's value (T Omega = I cancels as far as the rational form sees) or from G's
    # symbols (fewer operations when little cancels): the cheaper
    Omega = stages.define("Om", stages.cheaper(ca.mtimes(W, G_value), ca.mtimes(W, G)))
    Z = stages.define("Z", ca.mtimes(T_t, y_N), inline=False)  # a variable of y
    R = stages.define("R", solver.solve_adapted(T_t.T).T)

    lead = ca.vertcat(q, v[1])
    eta_rate = ca.mtimes(V, ca.mtimes(Omega, lead) - y_N)   # v stays visible: not a stage
    kin = model.kinematics(s)
    position = s[0:5]

    # 4: the outputs' derivatives along (sdot, q' = v1)
    F1 = kin[0:2]
    along, proven = _along_eta(stages, F1, s, T, lead, Z, eta_rate, options)
    F2 = stages.tidy(ca.mtimes(ca.jacobian(F1, position), kin) + along)
    if ca.depends_on(F2, v):   # its coefficient is zero: the construction of G
        F2 = ca.substitute(F2, v, ca.DM.zeros(2))
    if proven:
        F3 = _third_derivative(stages, F2, s, q, v, T, lead, Z, R, K_alpha, n_alpha, y_N,
                               eta_rate, kin, options)
    else:  # y'' holds eta' (Omega, y_N): differentiate it in full, as the plain derivation
        (F2,) = stages.expand([F2])
        (state_rate,) = stages.expand([ca.vertcat(kin, eta_rate)])
        F3 = ca.jtimes(F2, s, state_rate) + ca.jacobian(F2, q) * v[0]
    D = stages.tidy(ca.jacobian(F3, v))
    g = stages.tidy(ca.substitute(F3, v, ca.DM.zeros(2)))
    det = stages.tidy(D[0, 0] * D[1, 1] - D[0, 1] * D[1, 0])

    rate = ca.vertcat(kin, ca.mtimes(V, solver.solve_adapted(ca.mtimes(B_t, u) - n_t)))
    return GeneralTerms(*stages.expand([F1, F2, g, D, det, G, rate]))


def _inverse2(C):
    det = C[0, 0] * C[1, 1] - C[0, 1] * C[1, 0]
    return ca.vertcat(ca.horzcat(C[1, 1], -C[0, 1]), ca.horzcat(-C[1, 0], C[0, 0])) / det


def general_kernels(model: MKModel, options: GeneralOptions = GeneralOptions()) -> list[Kernel]:
    """The four kernels of ``model`` from the general path, in ``KERNEL_NAMES`` order, with
    the signatures of ``exports.exported_kernels``."""
    s, q, ref, gains, eps, u = _symbols()
    t = general_terms(model, s, q, u, options)
    input_map = t.input_map
    fns = _functions(
        s, q, ref, gains, eps, u,
        (t.output_velocity, t.output_acceleration, t.drift, t.decoupling_matrix,
         lambda v2: ca.mtimes(input_map, ca.vertcat(q, v2))),
        (lambda D, g, w: control.original_law(D, g, w, det=t.det), control.robust_law),
        t.state_rate, simplify=True)
    return [Kernel(name, fns[name]) for name in KERNEL_NAMES]
