"""The decoupling terms, the input map and the dynamics of any model of the ``RobotModel``
interface, written for emission: the mathematics of ``decoupling.py`` computed through the
general passes of ``codegen``. No expression of a particular model is typed in here.

The derivation is that of ``decoupling.py`` (``y = (x, y)``, ``T = [P; Q]`` of its rows,
``u = G (q, v2)`` with ``G = (T M^-1 B)^-1``), computed in stages whose values are simplified
(``codegen.passes.simplify``) in terms of the symbols of the stages before, and substituted at the end:

1. ``M``'s structure is found from its expressions (``codegen.passes.structure.analyze``): in the
   adapted basis ``V``, ``K = V^T M V`` is block diagonal and ``M^-1 b = V K^-1 V^T b``.
2. ``N`` is used as ``n~ = V^T N``, collected and factored (N's basis found by the emitter);
   ``B~ = V^T B`` and ``T~ = T V``.
3. The input map through the normal of the torques' reach. ``M^-1 B`` spans the plane normal
   to ``n = M w_B`` (``w_B = b1 x b2``), so ``Omega = M^-1 B G``, the right inverse of ``T``
   with that range, is ``[T2 x n, n x T1] / den`` with

       den = n . (T1 x T2) = w_B^T M w_T,     w_T = T1 x T2,

   linear in ``M`` over linear in ``M`` (in the adapted basis the same with ``K``, ``B~``,
   ``T~`` and ``det(V)^2 den``); the torque is ``u = B~^+ K Omega~ (q, v2)``. ``den`` is the
   inertia that couples the velocity direction the outputs do not see (``w_T``) with the force
   direction the torques cannot produce (``w_B``): the input map is singular where it vanishes.
   A column of ``Omega`` whose numerator is proportional to ``den`` (proven in exact rationals
   in the symbols of ``K``) is constant: that column of ``G`` never divides by ``den``; the
   other columns do, and ``q`` enters them as ``q / den``, written as exactly 0 for ``q = 0``.
   ``T Omega = I`` holds in the construction itself.
4. ``y_N = K^-1 n~`` (``eta' = V (Omega~ (q, v2) - y_N)``), ``Z = T~ y_N = T M^-1 N`` and the
   rows ``R = T~ K^-1``. Each output derivative ``F`` that depends on ``eta`` through ``T eta``
   only (``dF/deta = L T``, proven by ``structure.factor_through``) takes ``eta'`` as ``T eta' =
   (q, v2) - Z``: exact, because ``T Omega = I``. ``y'''`` then needs ``Z' = R (n~' - K' y_N)``
   (the derivative of a solve), with ``n~'`` and ``K'`` by ``jtimes`` of the simplified ``n~``
   and ``K``.

Nothing else is special-cased: a model without ``M``'s symmetry gets one 3x3 block (in the
pair basis ``e_i + e_j, e_i - e_j`` of ``structure.analyze`` where that proves entries of
``K`` constant: a constant pivot, no division by it) and both
columns of ``G`` divided by ``den``; a model whose outputs do not factor through ``T`` gets
``dF/deta eta'`` in full.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from fractions import Fraction
from functools import lru_cache

import casadi as ca
import numpy as np

from codegen.emit import count_operations
from codegen.passes.canonical import add_scaled
from codegen.passes.simplify import Simplifier, SimplifyOptions
from codegen.passes.structure import BlockSolve, StructureOptions, analyze, factor_through
from mkrobot.model import STATE_SIZE, RobotModel
from mkrobot.outputs.tracked import AXLE, P_ROW, Q_ROW, Output


@dataclass(frozen=True)
class GeneralOptions:
    """Options of the general emission path.

    Attributes
    ----------
    shared_division : one division for all blocks of ``M`` (else one per block).
    simplify : limits of the canonical form used by every stage.
    structure : how ``M``'s entries are compared.
    passes : apply ``codegen.passes.simplify`` to the stages (else each stage is only cse'd).
    adapted_basis : use M's symmetry-adapted basis and blocks (else one block, ``V = I``).
    through_t : use ``dF/deta = L T`` where it is proven (else ``dF/deta eta'`` in full).
    ldl_from : blocks of ``K`` of at least this size are solved by ``L D L^T`` (one division
        per pivot, no inverse formed), smaller ones by their adjugate; None: always adjugate.
    collect_linear : values linear in the entries of ``K`` (the rows ``P K^-1``'s numerators,
        ``Omega``'s numerators, ``B~^+ K``) collected in the swing angle itself where that
        costs no more, so that their constants cancel exactly.
    """

    shared_division: bool = False
    passes: bool = True
    adapted_basis: bool = True
    through_t: bool = True
    ldl_from: int | None = 3
    collect_linear: bool = True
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
                    seen[entry.element_hash()] = out[i, j] = self.keep(f"{name}_{i}_{j}", entry)
        return out

    def keep(self, name: str, value: ca.SX) -> ca.SX:
        """A new scalar symbol standing for ``value`` as it is (not simplified again)."""
        sym = ca.SX.sym(name)
        self._symbols.append(sym)
        self._values.append(value)
        return sym

    def tidy(self, value) -> ca.SX:
        """``value`` simplified in its own free symbols (stage symbols included)."""
        value = ca.densify(ca.SX(value))
        free = ca.symvar(value)
        if not free:
            return value
        return Simplifier(self.options)(value, free) if self.passes else ca.cse(value)

    def cheaper(self, *values) -> ca.SX:
        """The value, of several equal ones, with the fewest arithmetic operations once
        simplified (sin and cos not counted: they are shared); the first of equal cost."""
        tidied = [self.tidy(v) for v in values]
        cost = [_arithmetic(x) for x in tidied]
        return tidied[cost.index(min(cost))]

    def expand(self, exprs: list[ca.SX], stages: tuple[str, ...] | None = None) -> list[ca.SX]:
        """``exprs`` with every stage symbol (or those of the named ``stages``) replaced by
        its value (latest stage first)."""
        exprs = list(exprs)
        for sym, val in zip(reversed(self._symbols), reversed(self._values)):
            if stages is None or sym.name().split("_")[0] in stages:
                exprs = ca.substitute(exprs, [sym], [val])
        return exprs

    def collected(self, value, stages: tuple[str, ...]) -> ca.SX:
        """``value`` with the named stages substituted and collected in their own inputs
        (exact cancellation of their constants) when that is not more expensive, else as it
        is."""
        (inlined,) = self.expand([ca.densify(ca.SX(value))], stages)
        return self.cheaper(inlined, value)


def _arithmetic(value: ca.SX) -> int:
    """Additions, multiplications and divisions of ``value`` as emitted."""
    free = ca.symvar(value)
    if not free:
        return 0
    counts = count_operations(ca.Function("count", free, [ca.densify(value)]))
    return counts["add"] + counts["mul"] + counts["div"]


def _single_term(entry: ca.SX) -> bool:
    """Whether ``entry`` is one term ``c prod(x_i^k_i)`` of its free symbols."""
    from codegen.passes.simplify import Algebra

    algebra = Algebra()
    ((value,),) = algebra.convert([entry], ca.symvar(entry))
    return len(value) == 1 and all(algebra.atoms[a][0] == "input" for m in value for a, _ in m)


# --------------------------------------------------------------------------- the input map
# Exact linear algebra on linear forms in the entries of K: {key: Fraction}, key None for
# the constant term, else the element hash of a symbol standing for an entry of K.

def _constant_matrix(value, name: str) -> list[list[Fraction]]:
    """A constant matrix as exact rationals (each double as it is)."""
    sx = ca.SX(value)
    if ca.symvar(sx):
        raise ValueError(f"{name}: must be constant, depends on {ca.symvar(sx)}")
    array = np.array(ca.evalf(sx), dtype=float)
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name}: must be finite")
    return [[Fraction(float(x)) for x in row] for row in array]


def _lin_combination(terms) -> dict:
    """``sum c_k form_k`` of ``(c_k, form_k)`` pairs."""
    out: dict = {}
    for c, form in terms:
        if c:
            out = add_scaled(out, form, c)
    return out


def _cross_const(a, b) -> list[Fraction]:
    """``a x b`` of two constant 3-vectors (exact)."""
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _cross_forms(a, b) -> list[dict]:
    """``a x b`` of a constant 3-vector and a 3-vector of linear forms (either order)."""
    def mul(x, y):
        return _lin_combination([(x, y)]) if isinstance(y, dict) else _lin_combination([(y, x)])
    return [add_scaled(mul(a[1], b[2]), mul(a[2], b[1]), Fraction(-1)),
            add_scaled(mul(a[2], b[0]), mul(a[0], b[2]), Fraction(-1)),
            add_scaled(mul(a[0], b[1]), mul(a[1], b[0]), Fraction(-1))]


def _proportional(form: dict, base: dict) -> Fraction | None:
    """``c`` with ``form = c base`` exactly, else None."""
    if not form:
        return Fraction(0)
    key = next(iter(base))
    c = form.get(key, Fraction(0)) / base[key]
    return c if add_scaled(form, base, -c) == {} else None


@dataclass(frozen=True)
class _InputMapForms:
    """The input map in the adapted basis, exactly: ``Omega~ = [L0, L1] / den~`` with
    ``den~ = det(V)^2 den``; ``constant[j]`` is ``L_j / den~`` when that is a constant vector
    (the column never divides by ``den``), else None; ``ratios[j][i]`` is the constant
    ``L_ij / den~`` of an entry proportional to ``den~``, else None; ``pseudo_inverse`` is
    ``B~^+``."""

    numerators: tuple[list[dict], list[dict]]
    denominator: dict
    constant: tuple[list[Fraction] | None, list[Fraction] | None]
    basis_scale: Fraction
    pseudo_inverse: list[list[Fraction]]
    ratios: tuple[list[Fraction | None], list[Fraction | None]] = ((), ())


def _input_map_forms(K: ca.SX, V: np.ndarray, B, T) -> tuple[_InputMapForms, dict]:
    """The exact forms of the input map in the entries of ``K`` (constants or symbols), and
    the symbols by key."""
    n = K.shape[0]
    if n != 3 or len(B[0]) != 2 or len(T) != 2:
        raise ValueError("input map: needs 3 velocity coordinates and 2 inputs")
    symbols, entries = {}, []
    K = ca.densify(K)
    for i in range(n):
        row = []
        for j in range(n):
            e = K[i, j]
            if e.is_constant():
                row.append({None: Fraction(float(e))} if float(e) else {})
            elif e.is_symbolic():
                symbols[e.element_hash()] = e
                row.append({e.element_hash(): Fraction(1)})
            else:
                raise ValueError("K: entries must be constants or stage symbols")
        entries.append(row)
    Vf = [[Fraction(int(x)) for x in r] for r in V]
    Bt = [[sum(Vf[k][i] * B[k][c] for k in range(n)) for c in range(2)] for i in range(n)]
    Tt = [[sum(T[r][k] * Vf[k][j] for k in range(n)) for j in range(n)] for r in range(2)]
    w_b = _cross_const([row[0] for row in Bt], [row[1] for row in Bt])
    normal = [_lin_combination((w_b[j], entries[i][j]) for j in range(n)) for i in range(n)]
    t1, t2 = Tt
    w_t = _cross_const(t1, t2)
    den = _lin_combination((w_t[i], normal[i]) for i in range(n))
    l0, l1 = _cross_forms(t2, normal), _cross_forms(normal, t1)
    constant, entry_ratios = [], []
    for column in (l0, l1):
        ratios = [_proportional(f, den) if den else None for f in column]
        entry_ratios.append(ratios)
        constant.append(ratios if all(r is not None for r in ratios) else None)
    det_v = Fraction(int(round(np.linalg.det(V.astype(float)))))
    gram = [[sum(Bt[k][a] * Bt[k][b] for k in range(n)) for b in range(2)] for a in range(2)]
    g_det = gram[0][0] * gram[1][1] - gram[0][1] * gram[1][0]
    if not g_det:
        raise ValueError("input_matrix: must have full column rank")
    g_inv = [[gram[1][1] / g_det, -gram[0][1] / g_det], [-gram[1][0] / g_det, gram[0][0] / g_det]]
    pinv = [[sum(g_inv[a][b] * Bt[k][b] for b in range(2)) for k in range(n)] for a in range(2)]
    return _InputMapForms((l0, l1), den, tuple(constant), det_v * det_v, pinv,
                          tuple(entry_ratios)), symbols


def _form_sx(form: dict, symbols: dict, scale: Fraction = Fraction(1)) -> ca.SX:
    """A linear form as SX, each coefficient rounded once from its exact value."""
    out = ca.SX(0)
    for key in sorted(form, key=lambda k: (k is not None, k or 0)):
        c = float(form[key] / scale)
        out = out + (c if key is None else c * symbols[key])
    return out


# --------------------------------------------------------------------------- the terms


@dataclass(frozen=True)
class GeneralTerms:
    """The building blocks of the kernels, expressions in the symbols ``s`` (8), ``q`` and
    ``u`` (2) of :attr:`symbols`.

    Attributes
    ----------
    output_velocity, output_acceleration : y' [m/s] and y'' [m/s^2] (in ``s``, ``q``).
    drift, decoupling_matrix : g (2) [m/s^3] and D (2x2) of ``y''' = g + D v`` (in ``s``, ``q``).
    det : ``det D`` as simplified (in ``s``).
    torque_q : ``G[:, 0] q`` [N m], the torque's part from ``q`` (exactly 0 for ``q = 0``).
    torque_gain_v2 : ``G[:, 1]`` [N m per rad/s^2]: ``u = torque_q + torque_gain_v2 v2``.
    state_rate : ``sdot = f(s, u)`` (in ``s``, ``u``).
    xi_rate : the output's own states' rate ``xi'`` (in ``s``, ``xi``; empty for the axle).
    input_map_den : ``den = w_B^T M w_T`` [kg m^3] (in ``s[4]``): the columns of ``G`` marked
        in :attr:`singular` divide by it.
    singular : whether the ``q`` and the ``v2`` column of ``G`` divide by ``den``.
    symbols : ``(s, q, u)``; ``xi``: the output's own states (0 x 1 for the axle), which
        ``output_velocity``, ``output_acceleration``, ``drift`` and ``decoupling_matrix``
        also take.
    """

    output_velocity: ca.SX
    output_acceleration: ca.SX
    drift: ca.SX
    decoupling_matrix: ca.SX
    det: ca.SX
    torque_q: ca.SX
    torque_gain_v2: ca.SX
    state_rate: ca.SX
    input_map_den: ca.SX
    singular: tuple[bool, bool]
    symbols: tuple[ca.SX, ca.SX, ca.SX]
    torque_force: ca.SX = None
    omega_q: ca.SX = None
    omega_gain_v2: ca.SX = None
    xi: ca.SX = None
    xi_rate: ca.SX = None

    def torque(self, v2) -> ca.SX:
        """``u = G (q, v2)`` [N m]."""
        return self.torque_q + self.torque_gain_v2 * v2

    def torque_through_inertia(self, v2) -> ca.SX:
        """The same ``u`` as ``B~^+ K (Omega~ (q, v2))``: cheaper where ``Omega~ (q, v2)``
        is computed anyway."""
        return ca.mtimes(self.torque_force, self.omega_q + self.omega_gain_v2 * v2)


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
                      eta_rate_v, v_scale, kin, options, position):
    """The third derivative of the outputs from ``y'' = F2(s, q, Z)``.

    ``Z' = T M^-1 (N' - M' X) = gamma eta' + (rows of R) (dn~/dalpha - K' y_N) alpha'`` with
    ``gamma = d(R n~)/deta``: one gradient for both parts of ``eta' = eta'_0 + eta'_v v2``,
    with ``eta'_v = v_scale eta_rate_v`` (``v_scale`` applied after the product with gamma).
    ``d(R n~)/dalpha`` is the derivative of ``n~`` as simplified (its factors shared).
    ``position`` holds the coordinates whose rate is ``kin`` (s[0:5], then the output's own
    states).
    """
    alpha, eta = s[4], s[5:8]
    dF2_dZ = ca.jacobian(F2, Z)
    needed = [k for k in range(Z.numel()) if dF2_dZ[:, k].nnz() and not Z[k].is_constant()]
    rows = R[needed, :]
    projected = ca.mtimes(rows, n_alpha)
    gamma = stages.define("gam", ca.jacobian(projected, eta))
    K_prime = ca.jacobian(ca.vec(K_alpha), alpha).reshape(K_alpha.shape)
    # d(R n~)/dalpha by differentiating n~ as factored (not simplified again: it shares n~'s
    # own factors), R K' y_N simplified on its own
    solve_rate = stages.define("slopeb", ca.mtimes(rows, ca.mtimes(K_prime, y_N)))
    slope = ca.jacobian(projected, alpha) - solve_rate
    slope = ca.vertcat(*(stages.keep(f"slope_{i}_0", slope[i]) for i in range(slope.numel())))
    eta_rate0 = stages.define("etad", ca.substitute(eta_rate, v, ca.DM.zeros(2)))
    eta_rate_v = stages.define("etav", eta_rate_v)
    Z_rate0 = ca.mtimes(gamma, eta_rate0) + slope * kin[4]
    Z_rate_v = ca.mtimes(gamma, eta_rate_v) * v_scale
    along, _ = _along_eta(stages, F2, s, T, lead, Z, eta_rate, options)
    return (ca.mtimes(ca.jacobian(F2, position), kin) + along + ca.jacobian(F2, q) * v[0]
            + ca.mtimes(dF2_dZ[:, needed], Z_rate0 + Z_rate_v * v[1]))


def _derive(model: RobotModel, options: GeneralOptions, output: Output = AXLE) -> GeneralTerms:
    """:class:`GeneralTerms` of ``model`` for ``output`` in fresh symbols."""
    s, q, u = ca.SX.sym("s", STATE_SIZE), ca.SX.sym("q"), ca.SX.sym("u", 2)
    xi = ca.SX.sym("xi", len(output.state_names))
    stages = _Stages(options.simplify, options.passes)
    alpha, eta = s[4], s[5:8]   # the state layout of MKModel, as in decoupling.py
    v = ca.SX.sym("v", 2)
    if output == AXLE:
        T = ca.vertcat(ca.DM(P_ROW).T, ca.DM(Q_ROW).T / model.half_track)
    else:
        T = ca.DM(output.rows(model))

    # 1-2: the structure of M, the adapted basis; N, B and T in it
    M = model.inertia(alpha)
    structure = analyze(M, [alpha], options.structure)
    if not structure.symmetric:
        raise ValueError("inertia: M(alpha) is not proven symmetric")
    if not options.adapted_basis:
        n = M.shape[0]
        structure = dataclasses.replace(structure, basis=np.eye(n, dtype=np.int64),
                                        blocks=(tuple(range(n)),))
    V = ca.DM(structure.basis.astype(float))
    K_alpha = BlockSolve.build(M, structure, [alpha]).adapted_matrix()
    K = stages.define("K", K_alpha)
    solver = BlockSolve.from_blocks(V, structure.blocks, K, options.shared_division,
                                    options.ldl_from)
    solver = solver.staged(stages.define)
    n_alpha = stages.tidy(ca.mtimes(V.T, model.coriolis(alpha, eta)))
    n_t = stages.define("n", n_alpha)
    B = _constant_matrix(model.input_matrix(), "input_matrix")
    B_t = ca.mtimes(V.T, ca.DM([[float(x) for x in row] for row in B]))
    T_t = ca.mtimes(T, V)

    # 3: the input map, through den = w_B^T M w_T
    forms, k_symbols = _input_map_forms(K, structure.basis, B, _constant_matrix(T, "T"))
    if not forms.denominator:
        raise ValueError("input map: singular at every swing angle (w_B^T M w_T = 0)")
    w_b = _cross_const([row[0] for row in B], [row[1] for row in B])
    w_t = _cross_const(*_constant_matrix(T, "T"))
    den_value = stages.tidy(sum((float(w_b[i] * w_t[j]) * M[i, j] for i in range(3)
                                 for j in range(3) if w_b[i] * w_t[j]), ca.SX(0)))
    den = stages.keep("den", den_value)
    q_per_den = ca.SX.sym("q_per_den")
    singular = tuple(c is None for c in forms.constant)
    columns, scaled = [], []
    for j, lead_j in enumerate((q, v[1])):
        if not singular[j]:
            columns.append(ca.DM([float(c) for c in forms.constant[j]]))
            scaled.append(lead_j)
        else:
            # an entry proportional to den as (L_ij / den~) den: its ratio to den is then
            # that constant whatever den's rounding, also where den is near 0
            columns.append(ca.vertcat(*(
                _form_sx(f, k_symbols, forms.basis_scale) if r is None else float(r) * den
                for f, r in zip(forms.numerators[j], forms.ratios[j]))))
            scaled.append(q_per_den if j == 0 else v[1] / den)
    omega_value = ca.horzcat(*columns)         # Omega~ with den taken out of its columns
    omega = stages.define("Om", stages.collected(omega_value, ("K",)) if options.collect_linear
                          else omega_value)
    E = ca.DM([[float(x) for x in row] for row in forms.pseudo_inverse])
    # u = B~^+ K Omega~ (q, v2): from Omega~'s value or from its symbols, the cheaper
    gains = stages.define("Gu", stages.cheaper(ca.mtimes(E, ca.mtimes(K, omega_value)),
                                               ca.mtimes(E, ca.mtimes(K, omega))))
    lead = ca.vertcat(q, v[1])
    lead_scaled = ca.vertcat(*scaled)

    # 4: the solve of N, the outputs' derivatives along (sdot, q' = v1)
    y_N = stages.define("yN", solver.solve_adapted(n_t))
    Z = stages.define("Z", ca.mtimes(T_t, y_N), inline=False)  # a variable of y
    plain = dataclasses.replace(solver, inverses=None)
    R = stages.define("R", stages.collected(plain.solve_adapted(T_t.T).T, ("K", "adj"))
                      if options.collect_linear else solver.solve_adapted(T_t.T).T)
    eta_rate = ca.mtimes(V, ca.mtimes(omega, lead_scaled) - y_N)  # v stays visible
    kin = model.kinematics(s)
    position = s[0:5]
    F1 = kin[0:2] if output == AXLE else output.velocity(s, xi, model)
    xi_rate = output.state_rate(s, xi, model)
    if xi.numel():   # the output's own states, with their rate
        position, kin = ca.vertcat(position, xi), ca.vertcat(kin, xi_rate)
    along, proven = _along_eta(stages, F1, s, T, lead, Z, eta_rate, options)
    F2 = stages.tidy(ca.mtimes(ca.jacobian(F1, position), kin) + along)
    if ca.depends_on(F2, v):   # its coefficient is zero: T Omega = I
        F2 = ca.substitute(F2, v, ca.DM.zeros(2))
    q_part = ca.if_else(q != 0, q / den_value, 0)   # den_value is in alpha: no stage symbol
    if proven:
        F3 = _third_derivative(stages, F2, s, q, v, T, lead, Z, R, K_alpha, n_alpha, y_N,
                               eta_rate, ca.mtimes(V, omega[:, 1]),
                               1 / den if singular[1] else 1, kin, options, position)
    else:  # y'' holds eta' (Omega, y_N): differentiate it in full, as the plain derivation
        F2, state_rate = (ca.substitute(x, q_per_den, q_part) for x in
                          stages.expand([F2, ca.vertcat(kin[0:5], eta_rate, kin[5:])]))
        F3 = (ca.jtimes(F2, ca.vertcat(s, xi), state_rate) + ca.jacobian(F2, q) * v[0])
    D = stages.tidy(ca.jacobian(F3, v))
    g = stages.tidy(ca.substitute(F3, v, ca.DM.zeros(2)))
    det = stages.tidy(D[0, 0] * D[1, 1] - D[0, 1] * D[1, 0])
    torque_q = gains[:, 0] * lead_scaled[0]
    torque_gain_v2 = gains[:, 1] / den if singular[1] else gains[:, 1]
    # the same torque as B~^+ K (Omega~ (q, v2)): Omega~[:, 0] q / den is computed for eta' anyway
    force = stages.define("EK", stages.collected(ca.mtimes(E, K), ("K",))
                          if options.collect_linear else ca.mtimes(E, K))
    omega_q = omega[:, 0] * lead_scaled[0]
    omega_gain_v2 = omega[:, 1] / den if singular[1] else omega[:, 1]

    # the dynamics: one right-hand side, K^-1 c as adj(K) c / det(K) (no block inverses)
    rate = ca.vertcat(kin[0:5] if xi.numel() else kin,
                      ca.mtimes(V, plain.solve_adapted(ca.mtimes(B_t, u) - n_t)))
    expanded = [ca.substitute(x, q_per_den, q_part) for x in
                stages.expand([F1, F2, g, D, det, torque_q, torque_gain_v2, rate, den,
                               force, omega_q, omega_gain_v2])]
    return GeneralTerms(*expanded[:9], singular=singular, symbols=(s, q, u),
                        torque_force=expanded[9], omega_q=expanded[10],
                        omega_gain_v2=expanded[11], xi=xi, xi_rate=xi_rate)


@lru_cache(maxsize=32)
def _cached(model: RobotModel, options: GeneralOptions, output: Output = AXLE) -> GeneralTerms:
    return _derive(model, options, output)


def general_terms(model: RobotModel, s: ca.SX | None = None, q: ca.SX | None = None,
                  u: ca.SX | None = None,
                  options: GeneralOptions = GeneralOptions(), *, output: Output = AXLE,
                  xi: ca.SX | None = None) -> GeneralTerms:
    """The building blocks of ``model``'s kernels for ``output`` (y', y'', g, D, the torque
    map, the dynamics' rate, the input map's denominator) at symbols ``s`` (8), ``q``, ``u``
    (2) and, for an output with states of its own, ``xi``; or at fresh ones when they are not
    given.

    Raises
    ------
    ValueError
        When ``M`` is not proven symmetric, ``B`` is not constant of full rank, or the input
        map is singular at every swing angle.
    """
    terms = _cached(model, options, output)
    given = [x for x in (s, q, u) if x is not None]
    if not given:
        return terms
    if len(given) != 3:
        raise ValueError("s, q, u: give all three symbols or none")
    old, new = list(terms.symbols), [s, q, u]
    if terms.xi.numel():
        if xi is None:
            raise ValueError(f"xi: the output {output.name} has states of its own: give them")
        old.append(terms.xi)
        new.append(xi)
    fields = {f.name: ca.substitute(getattr(terms, f.name), ca.vertcat(*old),
                                    ca.vertcat(*new))
              for f in dataclasses.fields(terms)
              if f.name not in ("singular", "symbols", "xi") and getattr(terms, f.name) is not None}
    return GeneralTerms(**fields, singular=terms.singular, symbols=(s, q, u),
                        xi=xi if xi is not None else terms.xi)


def input_map_denominator(model: RobotModel, alpha: ca.SX,
                          options: GeneralOptions = GeneralOptions(),
                          output: Output = AXLE) -> ca.SX:
    """``den = w_B^T M(alpha) w_T`` [kg m^3] as the kernels compute it, in ``alpha``."""
    terms = _cached(model, options, output)
    s = terms.symbols[0]
    if ca.depends_on(terms.input_map_den, ca.vertcat(s[0:4], s[5:8])):
        raise AssertionError("input map denominator depends on more than alpha")
    return ca.substitute(terms.input_map_den, s[4], alpha)


def check_emittable(model: RobotModel, options: GeneralOptions = GeneralOptions(),
                    output: Output = AXLE) -> None:
    """Raise ValueError (naming the term and the rule) when the general path cannot emit
    ``model`` with ``output``: ``M`` not proven symmetric, ``B`` not constant of full rank,
    the input map singular at every swing angle."""
    _cached(model, options, output)
