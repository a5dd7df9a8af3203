"""The state estimator in the C API (docs/estimation.md): its kernels
(``mkrobot.estimation.filter`` on the robot's model), the header text and the checked
wrappers of ``mk_est_*``, in ``mk_estimator_f32.c`` and ``mk_estimator_f64.c``.

Functions, each precision:

* ``mk_est_init_*(state, pose, counts, acc, config)``: the estimate from a first reading at
  rest;
* ``mk_est_step_*(state, counts, gyro, acc, u, config, ts, s)``: one sample: predict with the
  torque ``u`` that acted over it, correct with the readings; ``s`` the new estimate;
* ``mk_est_predict_*(s, u, ts, ahead)``: ``s`` after one sample of ``ts`` under ``u`` (RK4 of
  the model): called once per command in flight, it gives the state at which a delayed
  command will act.

The contract is ``mk_control``'s: MK_OK with every output finite, or an error code with every
output zero and ``*state`` unchanged (``mk_est_init``: zeroed); ``ts <= 0`` leaves the
state as it is.
"""
from __future__ import annotations

import dataclasses

import casadi as ca

from codegen.emit import Kernel, emit_kernels, format_literal
from codegen.options import EmitOptions
from mkrobot.emission.c_text import elements, join_lines, nonfinite_sum
from mkrobot.estimation import filter as est

SOURCES = ("mk_estimator_f32.c", "mk_estimator_f64.c")
KERNEL_NAMES = ("est_init", "est_step", "est_predict", "est_readings")
#: ``mk_est_config_*``: name, C shape, meaning.
CONFIG_FIELDS = (("gains", "[9][8]", "K: the correction of (phi1, phi2, alpha, eta1, eta2, "
                  "eta3, b_x, b_y, b_z) by the readings' innovations (phi1, phi2, gyro x y z, "
                  "acc x y z) [SI units]"),
                 ("counts_per_turn", "", "N, encoder counts per wheel revolution (> 0)"),
                 ("imu_position", "[3]", "the IMU's position in the body frame from the "
                  "axle's centre [m]"))


def kernels(model) -> list[Kernel]:
    """The estimator's kernels, in :data:`KERNEL_NAMES` order."""
    functions = est.functions(model)
    out = []
    for name in KERNEL_NAMES:
        fn = functions[name]
        outs = list(ca.cse([ca.densify(fn.call(fn.sx_in())[0])]))
        out.append(Kernel(name, ca.Function(name, fn.sx_in(), outs, fn.name_in(),
                                            fn.name_out())))
    return out


def header_text() -> str:
    """The estimator's part of ``mk_controller.h``."""
    lines = ["""
/* ---- the state estimator (docs/estimation.md) ----
 * A constant-gain extended Kalman filter from the wheel encoders and a body IMU, defined in
 * mk_estimator_f32.c and mk_estimator_f64.c (link them only where mk_est_* is called; f32:
 * libm's atan2f, in mk_est_init). Its state, a caller-owned mk_est_state_*, is the estimate s
 * (layout of s above) and the gyro's bias. Per sample:
 *   mk_est_init_*     from a first reading at rest: (x, y) = pose [m], the wheel angles from
 *                     the counts, alpha from the accelerometer, no speed, no bias;
 *   mk_est_step_*     predict by the model over ts [s] with the torque u [N m] that acted
 *                     over it (the clipped command), then correct with the readings:
 *                     counts[2] (whole counts of phi1, phi2: floor(phi N / 2 pi)), gyro[3]
 *                     [rad/s] and acc[3] [m/s^2] in the body frame (x forward, y toward
 *                     wheel 1, z up at alpha = 0); s[8] = the new estimate;
 *   mk_est_predict_*  ahead = s after one sample of ts under the held torque u (RK4 of the
 *                     model): a command that acts K samples late is computed at the state
 *                     predicted through the K commands in flight;
 *   mk_est_readings_* the IMU's readings gyro[3], acc[3] that the model predicts at s with
 *                     the torque u acting (no bias, no noise): a self-test, or a simulated
 *                     IMU.
 * Errors as for mk_control (NULL, a non-finite input (every member of *state and *config),
 * MK_ERR_INVALID_CONFIG for counts_per_turn <= 0, overflow): every output zero and *state
 * unchanged (mk_est_init: zeroed); ts <= 0 leaves the state as it is (s = its estimate).
 * The gains come from mkrobot (mkrobot.estimation.design) for a sensor description and a
 * sample time: mkrobot generate --sensors F.toml --sample-time TS writes them below.
 */
#define MK_EST_STATE_SIZE 11
"""]
    for precision, real in (("f64", "double"), ("f32", "float")):
        lines.append(f"typedef struct mk_est_state_{precision} {{\n"
                     f"  {real} s[8]; /* the estimated state (layout of s) */\n"
                     f"  {real} gyro_bias[3]; /* the gyro's estimated bias, body axes "
                     "[rad/s] */\n"
                     f"}} mk_est_state_{precision};\n")
        fields = "".join(f"  {real} {name}{shape}; /* {doc} */\n"
                         for name, shape, doc in CONFIG_FIELDS)
        lines.append(f"typedef struct mk_est_config_{precision} {{\n{fields}"
                     f"}} mk_est_config_{precision};\n")
    for precision, real in (("f64", "double"), ("f32", "float")):
        st, cf = f"mk_est_state_{precision}", f"mk_est_config_{precision}"
        lines.append(
            f"int mk_est_init_{precision}({st} *state, const {real} pose[2], "
            f"const {real} counts[2],\n"
            f"                    const {real} acc[3], const {cf} *config);\n"
            f"int mk_est_step_{precision}({st} *state, const {real} counts[2], "
            f"const {real} gyro[3],\n"
            f"                    const {real} acc[3], const {real} u[2], const {cf} *config, "
            f"{real} ts,\n"
            f"                    {real} s[8]);\n"
            f"int mk_est_predict_{precision}(const {real} s[8], const {real} u[2], {real} ts, "
            f"{real} ahead[8]);\n"
            f"int mk_est_readings_{precision}(const {real} s[8], const {real} u[2], "
            f"const {cf} *config,\n"
            f"                        {real} gyro[3], {real} acc[3]);\n")
    return "\n".join(lines)


def design_text(design) -> str:
    """A designed estimator's configuration as initializers ``MK_EST_CONFIG_F64`` and
    ``_F32`` of ``mk_est_config_*`` (for ``generate --sensors``)."""
    out = [f"/* The estimator designed for the sensor description, sampled every "
           f"{design.sample_time:g} s: an initializer of mk_est_config_*. */\n"]
    rows = len(est.CORRECTED)
    for precision in ("f64", "f32"):
        real = EmitOptions(precision).real
        lit = lambda v: format_literal(v, real)  # noqa: E731
        K = design.gains
        body = ", ".join("{" + ", ".join(lit(K[8 * i + j]) for j in range(8)) + "}"
                         for i in range(rows))
        out.append(f"#define MK_EST_CONFIG_{precision.upper()} {{{{{body}}}, "
                   f"{lit(design.config[0])}, {{{', '.join(lit(v) for v in design.config[1:])}}}}}\n")
    return "".join(out)


def _config_values() -> list[str]:
    values = [f"config->gains[{i}][{j}]" for i in range(9) for j in range(8)]
    return values + ["config->counts_per_turn"] + [f"config->imu_position[{i}]"
                                                   for i in range(3)]


def _assign(targets, values, indent) -> list[str]:
    return [f"{indent}{t} = {v};" for t, v in zip(targets, values)]


def _state_values(name: str) -> list[str]:
    return [f"{name}->s[{i}]" for i in range(8)] + [f"{name}->gyro_bias[{i}]" for i in range(3)]


def wrappers_text(precision: str) -> str:
    """The ``mk_est_*`` functions of one precision (single exit, no loops)."""
    real = EmitOptions(precision).real
    T, S, N = real.c_type, precision, est.STATE_SIZE
    zero = format_literal(0.0, real)
    config = "\n".join(f"  cfg[{i}] = config->{'counts_per_turn' if i == 0 else f'imu_position[{i - 1}]'};"
                       for i in range(4))
    gains = "\n".join(f"  gains[{8 * i + j}] = config->gains[{i}][{j}];"
                      for i in range(9) for j in range(8))
    unpack = ("static void mk_est_unpack_" + S + f"(const mk_est_config_{S} *config, {T} gains[72], "
              f"{T} cfg[4])\n{{\n{gains}\n{config}\n}}\n")
    init = join_lines(
        f"int mk_est_init_{S}(mk_est_state_{S} *state, const {T} pose[2], const {T} counts[2],",
        f"                    const {T} acc[3], const mk_est_config_{S} *config)", "{",
        "  int code = MK_OK;",
        "  if (state == NULL) {", "    code = MK_ERR_NULL;", "  } else {",
        f"    {T} x[{N}];", f"    {T} gains[72];", f"    {T} cfg[4];",
        _assign(_state_values("state"), [zero] * N, "    "),
        "    if ((pose == NULL) || (counts == NULL) || (acc == NULL) || (config == NULL)) {",
        "      code = MK_ERR_NULL;",
        f"    }} else if (!(({nonfinite_sum(elements([('pose', 2), ('counts', 2), ('acc', 3)]) + _config_values(), indent=14)}) >= {zero})) {{",
        "      code = MK_ERR_NONFINITE_INPUT;",
        f"    }} else if (!(config->counts_per_turn > {zero})) {{",
        "      code = MK_ERR_INVALID_CONFIG;", "    } else {",
        f"      mk_est_unpack_{S}(config, gains, cfg);",
        f"      mk_est_kernel_est_init_{S}(pose, counts, acc, cfg, x);",
        f"      if (!(({nonfinite_sum([f'x[{i}]' for i in range(N)], indent=16)}) >= {zero})) {{",
        "        code = MK_ERR_NONFINITE_OUTPUT;", "      } else {",
        _assign(_state_values("state"), [f"x[{i}]" for i in range(N)], "        "),
        "      }", "    }", "  }", "  return code;", "}")
    step = join_lines(
        f"int mk_est_step_{S}(mk_est_state_{S} *state, const {T} counts[2], const {T} gyro[3],",
        f"                    const {T} acc[3], const {T} u[2], const mk_est_config_{S} *config, "
        f"{T} ts,", f"                    {T} s[8])", "{",
        "  int code = MK_OK;",
        "  if (s != NULL) {", _assign([f"s[{i}]" for i in range(8)], [zero] * 8, "    "), "  }",
        "  if ((state == NULL) || (counts == NULL) || (gyro == NULL) || (acc == NULL) "
        "|| (u == NULL)",
        "      || (config == NULL) || (s == NULL)) {", "    code = MK_ERR_NULL;",
        f"  }} else if (!(({nonfinite_sum(_state_values('state') + elements([('counts', 2), ('gyro', 3), ('acc', 3), ('u', 2)]) + _config_values() + ['ts'], indent=12)}) >= {zero})) {{",
        "    code = MK_ERR_NONFINITE_INPUT;",
        f"  }} else if (!(config->counts_per_turn > {zero})) {{",
        "    code = MK_ERR_INVALID_CONFIG;",
        f"  }} else if (!(ts > {zero})) {{",
        "    /* ts <= 0: the state as it is */",
        _assign([f"s[{i}]" for i in range(8)], [f"state->s[{i}]" for i in range(8)], "    "),
        "  } else {",
        f"    {T} x[{N}];", f"    {T} next[{N}];", f"    {T} gains[72];", f"    {T} cfg[4];",
        _assign([f"x[{i}]" for i in range(N)], _state_values("state"), "    "),
        f"    mk_est_unpack_{S}(config, gains, cfg);",
        f"    mk_est_kernel_est_step_{S}(x, counts, gyro, acc, u, &ts, gains, cfg, next);",
        f"    if (!(({nonfinite_sum([f'next[{i}]' for i in range(N)], indent=14)}) >= {zero})) {{",
        "      code = MK_ERR_NONFINITE_OUTPUT;", "    } else {",
        _assign(_state_values("state"), [f"next[{i}]" for i in range(N)], "      "),
        _assign([f"s[{i}]" for i in range(8)], [f"next[{i}]" for i in range(8)], "      "),
        "    }", "  }", "  return code;", "}")
    predict = join_lines(
        f"int mk_est_predict_{S}(const {T} s[8], const {T} u[2], {T} ts, {T} ahead[8])", "{",
        "  int code = MK_OK;",
        "  if (ahead != NULL) {", _assign([f"ahead[{i}]" for i in range(8)], [zero] * 8, "    "),
        "  }",
        "  if ((s == NULL) || (u == NULL) || (ahead == NULL)) {", "    code = MK_ERR_NULL;",
        f"  }} else if (!(({nonfinite_sum(elements([('s', 8), ('u', 2)]) + ['ts'], indent=12)}) >= {zero})) {{",
        "    code = MK_ERR_NONFINITE_INPUT;", "  } else {",
        f"    {T} next[8];",
        f"    mk_est_kernel_est_predict_{S}(s, u, &ts, next);",
        f"    if (!(({nonfinite_sum([f'next[{i}]' for i in range(8)], indent=14)}) >= {zero})) {{",
        "      code = MK_ERR_NONFINITE_OUTPUT;", "    } else {",
        _assign([f"ahead[{i}]" for i in range(8)], [f"next[{i}]" for i in range(8)], "      "),
        "    }", "  }", "  return code;", "}")
    readings = join_lines(
        f"int mk_est_readings_{S}(const {T} s[8], const {T} u[2], const mk_est_config_{S} *config,",
        f"                        {T} gyro[3], {T} acc[3])", "{",
        "  int code = MK_OK;",
        "  if (gyro != NULL) {", _assign([f"gyro[{i}]" for i in range(3)], [zero] * 3, "    "), "  }",
        "  if (acc != NULL) {", _assign([f"acc[{i}]" for i in range(3)], [zero] * 3, "    "), "  }",
        "  if ((s == NULL) || (u == NULL) || (config == NULL) || (gyro == NULL) || (acc == NULL)) {",
        "    code = MK_ERR_NULL;",
        f"  }} else if (!(({nonfinite_sum(elements([('s', 8), ('u', 2)]) + _config_values(), indent=12)}) >= {zero})) {{",
        "    code = MK_ERR_NONFINITE_INPUT;",
        f"  }} else if (!(config->counts_per_turn > {zero})) {{",
        "    code = MK_ERR_INVALID_CONFIG;", "  } else {",
        f"    {T} imu[6];", f"    {T} gains[72];", f"    {T} cfg[4];",
        f"    mk_est_unpack_{S}(config, gains, cfg);",
        f"    mk_est_kernel_est_readings_{S}(s, u, cfg, imu);",
        f"    if (!(({nonfinite_sum([f'imu[{i}]' for i in range(6)], indent=14)}) >= {zero})) {{",
        "      code = MK_ERR_NONFINITE_OUTPUT;", "    } else {",
        _assign([f"gyro[{i}]" for i in range(3)], [f"imu[{i}]" for i in range(3)], "      "),
        _assign([f"acc[{i}]" for i in range(3)], [f"imu[{3 + i}]" for i in range(3)], "      "),
        "    }", "  }", "  return code;", "}")
    return "\n/* ---- the state estimator ---- */\n\n" + "\n".join([unpack, init, step, predict,
                                                                 readings])


def source(model, precision: str, preamble) -> str:
    """The text of ``mk_estimator_<precision>.c``; ``preamble(kernels, options, what)`` gives
    the file's banner and includes (``capi``)."""
    from mkrobot.emission.capi import emit_options

    options = dataclasses.replace(emit_options(precision), prefix="mk_est_kernel_")
    suffixed = [Kernel(f"{k.name}_{precision}", k.function) for k in kernels(model)]
    what = ("float (single-precision FPU; float arithmetic only; libm's atan2f)"
            if precision == "f32" else "double (libm)")
    return (preamble(suffixed, options, what)
            + "/* The state estimator (docs/estimation.md), beside the controller of\n"
              f" * mk_controller_{precision}.c. */\n\n"
            + emit_kernels(suffixed, options) + wrappers_text(precision))


__all__ = ["SOURCES", "KERNEL_NAMES", "kernels", "header_text", "design_text", "source",
           "wrappers_text"]
