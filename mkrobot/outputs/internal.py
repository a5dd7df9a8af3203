"""The internal (zero) dynamics of a model with a tracked output, computed from M, N, B and
the output's rows alone (any :class:`~mkrobot.model.RobotModel`; nothing of one robot).

With the outputs held, the velocities the output's rows ``T`` see are fixed (``T eta`` is
given); what is left moves along ``Z = null(T)``, normalized so that ``alpha' = z'``, and the
input-free row of the dynamics (``b_perp^T B = 0``) governs it:

    m_z alpha'' + k_z (alpha - alpha_0) = 0,   m_z = b_perp^T M Z,   k_z = b_perp^T dN/dalpha

(at rest, ``eta = 0``). Where ``m_z`` and ``k_z`` share a sign the motion is a pendulum of
frequency ``sqrt(k_z / m_z)``; where they do not, it diverges at ``sqrt(-k_z / m_z)`` [1/s]:
for the axle output on a rigid robot whose body's centre of mass is inside the wheel
(``R l > l^2 + rc^2 / 2``), an inverted pendulum. :func:`scan` evaluates both over alpha.

:func:`swing_coefficients` gives the same quantities as functions of the body point's
``rho`` (``m_z`` is linear in it), with ``c_sigma = b_perp^T M Y`` (``Y`` the velocity with
``T1 Y = 1``, ``Q Y = 0``, ``alpha'(Y) = 0``): the body point's linearized zero dynamics are
``m_z s^3 + (kappa m_z + c_sigma nu) s^2 + k_z s + kappa k_z`` (docs/outputs.md), Hurwitz iff
``m_z k_z > 0``, ``kappa > 0`` and ``c_sigma nu / m_z > 0``.

:func:`invariant_zeros` computes the zeros of the linearization at straight motion (the
Rosenbrock pencil of the system with the torques as inputs and the output as outputs), and
:func:`relative_degree` the relative degree of each output at random states.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from mkrobot.model import STATE_SIZE, RobotModel
from mkrobot.outputs.tracked import AXLE, AxleOutput, BodyPointOutput, Output

#: The swing angle's row of the state and of ``eta``.
ALPHA, ETA = 4, slice(5, 8)


def _alpha_row(model: RobotModel) -> np.ndarray:
    """``d alpha' / d eta`` (the kinematics' fifth row), a constant row."""
    s = ca.SX.sym("s", STATE_SIZE)
    row = ca.jacobian(model.kinematics(s)[4], s[ETA])
    if ca.depends_on(row, s):
        raise ValueError("kinematics: alpha' must be linear in eta with constant coefficients")
    return np.array(ca.evalf(row)).ravel()


def _input_free_row(model: RobotModel) -> np.ndarray:
    """``b_perp``: the unit row with ``b_perp^T B = 0``."""
    B = np.array(ca.evalf(ca.DM(model.input_matrix())))
    _, _, vt = np.linalg.svd(B.T)
    b = vt[-1]
    return b / (b[np.argmax(np.abs(b))] if np.abs(b).max() else 1.0)


def _functions(model: RobotModel):
    alpha = ca.SX.sym("alpha")
    eta = ca.SX.sym("eta", 3)
    M = model.inertia(alpha)
    N = model.coriolis(alpha, eta)
    N0 = ca.substitute(N, eta, ca.DM.zeros(3))
    return (ca.Function("M", [alpha], [M]), ca.Function("N0", [alpha], [N0]),
            ca.Function("dN0", [alpha], [ca.jacobian(N0, alpha)]))


def _held_direction(rows: np.ndarray, alpha_row: np.ndarray) -> np.ndarray:
    """``Z`` with ``T Z = 0`` and ``alpha'(Z) = 1``."""
    A = np.vstack([rows, alpha_row])
    return np.linalg.solve(A, np.array([0.0, 0.0, 1.0]))


def _speed_direction(rows: np.ndarray, alpha_row: np.ndarray) -> np.ndarray:
    """``Y`` with ``T1 Y = 1``, ``T2 Y = 0`` and ``alpha'(Y) = 0``."""
    A = np.vstack([rows, alpha_row])
    return np.linalg.solve(A, np.array([1.0, 0.0, 0.0]))


@lru_cache(maxsize=64)
def rest_angle(model: RobotModel) -> float:
    """The swing angle at rest [rad]: the root of ``b_perp^T N(alpha, 0)`` nearest 0 (0 for a
    body whose centre of mass is on the vertical through the axle)."""
    _, N0, dN0 = _functions(model)
    b = _input_free_row(model)
    alpha = 0.0
    for _ in range(60):
        f = float(b @ np.array(N0(alpha)).ravel())
        df = float(b @ np.array(dN0(alpha)).ravel())
        if df == 0:
            break
        step = f / df
        alpha -= float(np.clip(step, -0.5, 0.5))
        if abs(step) < 1e-15:
            break
    return float(alpha)


@dataclass(frozen=True)
class SwingCoefficients:
    """The held motion's linear equation at rest, for the body point's ``rho``.

    Attributes
    ----------
    alpha0 : the swing angle at rest [rad].
    inertia_axle : ``m_z`` with the axle output (``rho = 0``), in the equations' scaling.
    inertia_slope : ``d m_z / d rho`` [per m].
    stiffness : ``k_z``.
    speed_inertia : ``c_sigma``.
    """

    alpha0: float
    inertia_axle: float
    inertia_slope: float
    stiffness: float
    speed_inertia: float

    def inertia(self, rho: float) -> float:
        """``m_z`` of the body point at ``rho`` [m]."""
        return self.inertia_axle + self.inertia_slope * rho

    @property
    def rho_min(self) -> float:
        """The ``rho`` [m] above which ``m_z`` has the sign of ``k_z`` (the held motion is a
        pendulum); negative when the axle's already is."""
        return -self.inertia_axle / self.inertia_slope

    @property
    def axle_rate(self) -> float:
        """``sqrt(|k_z / m_z|)`` of the axle output [1/s]: its divergence rate, or its
        pendulum's frequency [rad/s]."""
        return float(np.sqrt(abs(self.stiffness / self.inertia_axle)))

    def cubic(self, output: BodyPointOutput) -> np.ndarray:
        """The body point's linearized zero-dynamics polynomial, highest power first."""
        m = self.inertia(output.rho)
        return np.array([m, output.kappa * m + self.speed_inertia * output.nu, self.stiffness,
                         output.kappa * self.stiffness])


@lru_cache(maxsize=64)
def swing_coefficients(model: RobotModel) -> SwingCoefficients:
    """:class:`SwingCoefficients` of ``model`` (module docstring)."""
    M, _, dN0 = _functions(model)
    alpha0 = rest_angle(model)
    b = _input_free_row(model)
    a_row = _alpha_row(model)
    M0 = np.array(M(alpha0))
    k = float(b @ np.array(dN0(alpha0)).ravel())
    axle = AxleOutput().rows(model)
    unit = BodyPointOutput(1.0, 1.0, 1.0).rows(model)
    z0 = _held_direction(axle, a_row)
    z1 = _held_direction(unit, a_row)
    y = _speed_direction(axle, a_row)
    m0, m1 = float(b @ M0 @ z0), float(b @ M0 @ z1)
    return SwingCoefficients(alpha0, m0, m1 - m0, k, float(b @ M0 @ y))


@dataclass(frozen=True)
class Scan:
    """``m_z`` and ``k_z`` of the held motion over ``alpha`` [rad], and where it diverges."""

    alpha: np.ndarray
    inertia: np.ndarray
    stiffness: np.ndarray

    @property
    def rate(self) -> np.ndarray:
        """``sqrt(-k_z / m_z)`` where that is real (divergence) [1/s], else 0."""
        with np.errstate(divide="ignore", invalid="ignore"):
            r = -self.stiffness / self.inertia
        return np.sqrt(np.where(np.isfinite(r) & (r > 0), r, 0.0))

    def unstable_intervals(self) -> list[tuple[float, float]]:
        """The alpha intervals [rad] where the held motion diverges."""
        bad = self.rate > 0
        out, start, previous = [], None, None
        for a, b in zip(self.alpha, bad):
            if b and start is None:
                start = a
            if not b and start is not None:
                out.append((float(start), float(previous)))
                start = None
            previous = a
        if start is not None:
            out.append((float(start), float(self.alpha[-1])))
        return out


def scan(model: RobotModel, output: Output = AXLE,
         alpha: np.ndarray | None = None) -> Scan:
    """:class:`Scan` of the held motion over ``alpha`` (default: 361 points on [-pi/2, pi/2],
    where a hanging body operates)."""
    alpha = np.linspace(-np.pi / 2, np.pi / 2, 361) if alpha is None else np.asarray(alpha)
    M, _, dN0 = _functions(model)
    b = _input_free_row(model)
    z = _held_direction(output.rows(model), _alpha_row(model))
    inertia = np.array([float(b @ np.array(M(a)) @ z) for a in alpha])
    stiffness = np.array([float(b @ np.array(dN0(a)).ravel()) for a in alpha])
    return Scan(alpha, inertia, stiffness)


# ---- straight motion --------------------------------------------------------------------

@dataclass(frozen=True)
class Trim:
    """Straight motion along x at ``speed`` [m/s]: the state, the output's own states and the
    torques that hold it."""

    speed: float
    s: np.ndarray
    xi: np.ndarray
    u: np.ndarray


def trim(model: RobotModel, output: Output = AXLE, speed: float = 0.25) -> Trim:
    """Straight motion of ``model`` at ``speed``: ``eta = (V/2, V/2, 0)`` with the swing angle
    and torques for which ``eta' = 0``, and the output's own states moving with it."""
    B = np.array(ca.evalf(ca.DM(model.input_matrix())))
    eta = np.array([speed / 2, speed / 2, 0.0])
    alpha_sym = ca.SX.sym("alpha")
    n_fn = ca.Function("N", [alpha_sym], [model.coriolis(alpha_sym, ca.DM(eta))])
    dn_fn = ca.Function("dN", [alpha_sym], [ca.jacobian(model.coriolis(alpha_sym, ca.DM(eta)),
                                                        alpha_sym)])
    b = _input_free_row(model)
    alpha = rest_angle(model)
    for _ in range(60):
        f = float(b @ np.array(n_fn(alpha)).ravel())
        df = float(b @ np.array(dn_fn(alpha)).ravel())
        step = f / df if df else 0.0
        alpha -= float(np.clip(step, -0.5, 0.5))
        if abs(step) < 1e-15:
            break
    u = np.linalg.lstsq(B, np.array(n_fn(alpha)).ravel(), rcond=None)[0]
    s = np.zeros(STATE_SIZE)
    s[ALPHA], s[ETA] = alpha, eta
    xi = np.zeros(len(output.state_names))
    if xi.size:   # xi' = y' = the trim's velocity: solve for xi with y' = (V, 0)
        x = ca.SX.sym("xi", xi.size)
        rate = ca.Function("r", [x], [output.state_rate(ca.DM(s), x, model)])
        jac = ca.Function("j", [x], [ca.jacobian(output.state_rate(ca.DM(s), x, model), x)])
        for _ in range(20):
            r = np.array(rate(xi)).ravel() - np.array([speed, 0.0])
            xi = xi - np.linalg.solve(np.array(jac(xi)), r)
    return Trim(speed, s, xi, u)


def linearization(model: RobotModel, output: Output = AXLE, speed: float = 0.25):
    """``(A, B, C)`` of the plant with the output's own states at :func:`trim`, the torques
    as inputs and ``y`` as outputs, in the coordinates ``(x, y, phi2 - phi1, alpha, eta,
    xi)``: the wheels' mean angle ``phi1 + phi2``, on which nothing depends, is left out (it
    would only add an output-decoupling zero at 0)."""
    t = trim(model, output, speed)
    n_xi = len(output.state_names)
    r = ca.SX.sym("r", 7 + n_xi)          # x, y, phi_d, alpha, eta(3), xi
    u = ca.SX.sym("u", 2)
    s = ca.vertcat(r[0], r[1], -r[2] / 2, r[2] / 2, r[3], r[4], r[5], r[6])
    xi = r[7:]
    sdot = model.dynamics(s, u)
    rate = ca.vertcat(sdot[0], sdot[1], sdot[3] - sdot[2], sdot[4:8],
                      output.state_rate(s, xi, model))
    y = output.position(s, xi, model)
    f = ca.Function("lin", [r, u], [ca.jacobian(rate, r), ca.jacobian(rate, u),
                                     ca.jacobian(y, r)])
    at = np.r_[0.0, 0.0, 0.0, t.s[ALPHA], t.s[ETA], t.xi]
    A, Bm, C = (np.array(x) for x in f(at, t.u))
    return A, Bm, C


def invariant_zeros(model: RobotModel, output: Output = AXLE, speed: float = 0.25) -> np.ndarray:
    """The invariant zeros of :func:`linearization` (python-control's Rosenbrock pencil)."""
    import control

    A, B, C = linearization(model, output, speed)
    zeros = control.ss(A, B, C, np.zeros((C.shape[0], B.shape[1]))).zeros()
    return np.sort_complex(np.asarray(zeros, dtype=complex))


# ---- relative degree --------------------------------------------------------------------

@dataclass(frozen=True)
class RelativeDegree:
    """Where the torques first reach the output's derivatives, at sampled states.

    Attributes
    ----------
    ranks : the rank of ``d y''/du`` at each sampled state (1 for the outputs of this
        toolkit: one combination of the torques reaches ``y''``, the dynamic extension gives
        ``y''' = g + D v``).
    extended_ranks : the rank of ``D`` at each sampled state (2 where defined; lower only
        at the singular states that the robust law damps).
    structural : True when the rank of ``d y''/du`` is the same at every sample (a relative
        degree that changes from state to state is not a singularity to damp).
    degrees : the relative degree of each output with the extension, (3, 3) when
        ``structural`` and ``D`` has rank 2 at almost every sample, else None.
    """

    ranks: tuple[int, ...]
    extended_ranks: tuple[int, ...]
    structural: bool
    degrees: tuple[int, int] | None


def relative_degree(model: RobotModel, output: Output = AXLE, samples: int = 64,
                    seed: int = 7) -> RelativeDegree:
    """:class:`RelativeDegree` at ``samples`` random states (seeded; alpha = 0 and rest among
    them): the rank of ``d y''/du`` from the plain derivation of ``y`` along the model with
    the torque as an input, and the rank of ``D`` of the dynamic extension."""
    from mkrobot.derivation.decoupling import derive_expressions

    s = ca.SX.sym("s", STATE_SIZE)
    xi = ca.SX.sym("xi", len(output.state_names))
    u = ca.SX.sym("u", 2)
    sdot = model.dynamics(s, u)
    position = ca.vertcat(s, xi)
    rate = ca.vertcat(sdot, output.state_rate(s, xi, model))
    y = output.position(s, xi, model)
    y1 = ca.jtimes(y, position, rate)
    y2 = ca.jtimes(y1, position, rate)
    first = ca.Function("first", [s, xi, u], [ca.jacobian(y1, u), ca.jacobian(y2, u)])
    expr = derive_expressions(model, output)
    D = ca.Function("D", [expr.s, expr.xi, expr.q], [expr.decoupling_matrix])
    rng = np.random.default_rng(seed)
    states = rng.uniform(-1.0, 1.0, (samples, STATE_SIZE)) * np.r_[1, 1, 3, 3, 0.5, 0.5, 0.5, 0.5]
    states[0, ALPHA] = 0.0
    states[1] = np.r_[0, 0, -1, 1, 0, 0, 0, 0]
    states[2, ALPHA] = 0.0
    states[2, ETA] = 0.0
    ranks, extended = [], []
    for k, st in enumerate(states):
        x = rng.uniform(-1.0, 1.0, xi.numel())
        if xi.numel():
            x = np.array(ca.evalf(output.initial_state(ca.DM(st), model))).ravel() + 0.01 * x
        d1, d2 = (np.array(m) for m in first(st, x, rng.normal(size=2)))
        if np.abs(d1).max() > 1e-9:
            ranks.append(0)
            extended.append(0)
            continue
        ranks.append(_rank(d2))
        extended.append(_rank(np.array(D(st, x, rng.normal()))))
    structural = len(set(ranks)) == 1
    generic = sum(r == 2 for r in extended) >= 0.9 * samples
    degrees = (3, 3) if structural and ranks[0] == 1 and generic else None
    return RelativeDegree(tuple(ranks), tuple(extended), structural, degrees)


def _rank(m: np.ndarray, tol: float = 1e-9) -> int:
    sv = np.linalg.svd(m, compute_uv=False)
    return int(np.sum(sv > tol * max(1.0, sv.max())))
