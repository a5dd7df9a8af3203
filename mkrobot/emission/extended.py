"""The extended law in the C API (docs/extended-law.md): its kernels, their reference from the
plain derivation, and the header text and checked wrappers of ``mk_ext_*``.

Kernels (``mkrobot.control.extended`` on the decoupling terms of ``general``):

* ``ext_init(s[8], q) -> xc[13]``;
* ``ext_control(s, xc, ref[8], gains[8], eps[2], bandwidth[2], settings[3], ts) -> (u[2],
  rate[13], next[13], input_map_den)``: the original law for ``eps = (0, 0)``, else the robust
  law (one kernel: the decoupling terms, most of the work, are shared; the law not chosen is
  discarded by a selection, so its division by a zero ``det D`` never reaches an output).

:func:`reference_functions` builds the same mappings from ``derivation.decoupling`` (without
the guard's ``input_map_den``), the reference that the emitted C is checked against.
"""
from __future__ import annotations

import casadi as ca

from codegen.emit import Kernel, format_literal
from codegen.options import EmitOptions
from mkrobot.control import extended as law
from mkrobot.control.laws import REF_SIZE
from mkrobot.derivation.decoupling import derive_expressions
from mkrobot.emission.c_text import elements, join_lines, nonfinite_sum
from mkrobot.emission.general import GeneralTerms, general_terms
from mkrobot.model import STATE_SIZE, RobotModel
from mkrobot.outputs.tracked import AXLE, Output
from mkrobot.simulation.plant import ldl_solve

KERNEL_NAMES = ("ext_init", "ext_control")
#: Fields of ``mk_ext_state_*`` in the order of ``xc``: name, length, meaning.
STATE_FIELDS = (("q", 1, "extra state of dynamic linearization, q' = v1 [m/s^2]"),
                ("integral", 2, "z_i = integral of (y_i - y_id) dt [m s]"),
                ("velocity", 2, "observer's estimate of y_i' [m/s]"),
                ("acceleration", 2, "observer's estimate of y_i'' [m/s^2]"),
                ("disturbance", 2, "observer's estimate of the unmodelled jerk delta_i [m/s^3]"),
                ("last_torque", 2, "the last step's command as applied: clipped to "
                                   "torque_limit [N m]"),
                ("acting", 2, "the virtual inputs (q, v2) = T M^-1 B u of the torque "
                              "that acted over the last step, at its start [m/s^2, rad/s^2]"))
#: The field of an output's own states (``mkrobot.outputs``), after those of every law.
OWN_FIELD = ("point", 2, "the tracked point xi of the output: y = xi [m]")


def state_fields(output: Output = AXLE) -> tuple:
    """Fields of ``mk_ext_state_*`` for ``output``: those of :data:`STATE_FIELDS`, then the
    output's own states."""
    if not output.state_names:
        return STATE_FIELDS
    if len(output.state_names) != OWN_FIELD[1]:
        raise ValueError(f"{output.name}: the extended law's state holds 2 own states")
    return STATE_FIELDS + (OWN_FIELD,)


def state_size(output: Output = AXLE) -> int:
    """Entries of ``xc`` for ``output``."""
    return law.STATE_SIZE + len(output.state_names)


def _symbols(output: Output = AXLE):
    return {"s": ca.SX.sym("s", STATE_SIZE), "q": ca.SX.sym("q"),
            "xc": ca.SX.sym("xc", state_size(output)), "ref": ca.SX.sym("ref", REF_SIZE),
            "gains": ca.SX.sym("gains", law.GAINS_SIZE), "eps": ca.SX.sym("eps", 2),
            "bandwidth": ca.SX.sym("bandwidth", law.BANDWIDTH_SIZE),
            "settings": ca.SX.sym("settings", law.SETTINGS_SIZE), "ts": ca.SX.sym("ts")}


def _functions(x: dict, init_terms, terms, det=None, guard=None,
               simplify: bool = False) -> dict:
    """The Functions at the symbols ``x``: ``init_terms`` at ``q``, ``terms`` at ``xc[0]``
    (:class:`~mkrobot.control.extended.ChainTerms`); ``det`` of D for the original law (and,
    for an output with states of its own, an output of ``ext_control`` beside the guard's
    ``input_map_den``: its wrapper compares it with MK_SINGULAR_TOL)."""
    extra, extra_names = ([guard], ["input_map_den"]) if guard is not None else ([], [])
    if guard is not None and terms.own_rate is not None:
        extra, extra_names = extra + [det], extra_names + ["det"]
    result = {"ext_init": ([x["s"], x["q"]], ["s", "q"],
                           [law.initial_state(init_terms, x["q"])], ["xc"])}
    ev = law.extended_law(terms, x["xc"], x["ref"], x["gains"], x["bandwidth"], x["settings"],
                          law.selected(x["eps"], det))
    nxt = law.advance(x["xc"], ev, x["bandwidth"], x["settings"], x["ts"], terms)
    result["ext_control"] = ([x[n] for n in _INPUTS], list(_INPUTS),
                             [ev.u, ev.rate, nxt, *extra], ["u", "rate", "next", *extra_names])
    functions = {}
    for name, (args, names_in, outs, names_out) in result.items():
        outs = [ca.densify(o) for o in outs]
        if simplify:
            outs = list(ca.cse(outs))
        functions[name] = ca.Function(name, args, outs, names_in, names_out)
    return functions


_INPUTS = ("s", "xc", "ref", "gains", "eps", "bandwidth", "settings", "ts")


def virtual_inputs(model, output: Output, s, u, solve=ldl_solve) -> ca.SX:
    """``(q, v2) = T M^-1 B u`` of a torque ``u`` at ``s`` (the inverse of the input map)."""
    T = ca.DM(output.rows(model))
    return ca.mtimes(T, solve(model.inertia(s[4]), ca.mtimes(model.input_matrix(), u)))


def _general_chain(s, xi, t: GeneralTerms, model, output: Output, start: bool = False,
                   q=None) -> law.ChainTerms:
    own = bool(output.state_names)
    return law.ChainTerms(output.position(s, xi, model), t.output_velocity,
                          t.output_acceleration, t.drift, t.decoupling_matrix, t.torque,
                          own_rate=t.xi_rate if own else None,
                          own_start=xi if own and start else None,
                          virtual=lambda u: virtual_inputs(model, output, s, u),
                          at_q=None if q is None else (lambda e, v: ca.substitute(e, q, v)))


def _own(x: dict, output: Output) -> ca.SX:
    """The output's own states within ``xc`` (0 x 1 for the axle)."""
    return x["xc"][law.STATE_SIZE:]


def kernels(model: RobotModel, output: Output = AXLE) -> list[Kernel]:
    """The extended law's kernels for ``output``, in :data:`KERNEL_NAMES` order.

    Raises
    ------
    ValueError
        When the general path cannot emit ``model`` (``general.general_terms``).
    """
    x = _symbols(output)
    s, u = x["s"], ca.SX.sym("u", 2)
    start = ca.densify(output.initial_state(s, model))
    at_q = general_terms(model, s, x["q"], u, output=output, xi=start)
    t = general_terms(model, s, x["xc"][0], u, output=output, xi=_own(x, output))
    fns = _functions(x, _general_chain(s, start, at_q, model, output, start=True),
                     _general_chain(s, _own(x, output), t, model, output, q=x["xc"][0]),
                     det=t.det,
                     guard=t.input_map_den, simplify=True)
    return [Kernel(name, fns[name]) for name in KERNEL_NAMES]


def reference_functions(model: RobotModel, output: Output = AXLE) -> dict[str, ca.Function]:
    """The same mappings from the plain derivation (no guard output)."""
    expr = derive_expressions(model, output)
    terms = ca.Function("terms", [expr.s, expr.xi, expr.q],
                        [expr.output_velocity, expr.output_acceleration, expr.drift,
                         expr.decoupling_matrix, expr.input_map, expr.position, expr.xi_rate])
    x = _symbols(output)
    s = x["s"]
    own = bool(output.state_names)

    def chain(q, xi, start=False):
        velocity, acceleration, drift, D, input_map, position, rate = terms(s, xi, q)
        return law.ChainTerms(position, velocity, acceleration, drift, D,
                              lambda v2: ca.mtimes(input_map, ca.vertcat(q, v2)),
                              own_rate=rate if own else None,
                              own_start=xi if own and start else None,
                              virtual=lambda u: virtual_inputs(model, output, s, u, ca.solve),
                              at_q=lambda e, v: ca.substitute(e, q, v))

    start = ca.densify(output.initial_state(s, model))
    return _functions(x, chain(x["q"], start, start=True), chain(x["xc"][0], _own(x, output)))


# ---- header ------------------------------------------------------------------------------

def _struct(name: str, fields, real: str) -> str:
    lines = [f"typedef struct {name} {{"]
    for field, size, doc, *kind in fields:
        dims = f"[{size}]" if size > 1 else ""
        lines.append(f"  {kind[0] if kind else real} {field}{dims}; /* {doc} */")
    return "\n".join(lines) + f"\n}} {name};\n"


#: Fields of ``mk_ext_config_*``: name, length, meaning (and a C type other than the real).
CONFIG_FIELDS = (
    ("gains", 8, "(k10, k11, k12, k13, k20, ..., k23) of e'''' + k_i3 e''' + k_i2 e'' "
                 "+ k_i1 e' + k_i0 e = 0; k_i0 = 0: no integral action"),
    ("eps", 2, "(0, 0): the original law; both > 0: the robust law's damping"),
    ("observer_bandwidth", 2, "b_i [rad/s]: each observer's triple pole -b_i; 0: none"),
    ("torque_limit", 1, "the actuator's limit |u_i| [N m]: the integral freezes at it, the "
                        "sampled observer books the command clipped to it (FLT_MAX / DBL_MAX: "
                        "none)"),
    ("antiwindup_residual", 1, "r: the integral freezes while |D v - (w - g)| > r |w - g|"),
    ("one_sample_delay", 1, "1: the torque of a step is applied from the next step on "
                            "(mk_ext_step's observer books the last command); 0: at once (a "
                            "value > 0 counts as 1)"),
)


def header_text(output: Output = AXLE) -> str:
    """The extended law's part of ``mk_controller.h``: documentation, structs, prototypes."""
    structs = []
    for precision, real in (("f64", "double"), ("f32", "float")):
        structs.append(_struct(f"mk_ext_state_{precision}", state_fields(output), real))
        structs.append(_struct(f"mk_ext_config_{precision}", CONFIG_FIELDS, real))
    protos = []
    for precision, real in (("f64", "double"), ("f32", "float")):
        st, cf = f"mk_ext_state_{precision}", f"mk_ext_config_{precision}"
        protos.append(
            f"int mk_ext_init_{precision}({st} *state, const {real} s[8], {real} q0);\n"
            f"int mk_ext_step_{precision}({st} *state, const {real} s[8], const {real} ref[8],\n"
            f"                    const {cf} *config, {real} ts, {real} u[2]);\n"
            f"int mk_ext_rate_{precision}(const {st} *state, const {real} s[8], "
            f"const {real} ref[8],\n"
            f"                    const {cf} *config, {real} u[2], {st} *rate);\n")
    return HEADER_DOC + "".join(structs) + "\n" + "".join(protos)


HEADER_DOC = """
/*
 * The extended law: dynamic linearization with integral action and a disturbance observer
 * (docs/extended-law.md), defined in mk_extended_f32.c and mk_extended_f64.c (link them only
 * where mk_ext_* is called). Its state lives in a caller-owned mk_ext_state_*:
 *   mk_ext_init_*  starts it from a measurement s: q = q0, no integral, each observer at the
 *                  measured y' and the model's y'', no disturbance, the last commands the
 *                  torque of (q0, v2 = 0) (zero for q0 = 0);
 *   mk_ext_step_*  gives the torque u for the measurement s and advances the state by the
 *                  sample time ts [s] as a sampled controller actuates (u held until the
 *                  next step, or from the next one on with config->one_sample_delay = 1): q and
 *                  the integral by Euler, each observer by its exact sampled form with the
 *                  error's poles at exp(-b ts) under the torque that acts over the sample,
 *                  the command as applied (clipped to torque_limit): its acceleration jumps
 *                  with the torque at the instant (y'' of the model at q_a, (q_a, v2_a) =
 *                  T M^-1 B u_a), then follows the held jerk g(q_a) + D[:, 2] v2_a; ts <= 0
 *                  leaves it as it is;
 *   mk_ext_rate_*  gives u and the state's time derivative instead, for a controller
 *                  integrated with a continuous-time plant.
 * The law (i = 1, 2; the regulator's error polynomial s^4 + k_i3 s^3 + ... + k_i0):
 *   w_i = y_id''' - k_i3 (A_i - y_id'') - k_i2 (y_i' - y_id') - k_i1 (y_i - y_id)
 *         - k_i0 z_i - d_i,   v = D^-1 (w - g) (eps = 0) or D^T (D D^T + diag(eps))^-1 (w - g)
 *   A_i = the observer's y_i'' when b_i > 0, else the model's
 *   z_i' = y_i - y_id; 0 while a |u_k| >= torque_limit or |D v - (w - g)| > r |w - g|
 *   observer i (b = b_i, e = y_i' - p_i, jerk j = g + D v):
 *     p_i' = a_i + 3 b e,  a_i' = j_i + d_i + 3 b^2 e,  d_i' = b^3 e (mk_ext_rate: 0 while a
 *     torque is at the limit)
 * With k_i0 = 0 and both b_i = 0 it is mk_control's law.
 *
 * Errors as for mk_control (precedence NULL, non-finite input, eps, D singular, input map,
 * overflow; every member of *state and *config is an input that must be finite): on any
 * error u (and *rate) are zero and *state is unchanged (mk_ext_init: zeroed).
 * No function keeps state of its own; all are reentrant.
 */
"""


# ---- source ------------------------------------------------------------------------------

def _state_fields(name: str, output: Output = AXLE) -> list[str]:
    """``name->field`` for every value of ``mk_ext_state_*``, in the order of ``xc``."""
    return [f"{name}->{field}" for _, field in _field_slots(output)]


def _config_values() -> list[str]:
    return elements([(f"config->{field}", size if size > 1 else 0)
                     for field, size, *_ in CONFIG_FIELDS])


def _assign(targets: list[str], values: list[str], indent: str) -> list[str]:
    return [f"{indent}{t} = {v};" for t, v in zip(targets, values)]


def wrappers_text(precision: str, guard: str, output: Output = AXLE) -> str:
    """The ``mk_ext_*`` functions of one precision (single exit, no loops; after the file's
    kernels). ``guard``: the C condition of the input map's refusal in ``den`` and the state's
    ``x[0]`` (``capi.guard_condition``). For an output with states of its own, the original
    law's ``det D`` comes from the kernel (for the axle it is ``eta123``, from s)."""
    real = EmitOptions(precision).real
    T, S, U, N = real.c_type, precision, precision.upper(), state_size(output)
    own = bool(output.state_names)
    zero, one = format_literal(0.0, real), format_literal(1.0, real)
    x = [f"x[{i}]" for i in range(N)]
    fields = lambda name: _state_fields(name, output)  # noqa: E731
    pack = _assign(x, fields("state"), "  ")
    inputs = nonfinite_sum(elements([("s", 8)]) + x + elements([("ref", 8)]) + _config_values()
                           + ["ts"], indent=12)
    outputs = nonfinite_sum(elements([("u", 2), ("rate", N), ("next", N)]), indent=12)
    nulls = " || ".join(f"({n} == NULL)" for n in ("state", "s", "ref", "config", "u"))
    init = join_lines(
        f"int mk_ext_init_{S}(mk_ext_state_{S} *state, const {T} s[8], {T} q0)", "{",
        "  int code = MK_OK;",
        "  if (state == NULL) {", "    code = MK_ERR_NULL;", "  } else {",
        f"    {T} x[{N}];",
        _assign(fields("state"), [zero] * N, "    "),
        "    if (s == NULL) {", "      code = MK_ERR_NULL;",
        f"    }} else if (!(({nonfinite_sum(elements([('s', 8), ('q0', 0)]), indent=14)})"
        f" >= {zero})) {{",
        "      code = MK_ERR_NONFINITE_INPUT;", "    } else {",
        f"      mk_ext_kernel_init_{S}(s, &q0, x);",
        f"      if (!(({nonfinite_sum(x, indent=16)}) >= {zero})) {{",
        "        code = MK_ERR_NONFINITE_OUTPUT;", "      } else {",
        _assign(fields("state"), x, "        "), "      }", "    }", "  }",
        "  return code;", "}")
    evaluate = join_lines(
        "/* Into scratch buffers: u, the rate and the state after ts; or an error code. */",
        f"static int mk_ext_evaluate_{S}(const mk_ext_state_{S} *state, const {T} s[8], "
        f"const {T} ref[8],",
        f"                             const mk_ext_config_{S} *config, {T} ts, {T} sampled, "
        f"{T} u[2],",
        f"                             {T} rate[{N}], {T} next[{N}])", "{",
        f"  {T} x[{N}];", f"  {T} settings[4];", f"  {T} den = {zero};",
        *([f"  {T} det = {zero};", "  int original = 0;"] if own else []),
        f"  const {T} *eps = config->eps;", "  int code = MK_OK;",
        pack,
        "  settings[0] = config->torque_limit;",
        "  settings[1] = config->antiwindup_residual;",
        "  settings[2] = config->one_sample_delay;",
        "  settings[3] = sampled;",
        f"  if (!(({inputs}) >= {zero})) {{",
        "    code = MK_ERR_NONFINITE_INPUT;",
        f"  }} else if ((eps[0] <= {zero}) && (eps[0] >= {zero}) && (eps[1] <= {zero}) "
        f"&& (eps[1] >= {zero})) {{",
        *(["    original = 1; /* the original law: det D from the kernel */"] if own else [
            f"    {T} eta123 = (s[5] + s[6]) + s[7];",
            f"    if ((eta123 <= MK_SINGULAR_TOL_{U}) && (eta123 >= -MK_SINGULAR_TOL_{U})) {{",
            "      code = MK_ERR_SINGULAR;", "    } else {", "      /* the original law */",
            "    }"]),
        f"  }} else if (!((eps[0] > {zero}) && (eps[1] > {zero}))) {{",
        "    code = MK_ERR_INVALID_EPS;", "  } else {", "    /* the robust law */", "  }",
        "  if (code == MK_OK) {",
        f"    mk_ext_kernel_control_{S}(s, x, ref, config->gains, eps, "
        "config->observer_bandwidth, settings,",
        "                              &ts, u, rate, next, &den" + (", &det);" if own else ");"),
        *([f"    if ((original != 0) && (det <= MK_SINGULAR_TOL_{U}) "
           f"&& (det >= -MK_SINGULAR_TOL_{U})) {{",
           "      code = MK_ERR_SINGULAR;", f"    }} else if ({guard}) {{"] if own
          else [f"    if ({guard}) {{"]),
        "      code = MK_ERR_INPUT_MAP_SINGULAR;",
        f"    }} else if (!(({outputs}) >= {zero})) {{",
        "      code = MK_ERR_NONFINITE_OUTPUT;", "    } else {",
        "      /* MK_OK: every output finite */", "    }", "  }",
        "  return code;", "}")
    step = join_lines(
        f"int mk_ext_step_{S}(mk_ext_state_{S} *state, const {T} s[8], const {T} ref[8],",
        f"                    const mk_ext_config_{S} *config, {T} ts, {T} u[2])", "{",
        "  int code = MK_OK;",
        "  if (u != NULL) {", f"    u[0] = {zero};", f"    u[1] = {zero};", "  }",
        f"  if ({nulls}) {{", "    code = MK_ERR_NULL;", "  } else {",
        f"    {T} uv[2];", f"    {T} rate[{N}];", f"    {T} next[{N}];",
        f"    code = mk_ext_evaluate_{S}(state, s, ref, config, ts, {one}, uv, rate, next);",
        "    if (code == MK_OK) {", "      u[0] = uv[0];", "      u[1] = uv[1];", "    }",
        f"    if ((code == MK_OK) && (ts > {zero})) {{",
        "      /* ts <= 0 leaves the state as it is, every byte */",
        _assign(fields("state"), [f"next[{i}]" for i in range(N)], "      "),
        "    }", "  }", "  return code;", "}")
    rate = join_lines(
        f"int mk_ext_rate_{S}(const mk_ext_state_{S} *state, const {T} s[8], "
        f"const {T} ref[8],",
        f"                    const mk_ext_config_{S} *config, {T} u[2], "
        f"mk_ext_state_{S} *rate)", "{",
        "  int code = MK_OK;",
        "  if (u != NULL) {", f"    u[0] = {zero};", f"    u[1] = {zero};", "  }",
        "  if (rate != NULL) {", _assign(fields("rate"), [zero] * N, "    "), "  }",
        f"  if ({nulls} || (rate == NULL)) {{", "    code = MK_ERR_NULL;", "  } else {",
        f"    {T} uv[2];", f"    {T} rv[{N}];", f"    {T} next[{N}];",
        f"    code = mk_ext_evaluate_{S}(state, s, ref, config, {zero}, {zero}, uv, rv, next);",
        "    if (code == MK_OK) {", "      u[0] = uv[0];", "      u[1] = uv[1];",
        _assign(fields("rate"), [f"rv[{i}]" for i in range(N)], "      "),
        "    }", "  }", "  return code;", "}")
    return "\n/* ---- the extended law ---- */\n\n" + "\n".join([init, evaluate, step, rate])


def _field_slots(output: Output = AXLE):
    slot = 0
    for name, size, _ in state_fields(output):
        for k in range(size):
            yield slot, name if size == 1 else f"{name}[{k}]"
            slot += 1
