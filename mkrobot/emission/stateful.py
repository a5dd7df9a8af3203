"""The C API of an output with controller states of its own (``mkrobot.outputs``: the body
point's ``xi``): a caller-owned ``mk_controller_state_*`` holding ``q`` and ``xi``, as the
extended law's ``mk_ext_state_*`` holds its state.

Functions, each precision (``capi`` emits the kernels and ``mk_dynamics_*`` as for the axle):

* ``mk_controller_init_*(state, s, q0)``: ``q = q0``, ``xi`` = the output's start from s;
* ``mk_controller_decoupling_*(state, s, g, D)``: ``y''' = g + D v``;
* ``mk_controller_rate_*(state, s, ref, gains, eps, u, rate)``: the torque and the state's
  time derivative (``q' = v1``, ``xi'``);
* ``mk_controller_step_*(state, s, ref, gains, eps, ts, u)``: the torque, and the state
  advanced by Euler over the sample time ``ts`` [s] (``ts <= 0``: left as it is).

The contract is ``mk_control``'s: MK_OK with every output finite, or an error code with every
output zero and ``*state`` unchanged; the original law's ``MK_ERR_SINGULAR`` compares the
kernels' ``det D`` (``exports``) with ``MK_SINGULAR_TOL``.
"""
from __future__ import annotations

from codegen.emit import format_literal, non_finite_propagation
from codegen.options import EmitOptions
from mkrobot.emission.c_text import elements, join_lines, nonfinite_sum
from mkrobot.emission.exports import INIT_KERNEL

#: The macro a header of such an output defines (the C loop selects its calls by it).
STATE_MACRO = "MK_CONTROLLER_STATE_SIZE"
#: Kernel outputs the wrappers compare rather than check for finiteness.
_GUARD_OUTPUTS = {"input_map_den", "det"}


def _state_values(name: str, size: int) -> list[str]:
    return [f"{name}->q"] + [f"{name}->xi[{k}]" for k in range(size - 1)]


def header_text(output, gains=None,
                precisions=(("f64", "double"), ("f32", "float"))) -> str:
    """The state struct, the documentation and the prototypes of the header; with ``gains``
    (a :class:`~mkrobot.params.Gains`), the design's gains as initializers
    ``MK_DESIGN_GAINS_F64`` and ``_F32``."""
    n = 1 + len(output.state_names)
    lines = [f"""
/*
 * The tracked output is {output.name} (docs/outputs.md): y = xi, the controller's own
 * state beside q. The controller's state is a caller-owned mk_controller_state_*:
 *   q       extra state of dynamic linearization, q' = v1 [m/s^2]
 *   xi[2]   the tracked point y [m]: xi' = sig e + kappa (P^ - xi) (below)
 *   mk_controller_init_*        q = q0 and xi = P^ of the measured s;
 *   mk_controller_decoupling_*  g[2], D[4] (row-major) of y''' = g + D v;
 *   mk_controller_rate_*        the torque u and the state's time derivative *rate;
 *   mk_controller_step_*        u, and the state advanced by Euler over the sample time ts
 *                               [s] (u held until the next step); ts <= 0 leaves it as it is.
 * Layouts and units of s, ref, gains, eps, u as above; the regulator acts on y = xi.
 * Errors as for mk_control (precedence NULL, non-finite input (every member of *state
 * too), eps, D singular, input map, overflow): on any error every output (u, *rate, g, D)
 * is zero and *state is unchanged (mk_controller_init: zeroed). The original law's
 * MK_ERR_SINGULAR: |det D| <= MK_SINGULAR_TOL with det D = sig - kappa rho alpha [m/s].
 */
#define {STATE_MACRO} {n}
"""]
    if gains is not None:
        lines.append(_design_text(gains, [p for p, _ in precisions]))
    for precision, real in precisions:
        name = f"mk_controller_state_{precision}"
        lines.append(f"typedef struct {name} {{\n"
                     f"  {real} q; /* extra state of dynamic linearization, q' = v1 [m/s^2] */\n"
                     f"  {real} xi[{n - 1}]; /* the tracked point: y = xi [m] */\n"
                     f"}} {name};\n")
    for precision, real in precisions:
        st = f"mk_controller_state_{precision}"
        lines.append(
            f"int mk_controller_init_{precision}({st} *state, const {real} s[8], {real} q0);\n"
            f"int mk_controller_decoupling_{precision}(const {st} *state, const {real} s[8], "
            f"{real} g[2],\n"
            f"                                 {real} D[4]);\n"
            f"int mk_controller_rate_{precision}(const {st} *state, const {real} s[8], "
            f"const {real} ref[8],\n"
            f"                           const {real} gains[6], const {real} eps[2], "
            f"{real} u[2], {st} *rate);\n"
            f"int mk_controller_step_{precision}({st} *state, const {real} s[8], "
            f"const {real} ref[8],\n"
            f"                           const {real} gains[6], const {real} eps[2], "
            f"{real} ts, {real} u[2]);\n"
            f"int mk_dynamics_{precision}(const {real} s[8], const {real} u[2], "
            f"{real} sdot[8]);\n")
    return "\n".join(lines)


#: How the wrappers name each kernel input's values: ``xi`` and ``q`` are in ``c``.
_ARGUMENT = {"s": "s[{}]", "xi": "c[{}]", "q": "c[0]", "ref": "ref[{}]", "gains": "gains[{}]",
             "eps": "eps[{}]"}


def _design_text(gains, precisions) -> str:
    """The design's gains, and the extended law's configuration by ``mkrobot simulate
    --integral --observer``'s rule, as initializers (``MK_DESIGN_*``)."""
    from mkrobot.control import extended

    values = gains.as_tuple()
    cubics = [values[3 * i:3 * i + 3] for i in range(2)]
    ext = [k for c in cubics for k in extended.integral_gains(c, extended.default_integral_pole(c))]
    bandwidth = [extended.default_bandwidth(ext[4 * i:4 * i + 4]) for i in range(2)]

    def init(name, numbers):
        return "".join(f"#define {name}_{p.upper()} {{"
                       + ", ".join(format_literal(v, EmitOptions(p).real) for v in numbers)
                       + "}\n" for p in precisions)

    return ("/* The regulator's gains of this output's design (docs/outputs.md), an initializer "
            "of gains[6];\n * the extended law's of the same design by mkrobot simulate "
            "--integral --observer's rule:\n * mk_ext_config gains[8] (the cubic times (s + "
            "its slowest decay rate)) and observer_bandwidth[2]\n * (4 x the fastest error "
            "pole). */\n" + init("MK_DESIGN_GAINS", values) + init("MK_DESIGN_EXT_GAINS", ext)
            + init("MK_DESIGN_OBSERVER_BANDWIDTH", bandwidth))


def _unproven(kernels) -> list[str]:
    """The inputs that ``kernels`` do not provably carry to a checked output when non-finite
    (codegen's ``non_finite_propagation``), as the wrappers name them: checked by the fast
    path itself."""
    terms = []
    for kernel in kernels:
        fn = kernel.function
        checked = [i for i in range(fn.n_out()) if fn.name_out(i) not in _GUARD_OUTPUTS]
        for i, flags in enumerate(non_finite_propagation(fn, checked)):
            name = fn.name_in(i)
            for index, propagates in enumerate(flags):
                ref = _ARGUMENT[name].format(index + 1 if name == "xi" else index)
                if not propagates and ref not in terms:
                    terms.append(ref)
    return terms


def _classify(inputs: list[str], outputs: list[str], zero: str) -> list[str]:
    return ["  if ((code != MK_OK) && (code != MK_ERR_NULL)) {",
            f"    if (!(({nonfinite_sum(inputs)}) >= {zero})) {{",
            "      code = MK_ERR_NONFINITE_INPUT;",
            f"    }} else if ((code == MK_ERR_NONFINITE_OUTPUT) && (({nonfinite_sum(outputs)}) "
            f">= {zero})) {{",
            "      code = MK_OK; /* a sum of finite outputs overflowed */",
            "    } else {", "      /* code stands */", "    }", "  }"]


def wrappers_text(output, precision: str, by_name: dict, guard: str) -> str:
    """The ``mk_controller_*`` and ``mk_dynamics_*`` functions of one precision (single exit,
    no loops). ``by_name``: the kernels; ``guard``: the input map's refusal in ``den`` and
    ``c[0]`` (``capi.guard_condition``)."""
    real = EmitOptions(precision).real
    T, S, U = real.c_type, precision, precision.upper()
    zero = format_literal(0.0, real)
    n = 1 + len(output.state_names)
    st = f"mk_controller_state_{S}"
    c = [f"c[{k}]" for k in range(n)]
    state_in = _state_values("state", n)

    def pack(indent):
        return [f"{indent}{t} = {v};" for t, v in zip(c, state_in)]

    singular = (f"    if ((original != 0) && (det <= MK_SINGULAR_TOL_{U}) "
                f"&& (det >= -MK_SINGULAR_TOL_{U})) {{")

    init = join_lines(
        f"int mk_controller_init_{S}({st} *state, const {T} s[8], {T} q0)", "{",
        "  int code = MK_OK;",
        "  if (state == NULL) {", "    code = MK_ERR_NULL;", "  } else {",
        f"    {T} c[{STATE_MACRO}];",
        [f"    {t} = {zero};" for t in state_in],
        "    if (s == NULL) {", "      code = MK_ERR_NULL;",
        f"    }} else if (!(({nonfinite_sum(elements([('s', 8), ('q0', 0)]), indent=14)})"
        f" >= {zero})) {{",
        "      code = MK_ERR_NONFINITE_INPUT;", "    } else {",
        f"      mk_kernel_{INIT_KERNEL}_{S}(s, &q0, c);",
        f"      if (!(({nonfinite_sum(c, indent=16)}) >= {zero})) {{",
        "        code = MK_ERR_NONFINITE_OUTPUT;", "      } else {",
        [f"        {t} = {v};" for t, v in zip(state_in, c)], "      }", "    }", "  }",
        "  return code;", "}")

    dec_out = elements([("g", 2), ("D", 4)])
    dec_unproven = _unproven([by_name["decoupling"]])
    decoupling = join_lines(
        f"int mk_controller_decoupling_{S}(const {st} *state, const {T} s[8], {T} g[2], "
        f"{T} D[4])", "{",
        f"  {T} den = {zero};", f"  {T} det = {zero};", f"  {T} c[{STATE_MACRO}];", "  int code = MK_OK;",
        "  if ((state == NULL) || (s == NULL) || (g == NULL) || (D == NULL)) {",
        "    code = MK_ERR_NULL;", "  } else {", f"    {T} acc;", pack("    "),
        f"    mk_kernel_decoupling_{S}(s, &c[1], &c[0], g, D, &den, &det);",
        f"    acc = {' + '.join(dec_out + [f'({v} - {v})' for v in dec_unproven])};",
        f"    if ({guard}) {{", "      code = MK_ERR_INPUT_MAP_SINGULAR;",
        f"    }} else if (!((acc - acc) >= {zero})) {{", "      code = MK_ERR_NONFINITE_OUTPUT;",
        "    } else {", "      /* MK_OK: every output finite */", "    }", "  }",
        _classify(elements([("s", 8)]) + state_in, dec_out, zero),
        "  if (code != MK_OK) {",
        "    if (g != NULL) {", [f"      {v} = {zero};" for v in elements([("g", 2)])], "    }",
        "    if (D != NULL) {", [f"      {v} = {zero};" for v in elements([("D", 4)])], "    }",
        "  }", "  return code;", "}")

    rate_out = ["uv[0]", "uv[1]"] + [f"cdot[{k}]" for k in range(n)]
    ctl_unproven = _unproven([by_name["control_original"], by_name["control_robust"]])
    evaluate = join_lines(
        "/* Into scratch buffers: the torque and the rate of the state; or an error code. */",
        f"static int mk_controller_evaluate_{S}(const {st} *state, const {T} s[8], "
        f"const {T} ref[8],",
        f"                                 const {T} gains[6], const {T} eps[2], {T} uv[2],"
        f" {T} cdot[{STATE_MACRO}])", "{",
        f"  {T} den = {zero};", f"  {T} det = {zero};", f"  {T} c[{STATE_MACRO}];", "  int original = 0;",
        "  int code = MK_OK;", pack("  "),
        f"  if ((eps[0] > {zero}) && (eps[1] > {zero})) {{",
        f"    mk_kernel_control_robust_{S}(s, &c[1], &c[0], ref, gains, eps, uv, &cdot[0], "
        "&cdot[1], &den, &det);",
        f"  }} else if ((eps[0] <= {zero}) && (eps[0] >= {zero}) && (eps[1] <= {zero}) "
        f"&& (eps[1] >= {zero})) {{",
        "    original = 1;",
        f"    mk_kernel_control_original_{S}(s, &c[1], &c[0], ref, gains, uv, &cdot[0], "
        "&cdot[1], &den, &det);",
        "  } else {", "    code = MK_ERR_INVALID_EPS;", "  }",
        "  if (code == MK_OK) {", f"    {T} acc;",
        f"    acc = {' + '.join(rate_out + [f'({v} - {v})' for v in ctl_unproven])};",
        singular, "      code = MK_ERR_SINGULAR;",
        f"    }} else if ({guard}) {{", "      code = MK_ERR_INPUT_MAP_SINGULAR;",
        f"    }} else if (!((acc - acc) >= {zero})) {{", "      code = MK_ERR_NONFINITE_OUTPUT;",
        "    } else {", "      /* MK_OK: every output finite */", "    }", "  }",
        _classify(elements([("s", 8)]) + state_in
                  + elements([("ref", 8), ("gains", 6), ("eps", 2)]), rate_out, zero),
        "  return code;", "}")

    nulls = ("(state == NULL) || (s == NULL) || (ref == NULL) || (gains == NULL) || "
             "(eps == NULL) || (u == NULL)")
    rate_fields = _state_values("rate", n)
    rate = join_lines(
        f"int mk_controller_rate_{S}(const {st} *state, const {T} s[8], const {T} ref[8],",
        f"                           const {T} gains[6], const {T} eps[2], {T} u[2], "
        f"{st} *rate)", "{",
        "  int code = MK_OK;",
        "  if (u != NULL) {", f"    u[0] = {zero};", f"    u[1] = {zero};", "  }",
        "  if (rate != NULL) {", [f"    {t} = {zero};" for t in rate_fields], "  }",
        f"  if ({nulls} || (rate == NULL)) {{", "    code = MK_ERR_NULL;", "  } else {",
        f"    {T} uv[2];", f"    {T} cdot[{STATE_MACRO}];",
        f"    code = mk_controller_evaluate_{S}(state, s, ref, gains, eps, uv, cdot);",
        "    if (code == MK_OK) {", "      u[0] = uv[0];", "      u[1] = uv[1];",
        [f"      {t} = cdot[{k}];" for k, t in enumerate(rate_fields)],
        "    }", "  }", "  return code;", "}")

    step = join_lines(
        f"int mk_controller_step_{S}({st} *state, const {T} s[8], const {T} ref[8],",
        f"                           const {T} gains[6], const {T} eps[2], {T} ts, {T} u[2])",
        "{", "  int code = MK_OK;",
        "  if (u != NULL) {", f"    u[0] = {zero};", f"    u[1] = {zero};", "  }",
        f"  if ({nulls}) {{", "    code = MK_ERR_NULL;",
        f"  }} else if (!((ts - ts) >= {zero})) {{",
        "    code = MK_ERR_NONFINITE_INPUT;", "  } else {",
        f"    {T} uv[2];", f"    {T} cdot[{STATE_MACRO}];", f"    {T} next[{STATE_MACRO}];",
        f"    code = mk_controller_evaluate_{S}(state, s, ref, gains, eps, uv, cdot);",
        "    if (code == MK_OK) {",
        [f"      next[{k}] = (ts > {zero}) ? ({v} + (ts * cdot[{k}])) : {v};"
         for k, v in enumerate(state_in)],
        f"      if (!(({nonfinite_sum([f'next[{k}]' for k in range(n)], indent=16)}) "
        f">= {zero})) {{",
        "        code = MK_ERR_NONFINITE_OUTPUT;", "      } else {",
        "        u[0] = uv[0];", "        u[1] = uv[1];",
        [f"        {t} = next[{k}];" for k, t in enumerate(state_in)], "      }",
        "    }", "  }", "  return code;", "}")
    return "\n" + "\n".join([init, decoupling, evaluate, rate, step])
