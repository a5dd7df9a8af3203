"""The one list of functions that go to C, and their reference counterparts.

``exported_kernels(model)`` are the kernels emitted to ``generated/``, built from the building
blocks of :func:`mkrobot.emission.general.general_terms` (y', y'', g, D, the torque map, the
dynamics' rate; a fused kernel can call the same function); ``reference_functions(model)``
are the same mappings built from the plain derivation (``decoupling`` + ``control``). Both
have the same signatures:

* ``decoupling(s[8], q) -> (g[2], D[4] row-major)``
* ``control_original(s[8], q, ref[8], gains[6]) -> (u[2], qdot)``
* ``control_robust(s[8], q, ref[8], gains[6], eps[2]) -> (u[2], qdot)``
* ``dynamics(s[8], u[2]) -> sdot[8]``

The exported decoupling and control kernels have one more output, ``input_map_den``: the
input map's denominator ``den = w_B^T M w_T`` (``general.py``), which the C wrappers compare
with a tolerance (``capi.input_map_tolerances``) to refuse where the input map is singular.

The extended law's kernels (``ext_init``, ``ext_control``) are listed by
:func:`extended_kernels`; their signatures and reference are in :mod:`mkrobot.emission.extended`.
"""
from __future__ import annotations

import casadi as ca

from codegen.emit import Kernel, count_operations
from mkrobot.control import laws as control
from mkrobot.emission import extended
from mkrobot.derivation.decoupling import derive_expressions
from mkrobot.emission.general import GeneralOptions, general_terms
from mkrobot.model import STATE_SIZE, RobotModel

KERNEL_NAMES = ("decoupling", "control_original", "control_robust", "dynamics")


def _symbols():
    return (ca.SX.sym("s", STATE_SIZE), ca.SX.sym("q"), ca.SX.sym("ref", control.REF_SIZE),
            ca.SX.sym("gains", control.GAINS_SIZE), ca.SX.sym("eps", 2), ca.SX.sym("u", 2))


def _row_major(D):
    return ca.vertcat(D[0, 0], D[0, 1], D[1, 0], D[1, 1])


def _functions(s, q, ref, gains, eps, u, y_terms, laws, sdot, simplify,
               guard=None) -> dict[str, ca.Function]:
    ydot, yddot, g, D, torque = y_terms
    w = control.regulator(s[0:2], ydot, yddot, ref, gains)
    extra, extra_names = ([guard], ["input_map_den"]) if guard is not None else ([], [])
    outputs = {
        "decoupling": ([s, q], ["s", "q"], [g, _row_major(D), *extra], ["g", "D", *extra_names]),
        "control_original": ([s, q, ref, gains], ["s", "q", "ref", "gains"],
                             [*_law_outputs(laws[0](D, g, w), torque), *extra],
                             ["u", "qdot", *extra_names]),
        "control_robust": ([s, q, ref, gains, eps], ["s", "q", "ref", "gains", "eps"],
                           [*_law_outputs(laws[1](D, g, w, eps), torque), *extra],
                           ["u", "qdot", *extra_names]),
        "dynamics": ([s, u], ["s", "u"], [sdot], ["sdot"]),
    }
    result = {}
    for name, (args, names_in, outs, names_out) in outputs.items():
        outs = [ca.densify(o) for o in outs]
        if simplify:
            outs = list(ca.cse(outs))
        result[name] = ca.Function(name, args, outs, names_in, names_out)
    return result


def _law_outputs(v, torque):
    return [torque(v[1]), v[0]]


def exported_kernels(model: RobotModel, options: GeneralOptions = GeneralOptions()
                     ) -> list[Kernel]:
    """The kernels emitted to ``generated/``, in :data:`KERNEL_NAMES` order.

    Raises
    ------
    ValueError
        When the general path cannot emit ``model`` (``general.general_terms``).
    """
    s, q, ref, gains, eps, u = _symbols()
    t = general_terms(model, s, q, u, options)
    variants = []
    for torque in (t.torque, t.torque_through_inertia):
        variants.append(_functions(
            s, q, ref, gains, eps, u,
            (t.output_velocity, t.output_acceleration, t.drift, t.decoupling_matrix, torque),
            (lambda D, g, w: control.original_law(D, g, w, det=t.det), control.robust_law),
            t.state_rate, simplify=True, guard=t.input_map_den))
    cost = lambda fn: sum(count_operations(fn).values())  # noqa: E731
    fns = {name: min((v[name] for v in variants), key=cost) for name in KERNEL_NAMES}
    return [Kernel(name, fns[name]) for name in KERNEL_NAMES]


def extended_kernels(model: RobotModel) -> list[Kernel]:
    """The extended law's kernels, emitted after :func:`exported_kernels`."""
    return extended.kernels(model)


def reference_functions(model: RobotModel) -> dict[str, ca.Function]:
    """The same mappings from the plain derivation: the reference for the compiled C."""
    expr = derive_expressions(model)
    s, q = expr.s, expr.q
    _, _, ref, gains, eps, u = _symbols()
    input_map = expr.input_map
    return _functions(
        s, q, ref, gains, eps, u,
        (expr.output_velocity, expr.output_acceleration, expr.drift, expr.decoupling_matrix,
         lambda v2: ca.mtimes(input_map, ca.vertcat(q, v2))),
        (control.original_law, control.robust_law), model.dynamics(s, u), simplify=False)
