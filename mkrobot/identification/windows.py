"""The equations of motion filtered by windows: rows of the regressor that need no derivative
of a measured signal.

Multiply ``M(alpha) eta' + N = B u`` by a function ``psi`` that vanishes at both ends of a
window ``[t0, t0 + T]`` and integrate. By parts, ``int psi m_j(alpha) eta' dt = -int (psi'
m_j eta + psi (dm_j/dalpha) eta eta3 / R) dt``, so every standard parameter's column is

    Phi_j = int (psi Q_j - psi' P_j) dt        (P_j, Q_j: ``Regressor.momentum_rest``)

and the right side ``int psi B u dt``. This is the modulating-function form of the
equation-error method: each ``psi`` is a band-pass filter and its exact derivative ``psi'``
carries the differentiation, so neither eta' nor a filter's lag is estimated. A window has
``2 H + 1`` functions, the Hann window ``h = sin^2(pi tau / T)`` and ``h cos(2 pi m tau /
T)``, ``h sin(2 pi m tau / T)`` for ``m = 1 .. H`` (:data:`HARMONICS`): together they pass
the motion's content up to about ``(H + 1) / T`` Hz (the body's swing, whose inertia
would be lost to a single low-pass window). Each window's ``3 (2 H + 1)`` rows are one
cluster for the errors (``estimate.py``); windows follow each other without overlap, so
clusters share no sample.

The integrals of the states are trapezoidal on the log's samples; the torque is the
zero-order hold of a sampled controller (``u_k`` from ``t_k`` to ``t_k+1``), integrated
exactly against ``psi`` (Gauss-Legendre on each interval, exact for these functions to
rounding).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mkrobot.identification.regressor import Regressor

#: Harmonics of a window beside its Hann function (``2 H + 1`` functions per window).
HARMONICS = 3
#: Largest deviation of a sampling interval from the log's [relative].
UNIFORM_TOLERANCE = 1e-6
#: Gauss-Legendre points per sampling interval of the torque's integral.
_GAUSS = np.polynomial.legendre.leggauss(6)


class WindowError(ValueError):
    """Samples that cannot be windowed (too few, not uniform); one line."""


@dataclass(frozen=True)
class WindowedRows:
    """The windowed equations of one stretch of a log.

    Attributes
    ----------
    regressor : ``(K, r, p)``: each window's rows of the standard regressor (row ``f * 3 +
        i``: function ``f``, equation ``i``).
    known : ``(K, r)``: each window's part of the equations with no unknown in it.
    torque : ``(K, r)``: ``int psi B u dt``.
    starts : ``(K,)``: each window's start [s].
    length : the windows' length [s].
    """

    regressor: np.ndarray
    known: np.ndarray
    torque: np.ndarray
    starts: np.ndarray
    length: float

    @property
    def count(self) -> int:
        return len(self.starts)

    @property
    def equation(self) -> np.ndarray:
        """The equation (0, 1: the wheels'; 2: the swing's) of each row."""
        return np.arange(self.regressor.shape[1]) % 3

    @property
    def rhs(self) -> np.ndarray:
        """``(K, r)``: what the unknown part must equal, ``torque - known``."""
        return self.torque - self.known

    def select(self, mask: np.ndarray) -> WindowedRows:
        """The windows where ``mask`` holds."""
        return WindowedRows(self.regressor[mask], self.known[mask], self.torque[mask],
                            self.starts[mask], self.length)


def sample_interval(t: np.ndarray) -> float:
    """The log's sampling interval [s].

    Raises
    ------
    WindowError
        For fewer than two samples, or intervals that are not uniform.
    """
    t = np.asarray(t, dtype=float)
    if len(t) < 2:
        raise WindowError("fewer than two samples")
    steps = np.diff(t)
    dt = float(np.median(steps))
    if not dt > 0 or np.max(np.abs(steps - dt)) > UNIFORM_TOLERANCE * dt:
        worst = int(np.argmax(np.abs(steps - dt)))
        raise WindowError(f"the samples are not uniform in time (interval {dt:g} s, but "
                          f"{steps[worst]:g} s after t = {t[worst]:g} s)")
    return dt


def modulating(tau: np.ndarray, T: float, harmonics: int) -> tuple[np.ndarray, ...]:
    """``(psi, psi', psi'')`` of the window's functions at ``tau``: ``(F, len(tau))`` each,
    ``F = 2 harmonics + 1`` (the module docstring's order)."""
    a = np.pi / T
    h = np.sin(a * tau) ** 2
    dh = a * np.sin(2 * a * tau)
    ddh = 2 * a**2 * np.cos(2 * a * tau)
    out = [(h, dh, ddh)]
    for m in range(1, harmonics + 1):
        w = 2 * np.pi * m / T
        for c, dc, ddc in ((np.cos(w * tau), -w * np.sin(w * tau), -w**2 * np.cos(w * tau)),
                           (np.sin(w * tau), w * np.cos(w * tau), -w**2 * np.sin(w * tau))):
            out.append((h * c, dh * c + h * dc, ddh * c + 2 * dh * dc + h * ddc))
    return tuple(np.array([f[k] for f in out]) for k in range(3))


def window_kernels(samples: int, dt: float, harmonics: int = HARMONICS):
    """``(w psi, w psi', Psi, psi''(0), psi''(T))`` of one window of ``samples`` intervals:
    the trapezoid weights times each function and its derivative at the ``samples + 1``
    points ``(F, samples + 1)``, each function's integral over each interval ``(F,
    samples)`` [s], and its second derivative at both ends ``(F,)``."""
    T = samples * dt
    tau = np.arange(samples + 1) * dt
    weights = np.full(samples + 1, dt)
    weights[[0, -1]] = dt / 2
    psi, dpsi, ddpsi = modulating(tau, T, harmonics)
    nodes, gauss_weights = _GAUSS
    inner = tau[:-1, None] + (nodes[None, :] + 1) * (dt / 2)          # (samples, G)
    values = modulating(inner.reshape(-1), T, harmonics)[0].reshape(len(psi), samples, -1)
    Psi = values @ gauss_weights * (dt / 2)
    return weights * psi, weights * dpsi, Psi, ddpsi[:, 0], ddpsi[:, -1]


class WindowedEquations:
    """The windowed equations of one stretch of a log (samples ``t``, uniform; ``alpha``;
    ``eta`` (n, 3); the held torque ``u`` (n, 2)), in windows of ``length`` seconds.

    The trapezoid's own error is corrected to fourth order in the sampling interval: at
    the windows' ends (where ``psi''`` does not vanish) exactly, and at every sample, where
    the held torque steps and ``eta'`` with it (``d eta' = M^-1 B (u_k - u_k-1)``), with the
    inertia of given standard parameters (:meth:`rows`); a noise-free log is then fitted to
    the precision of its integration.

    Raises
    ------
    WindowError
        When the samples are not uniform, or fewer than one window long.
    """

    def __init__(self, regressor: Regressor, t, alpha, eta, u, length: float,
                 harmonics: int = HARMONICS):
        t = np.asarray(t, dtype=float)
        self.regressor = regressor
        self.dt = dt = sample_interval(t)
        samples = int(round(length / dt))
        if samples < 4 * (harmonics + 1):
            raise WindowError(f"windows of {length:g} s are shorter than "
                              f"{4 * (harmonics + 1)} samples of {dt:g} s")
        if len(t) < samples + 1:
            raise WindowError(f"{t[-1] - t[0]:g} s of samples, shorter than one window of "
                              f"{samples * dt:g} s")
        self.samples = samples
        self.t = t
        self.alpha = np.asarray(alpha, dtype=float)
        self.eta = np.asarray(eta, dtype=float)
        self.u = np.asarray(u, dtype=float)
        self.starts = np.arange(0, len(t) - samples, samples)
        self.P, self.P0, self.Q, self.Q0 = regressor.momentum_rest(self.alpha, self.eta)
        self.wpsi, self.wdpsi, Psi, self.dd0, self.ddT = window_kernels(samples, dt, harmonics)
        force = self.u @ regressor.input_matrix.T      # (n, 3)
        self.torque = np.array([(Psi @ force[s:s + samples]).reshape(-1)
                                for s in self.starts]).reshape(len(self.starts), -1)

    def _windowed(self, Q, P, Q0, P0):
        F = len(self.wpsi)
        phi = np.empty((len(self.starts), F, 3, Q.shape[2]))
        known = np.empty((len(self.starts), F, 3))
        for k, s in enumerate(self.starts):
            e = s + self.samples + 1
            phi[k] = (np.einsum("fj,jip->fip", self.wpsi, Q[s:e])
                      - np.einsum("fj,jip->fip", self.wdpsi, P[s:e]))
            known[k] = self.wpsi @ Q0[s:e] - self.wdpsi @ P0[s:e]
        return phi, known

    def jumps(self, standard: np.ndarray) -> np.ndarray:
        """``(n, 3)``: the step of ``eta'`` at each sample, ``M^-1 B (u_k - u_k-1)``, with the
        inertia of standard parameters ``standard`` (zero at the first sample)."""
        du = np.zeros_like(self.u)
        du[1:] = np.diff(self.u, axis=0)
        force = du @ self.regressor.input_matrix.T
        out = np.zeros_like(force)
        moving = np.flatnonzero(np.any(force != 0, axis=1))
        if len(moving):
            M = self.regressor.inertia_at(self.alpha[moving], standard)
            out[moving] = np.linalg.solve(M, force[moving][:, :, None])[:, :, 0]
        return out

    def rows(self, standard: np.ndarray | None = None) -> WindowedRows:
        """The windowed rows, the trapezoid corrected at the torque's steps with the inertia
        of ``standard`` (None: at the windows' ends only)."""
        phi, known = self._windowed(self.Q, self.P, self.Q0, self.P0)
        dt = self.dt
        first, last = self.starts, self.starts + self.samples
        # -(dt^2 / 12) [f'(T) - f'(0)] with f' = -psi'' P at both ends (psi = psi' = 0 there)
        for name, values in (("phi", (self.P, phi)), ("known", (self.P0, known))):
            P, target = values
            end = (dt**2 / 12) * (np.einsum("f,k...->kf...", self.ddT, P[last])
                                  - np.einsum("f,k...->kf...", self.dd0, P[first]))
            target += end
        if standard is not None:
            jump = self.jumps(standard)
            dQ, dQ0 = self.regressor.rest_rate(self.alpha, self.eta, jump)
            dP, dP0 = self.regressor.momentum(self.alpha, jump)
            c_phi, c_known = self._windowed(dQ, dP, dQ0, dP0)
            phi += (dt / 12) * c_phi
            known += (dt / 12) * c_known
        K, F = phi.shape[:2]
        return WindowedRows(phi.reshape(K, 3 * F, -1), known.reshape(K, 3 * F),
                            self.torque, self.t[self.starts], self.samples * dt)


def windowed_rows(regressor: Regressor, t, alpha, eta, u, length: float,
                  standard: np.ndarray | None = None,
                  harmonics: int = HARMONICS) -> WindowedRows:
    """The rows of :class:`WindowedEquations` (see there)."""
    return WindowedEquations(regressor, t, alpha, eta, u, length, harmonics).rows(standard)


__all__ = ["HARMONICS", "WindowError", "WindowedEquations", "WindowedRows", "modulating",
           "sample_interval", "window_kernels", "windowed_rows"]
