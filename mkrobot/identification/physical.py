"""Physical values from the base parameters: a constrained fit, and which of them the log
determines.

The base parameters are combinations; a model needs its own quantities (masses, lengths,
the centre of mass, friction). :func:`physical_fit` finds the quantities ``q`` whose base
parameters ``beta(q) = C pi(q)`` are closest to the estimate in its own metric,

    min_q  1/2 |L^-1 (beta(q) - beta^)|^2,      L L^T = Cov(beta^),

subject to what a rigid body can be: positive masses and sizes, non-negative friction and
moments, a centre of mass above the ground, and for an explicit tensor the triangle
inequality and positive semi-definiteness (every principal minor of ``tr(I)/2 - I`` not
negative). It is solved by IPOPT (CasADi's ``nlpsol``, the residual lifted into variables
of its own, which keeps Newton's steps well posed); no value is clipped.

Only the quantities the log determines move: there are usually more quantities than base
parameters (a body's length and the axle's enter only with the masses), and the others are
held at the description's values. They are chosen in a fixed order of kinds (masses,
friction, centres of mass, moments, then sizes, which enter squared with a mass and can be
traded against it), each kept when it raises the rank of the whitened sensitivity ``L^-1 d
beta / d ln q`` at the description; their covariance is ``(J_S^T Cov^-1 J_S)^-1`` at the
fit. Those are the
quantities a study of the identified robot draws (``writing.study_spec``).
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import casadi as ca
import numpy as np

from mkrobot.identification.base import BaseParameters

#: A quantity is determined when its pivot is above this fraction of the largest.
DETERMINED_TOLERANCE = 1e-6
#: Floor of each base parameter's standard error in the fit's metric, relative to its value:
#: a noise-free log's covariance is singular to rounding (condition ~1e16), and its Cholesky
#: factor would whiten by rounding noise.
STDERR_FLOOR = 1e-9
#: Lower bound of a positive quantity (mass, size), relative to its described value.
POSITIVE_FLOOR = 1e-6
_POSITIVE = re.compile(r"^(R|d|l|lc|rc|mc|mo|mk|m_.+|r_.+|L_.+|s[xyz]_.+)$")
_NON_NEGATIVE = re.compile(r"^(k1|k2|I_r|Ia_w|Id_w|I(xx|yy|zz)_.+)$")
_TENSOR = ("Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz")


class FitError(ValueError):
    """The constrained fit failed; one line with IPOPT's status."""


@dataclass(frozen=True)
class PhysicalFit:
    """The identified quantities.

    Attributes
    ----------
    names : the unknown quantities.
    values : their fitted values [SI].
    nominal : the description's (or parameter file's) values.
    base_values : ``beta`` of the fitted values.
    distance : ``|L^-1 (beta(q) - beta^)|^2``, the fit's chi-square against the estimate.
    active : the bounds and constraints the fit rests on.
    determined : the quantities the log determines (the study's draws).
    covariance : their covariance, in the order of ``determined``.
    """

    names: tuple[str, ...]
    values: np.ndarray
    nominal: np.ndarray
    base_values: np.ndarray
    distance: float
    active: tuple[str, ...]
    determined: tuple[str, ...]
    covariance: np.ndarray

    @property
    def value_map(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.names, self.values)}

    def standard_error(self, name: str) -> float:
        """The standard error of a determined quantity."""
        i = self.determined.index(name)
        return float(np.sqrt(self.covariance[i, i]))


def quantity_bounds(name: str, wheel_radius: float) -> tuple[float, float]:
    """``(lower, upper)`` of a quantity by its kind (see the module docstring)."""
    if _POSITIVE.match(name) or _NON_NEGATIVE.match(name):
        return 0.0, np.inf
    if name.startswith("z_"):
        return -wheel_radius, np.inf
    return -np.inf, np.inf


def _tensor_constraints(symbols: dict[str, ca.SX], fixed: dict[str, float]) -> list:
    """``(label, expression >= 0)`` for every explicit tensor among the quantities."""
    parts = sorted({n.split("_", 1)[1] for n in {**symbols, **fixed}
                    if n.split("_", 1)[0] in _TENSOR and "_" in n})
    out = []
    for part in parts:
        entries = [symbols.get(f"{k}_{part}", fixed.get(f"{k}_{part}", 0.0)) for k in _TENSOR]
        if not any(isinstance(e, ca.SX) for e in entries):
            continue
        xx, yy, zz, xy, xz, yz = (ca.SX(e) for e in entries)
        inertia = ca.vertcat(ca.horzcat(xx, xy, xz), ca.horzcat(xy, yy, yz),
                             ca.horzcat(xz, yz, zz))
        second = ca.trace(inertia) / 2 * ca.SX.eye(3) - inertia
        for i in range(3):
            out.append((f"{part}: second moment {i}", second[i, i]))
        for i, j in ((0, 1), (0, 2), (1, 2)):
            out.append((f"{part}: minor {i}{j}",
                        second[i, i] * second[j, j] - second[i, j] ** 2))
        out.append((f"{part}: determinant", ca.det(second)))
    if "Ia_w" in symbols or "Id_w" in symbols:
        axial = symbols.get("Ia_w", fixed.get("Ia_w", 0.0))
        diametral = symbols.get("Id_w", fixed.get("Id_w", 0.0))
        out.append(("wheel: axial <= 2 diametral", 2 * diametral - axial))
    return out


def physical_fit(base: BaseParameters, estimate_values: np.ndarray,
                 covariance: np.ndarray) -> PhysicalFit:
    """The constrained fit of the module docstring.

    Raises
    ------
    FitError
        When IPOPT does not converge.
    """
    reg = base.regressor
    names = reg.unknown
    nominal_map = reg.polynomials.value_map
    q0 = np.array([nominal_map[n] for n in names])
    scale = np.where(q0 != 0, np.abs(q0), 1.0)
    floor = (STDERR_FLOOR * np.maximum(np.abs(estimate_values), 1e-300)) ** 2
    whiten = np.linalg.inv(np.linalg.cholesky(covariance + np.diag(floor)))
    z_all = ca.SX.sym("z", len(names))
    beta_all = ca.mtimes(ca.DM(base.matrix), reg.standard_expression(
        {n: z_all[i] * scale[i] for i, n in enumerate(names)}))
    sensitivity = ca.Function("sensitivity", [z_all], [ca.jacobian(beta_all, z_all)])
    chosen = _determined(names, np.asarray(sensitivity(q0 / scale)), whiten)
    determined = tuple(names[i] for i in chosen)
    held = {n: nominal_map[n] for n in names if n not in determined}
    z = ca.SX.sym("z", len(chosen))             # q / scale of the determined quantities
    symbols = {n: z[k] * scale[i] for k, (i, n) in enumerate(
        (i, names[i]) for i in chosen)}
    symbols.update({n: ca.SX(v) for n, v in held.items()})
    beta = ca.mtimes(ca.DM(base.matrix), reg.standard_expression(symbols))
    r = ca.SX.sym("r", len(estimate_values))       # the whitened residual, lifted
    fixed = {k: v for k, v in nominal_map.items() if k not in determined}
    constraints = _tensor_constraints({n: symbols[n] for n in determined}, fixed)
    R = nominal_map["R"]
    lower = np.array([quantity_bounds(names[i], R)[0] for i in chosen]) / scale[chosen]
    # a positive quantity (a mass, a size) stays above a floor: zero is not a body
    lower = np.array([max(lo, POSITIVE_FLOOR) if _POSITIVE.match(names[i]) else lo
                      for lo, i in zip(lower, chosen)])
    upper = np.array([quantity_bounds(names[i], R)[1] for i in chosen]) / scale[chosen]
    fit = ca.mtimes(ca.DM(whiten), beta - ca.DM(estimate_values)) - r
    nb, nc = len(estimate_values), len(constraints)
    nlp = {"x": ca.vertcat(z, r), "f": 0.5 * ca.sumsqr(r),
           "g": ca.vertcat(fit, *(e for _, e in constraints))}
    solver = ca.nlpsol("identify", "ipopt", nlp, {
        "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
        "ipopt.tol": 1e-12, "ipopt.acceptable_tol": 1e-9, "ipopt.max_iter": 3000,
        "ipopt.bound_relax_factor": 0.0})      # the bounds as given, not relaxed by 1e-8
    z0 = q0[chosen] / scale[chosen]
    start = np.concatenate([z0, whiten @ (base.nominal() - estimate_values)])
    solution = solver(x0=start, lbx=np.concatenate([lower, np.full(nb, -np.inf)]),
                      ubx=np.concatenate([upper, np.full(nb, np.inf)]),
                      lbg=np.zeros(nb + nc),
                      ubg=np.concatenate([np.zeros(nb), np.full(nc, np.inf)]))
    status = solver.stats()["return_status"]
    if status not in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
        raise FitError(f"the constrained fit of the physical values failed (IPOPT: {status})")
    zs = np.asarray(solution["x"]).ravel()[:len(chosen)]
    values = q0.copy()
    values[chosen] = zs * scale[chosen]
    base_fn = ca.Function("beta", [z], [beta, ca.jacobian(beta, z)])
    beta_at, jac = (np.asarray(v) for v in base_fn(zs))
    beta_at = beta_at.ravel()
    distance = float(np.sum((whiten @ (beta_at - estimate_values)) ** 2))
    active = [names[i] for i, v, lo, hi in zip(chosen, zs, lower, upper)
              if np.isfinite(lo) and v - lo <= 1e-7 * max(1.0, abs(lo))
              or np.isfinite(hi) and hi - v <= 1e-7 * max(1.0, abs(hi))]
    if constraints:
        g = np.asarray(ca.Function("g", [z], [ca.vertcat(*(e for _, e in constraints))])(zs))
        active += [label for (label, _), value in zip(constraints, g.ravel()) if value <= 1e-9]
    J = whiten @ (jac / scale[chosen][None, :])
    return PhysicalFit(names, values, q0, beta_at, distance, tuple(active), determined,
                       np.linalg.inv(J.T @ J))


#: The order in which quantities are freed: masses, friction, centres of mass, moments,
#: sizes (a size enters squared with a mass, and can be traded against it).
_KINDS = (re.compile(r"^(m_.+|mc|mo|mk)$"), re.compile(r"^k[12]$"),
          re.compile(r"^([xyz]_.+|l)$"), re.compile(r"^(I.*)$"), re.compile(r".*"))


def preference(names: tuple[str, ...]) -> list[int]:
    """Indices of ``names`` in the order they are freed (see :data:`_KINDS`)."""
    def kind(name):
        return next(k for k, pattern in enumerate(_KINDS) if pattern.match(name))

    return sorted(range(len(names)), key=lambda i: (kind(names[i]), i))


def _determined(names: tuple[str, ...], jacobian: np.ndarray, whiten: np.ndarray) -> list[int]:
    """Indices of the quantities freed: in :func:`preference` order, each that raises the
    rank of the whitened relative sensitivity (``jacobian`` is ``d beta / d (q / |q0|)``)
    of those kept; in the model's order."""
    J = whiten @ jacobian
    kept: list[int] = []
    for i in preference(names):
        columns = J[:, kept + [i]]
        norms = np.linalg.norm(columns, axis=0)
        if columns.shape[1] > columns.shape[0] or not np.all(norms > 0):
            continue
        if np.linalg.svd(columns / norms, compute_uv=False)[-1] > DETERMINED_TOLERANCE:
            kept.append(i)
    return sorted(kept)


__all__ = ["FitError", "PhysicalFit", "physical_fit", "quantity_bounds"]
