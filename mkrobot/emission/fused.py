"""The fused simulation kernels: controller and plant at one state in one expression graph,
and one RK4 step of them in one emitted function, for the closed loop's continuous mode
(``runtime/csrc/mk_sim.c``).

In every RK4 stage the loop needs the controller's torque at the stage's state and the
plant's rate under that torque. The fused stage (:func:`fused_functions`) computes both from
one expression graph, built from the exported kernels themselves (``exports.
exported_kernels``: the controller kernel of the law, then the dynamics kernel, or the plant
family's kernel, applied to the clipped torque), so common subexpressions are shared by
``cse``: with the controller's own model as the plant, the trigonometry, M's blocks and
reciprocals and N; with another plant (parameters as inputs), the trigonometry of the swing
angle. The emitted kernel is one classical RK4 step of the fused stage (the loop's own
scheme: stages at t, t + h/2, t + h/2, t + h), so the loop calls one function per step.
Its wrapper returns 0, or MK_FUSED_SEPARATE where the separate path (``mk_control_f64``
then the plant, stage by stage) must decide the step: an error, the input-map guard, a
singular D of the original law, a non-finite value (each stage's torque is checked before
it is clipped, as ``mk_control_f64`` checks it). What it covers: continuous mode (the
controller sees the plant's state: no noise, no quantization, no delay), the f64
controller, the original and robust laws, both plants. Everything else keeps the separate
path. (The fused program and ``mk_control_f64`` are different straight-line programs: for
states far beyond any divergence limit, e.g. eta = 3e8 m/s, an intermediate value of one can
overflow where the other's does not, so the two can still disagree there.)

Files: ``mk_fused_f64.c`` and ``mk_fused.h`` in the generated folder (host simulation only;
not part of the firmware C API, not built by its CMake and Make fragments).
"""
from __future__ import annotations

from dataclasses import replace

import casadi as ca

from codegen.emit import Kernel, emit_kernels, format_literal, includes, non_finite_propagation
from mkrobot.emission.capi import FAST_MATH_GUARD, banner, emit_options
from mkrobot.emission.capi import HEADER as API_HEADER
from mkrobot.emission.exports import exported_kernels
from mkrobot.model import STATE_SIZE, MKModel
from mkrobot.outputs.tracked import AXLE, Output
from mkrobot.simulation.plant import DISTURBANCE_NAMES, PAPER_FAMILY, description_family

SOURCE = "mk_fused_f64.c"
HEADER = "mk_fused.h"
#: The wrapper's answer where the separate path must decide.
SEPARATE = 1
_LAWS = ("robust", "original")


def _clip(u, limit):
    """``u`` clipped to ``[-limit, limit]`` elementwise, as the loop's ``clip`` does (NaN
    stays NaN; ``limit`` may be +inf)."""
    return ca.vertcat(*[ca.if_else(u[i] > limit, limit, ca.if_else(u[i] < -limit, -limit, u[i]))
                        for i in range(u.numel())])


def plant_family(model: MKModel):
    """``(family, tag)`` of the fused kernels' second plant: the paper's printed family for the
    printed model (tag ``paper``), the description's own family (its quantities as parameters,
    tag ``family``) for a model derived from one: the plant a study perturbs."""
    if isinstance(model, MKModel):
        return PAPER_FAMILY, "paper"
    return description_family(model.robot), "family"


def size(output: Output = AXLE) -> int:
    """Entries of the fused kernels' ``z``: s, q and the output's own states."""
    return STATE_SIZE + 1 + len(output.state_names)


def fused_functions(model: MKModel, output: Output = AXLE) -> dict[str, ca.Function]:
    """The fused Functions by name ``{law}`` (the controller's model as the plant) and
    ``{law}_paper`` (the paper family's plant, parameters ``p`` and disturbance ``w`` as
    inputs): ``(z[n], ref[8], gains[6], [eps[2],] limit[, p, w]) -> (dz[n], u[2], den,
    [det,] command[2])`` with ``z = (s, q, xi)`` (``n = 9`` for the axle), ``det = det D``
    (an output with states of its own; ``eta123`` for the axle), ``u`` the clipped torque the
    plant gets and ``command`` the controller's torque before the clip (checked for
    finiteness as ``mk_control_f64`` checks it)."""
    kernels = {k.name: k.function for k in exported_kernels(model, output=output)}
    family, tag = plant_family(model)
    plant = family.function()
    z, ref = ca.SX.sym("z", size(output)), ca.SX.sym("ref", 8)
    gains, eps, limit = ca.SX.sym("gains", 6), ca.SX.sym("eps", 2), ca.SX.sym("limit")
    p = ca.SX.sym("p", len(family.parameter_names))
    w = ca.SX.sym("w", len(DISTURBANCE_NAMES))
    s, q, xi = z[:STATE_SIZE], z[STATE_SIZE], z[STATE_SIZE + 1:]
    own = xi.numel() > 0
    result = {}
    for law in _LAWS:
        control = kernels[f"control_{law}"]
        args = [s, *([xi] if own else []), q, ref, gains] + ([eps] if law == "robust" else [])
        if own:
            u_cmd, qdot, xidot, den, det = control(*args)
            guards, guard_names = [den, det], ["den", "det"]
        else:
            (u_cmd, qdot, den), xidot = control(*args), ca.SX(0, 1)
            guards, guard_names = [den], ["den"]
        u = _clip(u_cmd, limit)
        inputs = [z, ref, gains] + ([eps] if law == "robust" else []) + [limit]
        names = ["z", "ref", "gains"] + (["eps"] if law == "robust" else []) + ["limit"]
        for suffix, sdot, extra, extra_names in (
                ("", kernels["dynamics"](s, u), [], []),
                (f"_{tag}", plant(s, u, p, w), [p, w], ["p", "w"])):
            outs = [ca.densify(o) for o in (ca.vertcat(sdot, qdot, xidot), u, *guards, u_cmd)]
            result[law + suffix] = ca.Function(
                law + suffix, inputs + extra, list(ca.cse(outs)), names + extra_names,
                ["dz", "u", *guard_names, "command"])
    return result


def step_functions(model: MKModel, output: Output = AXLE) -> dict[str, ca.Function]:
    """One RK4 step of each fused stage (names as :func:`fused_functions`):
    ``(z[n], refs[24], gains[6], [eps[2],] limit, h[, p, w[9]]) -> (z_next[n], u0[2],
    guard[20])``; ``refs`` = ref at t, t + h/2, t + h; ``w`` = the disturbance at the same
    three times; ``u0`` the torque applied at the step's start; ``guard`` = (den, q, det D,
    command[2]) of each stage, for the wrapper's checks (the command before the clip: a
    torque that overflows is an error there as in ``mk_control_f64``, not the limit)."""
    stages = fused_functions(model, output)
    n = size(output)
    family, tag = plant_family(model)
    result = {}
    for name, stage in stages.items():
        law_inputs = stage.n_in() - (2 if name.endswith(f"_{tag}") else 0)
        z, refs, h = ca.SX.sym("z", n), ca.SX.sym("refs", 24), ca.SX.sym("h")
        fixed = [ca.SX.sym(stage.name_in(i), stage.nnz_in(i)) for i in range(2, law_inputs)]
        paper = name.endswith(f"_{tag}")
        p = ca.SX.sym("p", len(family.parameter_names)) if paper else None
        w = ca.SX.sym("w", 3 * len(DISTURBANCE_NAMES)) if paper else None

        def f(zi, k):
            extra = [p, w[3 * min(k, 2):3 * min(k, 2) + 3]] if paper else []
            dz, u, den, *rest = stage(zi, refs[8 * min(k, 2):8 * min(k, 2) + 8], *fixed,
                                      *extra)
            det = rest[0] if len(rest) == 2 else ca.sum1(zi[5:8])
            return dz, u, ca.vertcat(den, zi[8], det, rest[-1])

        half = 0.5 * h
        k1, u0, g1 = f(z, 0)
        k2, _, g2 = f(z + half * k1, 1)
        k3, _, g3 = f(z + half * k2, 1)
        k4, _, g4 = f(z + h * k3, 2)
        z_next = z + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        inputs = [z, refs, *fixed, h] + ([p, w] if paper else [])
        names = ["z", "refs", *[stage.name_in(i) for i in range(2, law_inputs)], "h"]
        names += ["p", "w"] if paper else []
        outs = [ca.densify(o) for o in (z_next, u0, ca.vertcat(g1, g2, g3, g4))]
        result[name] = ca.Function(f"step_{name}", inputs, list(ca.cse(outs)), names,
                                   ["z_next", "u0", "guard"])
    return result


def fused_kernels(model: MKModel, output: Output = AXLE) -> list[Kernel]:
    """The emitted kernels (RK4 steps of the fused stages), in a fixed order."""
    functions = step_functions(model, output)
    return [Kernel(f"step_{name}", functions[name]) for name in
            ("robust", "original", f"robust_{plant_family(model)[1]}",
             f"original_{plant_family(model)[1]}")]


def header(output: Output = AXLE, model: MKModel = MKModel()) -> str:
    """The text of ``mk_fused.h``."""
    n = size(output)
    family, tag = plant_family(model)
    k = len(family.parameter_names)
    if tag == "paper":
        which = ("The paper family's plant: p[MK_FUSED_PAPER_PARAMS] its parameters",
                 "#define MK_FUSED_PAPER_PARAMS")
    else:
        which = ("The robot's own family of plants: p[MK_FUSED_FAMILY_PARAMS] the quantities of "
                 "its description", "#define MK_FUSED_FAMILY_PARAMS")
    zs = "z = (s, q)" if n == 9 else "z = (s, q, xi)"
    return f"""/* Generated by mkrobot: DO NOT EDIT (see mk_controller.h).
 * Fused simulation kernels for the closed loop (host only; not part of the C API): one
 * classical RK4 step of h from t of {zs}, the controller (original law for
 * eps = (0, 0), robust for eps > 0) and the plant evaluated together at each stage's state,
 * the torque clipped to |u_i| <= torque_limit; refs[24] = ref at t, t + h/2, t + h.
 * Each returns 0 (z_next, and u0 = the torque applied at t, written), or MK_FUSED_SEPARATE
 * where the separate path (mk_control_f64, then the plant, stage by stage) must decide the
 * step: an error, the input-map guard, a singular D, a non-finite value (any stage's
 * torque before the clip included: the step fails wherever the separate path fails). */
#ifndef MK_FUSED_H
#define MK_FUSED_H

#define MK_FUSED_SEPARATE {SEPARATE}
{which[1]} {k}
{"" if n == 9 else f"#define MK_FUSED_Z {n}{chr(10)}"}
/* The controller's own model as the plant. */
int mk_fused_step_f64(const double z[{n}], const double refs[24], const double gains[6],
                      const double eps[2], double torque_limit, double h, double z_next[{n}],
                      double u0[2]);
/* {which[0]}
 * ({' '.join(family.parameter_names)}), w[9] the disturbance torques
 * ({', '.join(DISTURBANCE_NAMES)}) [N m] at t, t + h/2, t + h. */
int mk_fused_step_{tag}_f64(const double z[{n}], const double refs[24], const double gains[6],
                            const double eps[2], double torque_limit, double h,
                            const double p[{k}], const double w[9], double z_next[{n}],
                            double u0[2]);

#endif /* MK_FUSED_H */
"""


#: Values of ``guard`` per stage: den, q, eta123, the command before the clip (2).
_GUARD = 5
#: C names of the step kernels' inputs in the wrappers.
_ARGS = {"z": "z", "refs": "refs", "gains": "gains", "eps": "eps", "limit": "torque_limit",
         "h": "h", "p": "p", "w": "w"}


def _unproven(kernels: list[Kernel]) -> list[str]:
    """Inputs that the kernels do not provably carry to z_next or u0 when NaN or infinite
    (the torque limit and h are checked by the loop at its start)."""
    terms = []
    for kernel in kernels:
        fn = kernel.function
        for i, flags in enumerate(non_finite_propagation(fn, [0, 1])):
            name = _ARGS[fn.name_in(i)]
            for index, propagates in enumerate(flags):
                ref = f"{name}[{index}]"
                if not propagates and name not in ("torque_limit", "h") and ref not in terms:
                    terms.append(ref)
    return terms


def _wrapper(name: str, kernel: str, extra_params: str, extra_args: str,
             unproven: list[str], n: int = 9) -> str:
    zero = format_literal(0.0, emit_options("f64").real)
    # every stage's command before the clip, as mk_control_f64 checks its torque
    check = " + ".join([f"next[{i}]" for i in range(n)] + ["u[0]", "u[1]"]
                       + [f"guard[{_GUARD * k + j}]" for k in range(4) for j in (3, 4)]
                       + [f"({v} - {v})" for v in unproven])
    stages = "\n".join(
        f"    if (((guard[{_GUARD * k}] < MK_INPUT_MAP_TOL_F64) && (guard[{_GUARD * k}] > -MK_INPUT_MAP_TOL_F64))\n"
        f"        && ((guard[{_GUARD * k + 1}] < {zero}) || (guard[{_GUARD * k + 1}] > {zero}))) {{\n"
        f"      code = MK_FUSED_SEPARATE;\n"
        f"    }}\n"
        f"    if ((original != 0) && (guard[{_GUARD * k + 2}] <= MK_SINGULAR_TOL_F64)\n"
        f"        && (guard[{_GUARD * k + 2}] >= -MK_SINGULAR_TOL_F64)) {{\n"
        f"      code = MK_FUSED_SEPARATE;\n"
        f"    }}" for k in range(4))
    return f"""
int {name}(const double z[{n}], const double refs[24], const double gains[6],
           const double eps[2], double torque_limit, double h,{extra_params} double z_next[{n}],
           double u0[2])
{{
  double next[{n}];
  double u[2];
  double guard[{4 * _GUARD}];
  int original = 0;
  int code = 0;
  int i;
  if ((eps[0] > {zero}) && (eps[1] > {zero})) {{
    mk_fused_step_robust{kernel}_f64(z, refs, gains, eps, &torque_limit, &h,{extra_args} next, u, guard);
  }} else if ((eps[0] <= {zero}) && (eps[0] >= {zero}) && (eps[1] <= {zero}) && (eps[1] >= {zero})) {{
    original = 1;
    mk_fused_step_original{kernel}_f64(z, refs, gains, &torque_limit, &h,{extra_args} next, u, guard);
  }} else {{
    code = MK_FUSED_SEPARATE;
  }}
  if (code == 0) {{
    double acc = {check};
    if (!((acc - acc) >= {zero})) {{
      code = MK_FUSED_SEPARATE;
    }}
{stages}
  }}
  if (code == 0) {{
    for (i = 0; i < {n}; ++i) {{
      z_next[i] = next[i];
    }}
    u0[0] = u[0];
    u0[1] = u[1];
  }}
  return code;
}}
"""


def source(model: MKModel, output: Output = AXLE) -> str:
    """The text of ``mk_fused_f64.c``."""
    options = replace(emit_options("f64"), prefix="mk_fused_")
    fused = fused_kernels(model, output)
    family, tag = plant_family(model)
    k = len(family.parameter_names)
    kernels = [Kernel(f"{k.name}_f64", k.function) for k in fused]
    n = size(output)
    return (banner(model, output)
            + "/* Fused simulation kernels (host, double): see mk_fused.h. */\n\n"
            + FAST_MATH_GUARD + "\n"
            + "".join(f"#include {h}\n" for h in includes(kernels, options))
            + f'\n#include "{API_HEADER}"\n#include "{HEADER}"\n\n'
            + emit_kernels(kernels, options)
            + _wrapper("mk_fused_step_f64", "", "", "", _unproven(fused[:2]), n)
            + _wrapper(f"mk_fused_step_{tag}_f64", f"_{tag}",
                       f"\n           const double p[{k}], const double w[9],", " p, w,",
                       _unproven(fused[2:]), n))


def generated_files(model: MKModel, output: Output = AXLE) -> dict[str, str]:
    """The fused kernels' files of the generated folder."""
    return {SOURCE: source(model, output), HEADER: header(output, model)}
