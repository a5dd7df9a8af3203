"""The one list of functions that go to C, and their reference counterparts.

``exported_kernels(model, output)`` are the kernels emitted to ``generated/``, built from the
building blocks of :func:`mkrobot.emission.general.general_terms` (y', y'', g, D, the torque
map, the dynamics' rate; a fused kernel can call the same function);
``reference_functions(model, output)`` are the same mappings built from the plain derivation
(``decoupling`` + ``control``). Both have the same signatures; for the axle (the paper's
output):

* ``decoupling(s[8], q) -> (g[2], D[4] row-major)``
* ``control_original(s[8], q, ref[8], gains[6]) -> (u[2], qdot)``
* ``control_robust(s[8], q, ref[8], gains[6], eps[2]) -> (u[2], qdot)``
* ``dynamics(s[8], u[2]) -> sdot[8]``

For an output with states ``xi`` of its own (``mkrobot.outputs``), ``xi`` follows ``s`` in
the first three, and the control kernels have one more output, ``xidot``, their rate.

The exported decoupling and control kernels have one more output, ``input_map_den``: the
input map's denominator ``den = w_B^T M w_T`` (``general.py``), which the C wrappers compare
with a tolerance (``capi.input_map_tolerances``) to refuse where the input map is singular;
for an output with states of its own also ``det``, ``det D``, which the original law's
wrapper compares with ``MK_SINGULAR_TOL`` (for the axle ``det D = eta123``, computed from s).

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
from mkrobot.outputs.tracked import AXLE, Output  # noqa: F401 (AXLE re-exported)

KERNEL_NAMES = ("decoupling", "control_original", "control_robust", "dynamics")
#: The kernel that starts the state of an output with states of its own (after the others).
INIT_KERNEL = "controller_init"


def _symbols(output: Output = AXLE):
    return (ca.SX.sym("s", STATE_SIZE), ca.SX.sym("q"), ca.SX.sym("ref", control.REF_SIZE),
            ca.SX.sym("gains", control.GAINS_SIZE), ca.SX.sym("eps", 2), ca.SX.sym("u", 2),
            ca.SX.sym("xi", len(output.state_names)))


def _row_major(D):
    return ca.vertcat(D[0, 0], D[0, 1], D[1, 0], D[1, 1])


def _functions(s, q, ref, gains, eps, u, y_terms, laws, sdot, simplify,
               guard=None, xi=None, position=None, xi_rate=None,
               det=None) -> dict[str, ca.Function]:
    """The kernels' Functions; ``xi``, its rate and ``position`` (y) for an output with states
    of its own (else ``y = s[0:2]``); ``det`` as a guard output of such an output's kernels."""
    ydot, yddot, g, D, torque = y_terms
    own = xi is not None and xi.numel() > 0
    w = control.regulator(position if own else s[0:2], ydot, yddot, ref, gains)
    extra, extra_names = ([guard], ["input_map_den"]) if guard is not None else ([], [])
    if own and det is not None:
        extra, extra_names = extra + [det], extra_names + ["det"]
    head, head_names = ([s, xi, q], ["s", "xi", "q"]) if own else ([s, q], ["s", "q"])
    rate, rate_names = ([xi_rate], ["xidot"]) if own else ([], [])
    outputs = {
        "decoupling": (head, head_names, [g, _row_major(D), *extra], ["g", "D", *extra_names]),
        "control_original": (head + [ref, gains], head_names + ["ref", "gains"],
                             [*_law_outputs(laws[0](D, g, w), torque), *rate, *extra],
                             ["u", "qdot", *rate_names, *extra_names]),
        "control_robust": (head + [ref, gains, eps], head_names + ["ref", "gains", "eps"],
                           [*_law_outputs(laws[1](D, g, w, eps), torque), *rate, *extra],
                           ["u", "qdot", *rate_names, *extra_names]),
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


def exported_kernels(model: RobotModel, options: GeneralOptions = GeneralOptions(),
                     output: Output = AXLE) -> list[Kernel]:
    """The kernels emitted to ``generated/`` for ``output``, in :data:`KERNEL_NAMES` order.

    Raises
    ------
    ValueError
        When the general path cannot emit ``model`` (``general.general_terms``).
    """
    s, q, ref, gains, eps, u, xi = _symbols(output)
    t = general_terms(model, s, q, u, options, output=output, xi=xi)
    position = output.position(s, xi, model)
    variants = []
    for torque in (t.torque, t.torque_through_inertia):
        variants.append(_functions(
            s, q, ref, gains, eps, u,
            (t.output_velocity, t.output_acceleration, t.drift, t.decoupling_matrix, torque),
            (lambda D, g, w: control.original_law(D, g, w, det=t.det), control.robust_law),
            t.state_rate, simplify=True, guard=t.input_map_den, xi=xi, position=position,
            xi_rate=t.xi_rate, det=t.det))
    cost = lambda fn: sum(count_operations(fn).values())  # noqa: E731
    fns = {name: min((v[name] for v in variants), key=cost) for name in KERNEL_NAMES}
    kernels = [Kernel(name, fns[name]) for name in KERNEL_NAMES]
    if xi.numel():
        kernels.append(Kernel(INIT_KERNEL, initial_function(model, output)))
    return kernels


def initial_function(model: RobotModel, output: Output) -> ca.Function:
    """``controller_init(s[8], q) -> c``: the controller's state ``(q, xi)`` at the start, for
    an output with states of its own."""
    s, q = ca.SX.sym("s", STATE_SIZE), ca.SX.sym("q")
    start = ca.densify(ca.vertcat(q, output.initial_state(s, model)))
    return ca.Function(INIT_KERNEL, [s, q], list(ca.cse([start])), ["s", "q"], ["c"])


def extended_kernels(model: RobotModel, output: Output = AXLE) -> list[Kernel]:
    """The extended law's kernels, emitted after :func:`exported_kernels`."""
    return extended.kernels(model, output)


def reference_functions(model: RobotModel, output: Output = AXLE) -> dict[str, ca.Function]:
    """The same mappings from the plain derivation: the reference for the compiled C."""
    expr = derive_expressions(model, output)
    s, q, xi = expr.s, expr.q, expr.xi
    _, _, ref, gains, eps, u, _ = _symbols(output)
    input_map = expr.input_map
    return _functions(
        s, q, ref, gains, eps, u,
        (expr.output_velocity, expr.output_acceleration, expr.drift, expr.decoupling_matrix,
         lambda v2: ca.mtimes(input_map, ca.vertcat(q, v2))),
        (control.original_law, control.robust_law), model.dynamics(s, u), simplify=False,
        xi=xi, position=expr.position, xi_rate=expr.xi_rate)
