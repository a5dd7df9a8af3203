# %% [markdown]
# # mkrobot as a library
#
# From a robot's physical description to a closed loop through its own generated C, without
# the command line: derive the equations of motion and the decoupling terms, check them,
# generate the C API, load it, simulate, plot and animate. Run it as a script (`python
# examples/library/walkthrough.py`; it writes into `./library_output/`) or cell by cell in an
# editor that reads `# %%` cells. `tests/test_docs.py` runs it.

# %%
import dataclasses
from pathlib import Path

import numpy as np

import mkrobot
from mkrobot import (AnimationOptions, DerivedModel, SimulationOptions, derive, generate,
                     load_controller, load_robot, plot_run, run_checks, simulate,
                     write_animation)

ROBOTS = Path(__file__).resolve().parent.parent / "robots"
OUT = Path("library_output")
OUT.mkdir(exist_ok=True)
print("mkrobot", mkrobot.__version__)

# %% [markdown]
# ## A robot of your own
#
# The description of the paper's printed model (`examples/robots/paper_printed.toml`), with a
# body 1 kg heavier: descriptions are frozen dataclasses, so a variant is a `replace`.

# %%
printed = load_robot(ROBOTS / "paper_printed.toml")
body = next(b for b in printed.bodies if b.name == "body")
robot = dataclasses.replace(
    printed, name="heavier body",
    bodies=tuple(dataclasses.replace(b, mass=b.mass + 1.0) if b is body else b
                 for b in printed.bodies))
model = DerivedModel(robot)
print(robot.name, "- body mass", body.mass + 1.0, "kg")
print("M(alpha = 0) [kg m^2] =\n", np.array(model.inertia(0.0)).round(4))

# %% [markdown]
# ## Derive and check
#
# g and D of `y''' = g + D v` by differentiation, then the four checks (a Lie derivative
# identity by brute force, the closed forms, `det D = eta123`, the energy balance).

# %%
terms = derive(model)
s = np.array([0.1, -0.2, 0.3, -0.1, 0.2, 0.4, 0.1, -0.05])   # x y phi1 phi2 alpha eta1..3
D = np.array(terms.decoupling_matrix(s))
print(f"det D = {np.linalg.det(D):.12f}, eta123 = {s[5:8].sum():.12f}")
for check in run_checks(model, terms):
    print(f"[{'ok' if check.passed else 'FAIL'}] {check.name}: max error {check.max_error:.2e}")
    assert check.passed

# %% [markdown]
# ## Generate the C API and load it
#
# `generate` writes the folder with its manifest; `load_controller` builds it once (cached)
# and calls it through ctypes. The float and the double controller agree to float precision.

# %%
report = generate(model, OUT / "generated")
print("wrote", ", ".join(p.name for p in report.paths))
f64 = load_controller(OUT / "generated", precision="f64")
f32 = load_controller(OUT / "generated", precision="f32")
q, ref = 0.3, np.zeros(8)
gains, eps = np.array([7.0, 20, 20, 7, 20, 20]), np.array([0.01, 0.01])
(code64, out64), (code32, out32) = (c.control(s, q, ref, gains, eps) for c in (f64, f32))
print("u f64 =", out64["u"], " u f32 =", out32["u"])
assert code64 == code32 == 0 and np.allclose(out32["u"], out64["u"], rtol=1e-4, atol=1e-5)

# %% [markdown]
# ## Simulate, plot, animate
#
# The wide ellipse under the robust law: the controller generated above in every RK4 stage,
# the derived model as the plant.

# %%
result = simulate(SimulationOptions("wide_ellipse", "robust"), model=model)
print(f"completed {result.completed}, final error {result.error[-1]:.3g} m, "
      f"peak torque {np.abs(result.u).max():.3g} N m")
assert result.completed
print("figure:", plot_run(result, OUT / "wide_ellipse.png"))
frames = write_animation(result, OUT / "wide_ellipse.gif", "heavier body, wide ellipse",
                         AnimationOptions(speed=5.0, fps=4.0, width=320))
print("animation:", OUT / "wide_ellipse.gif", f"({frames} frames)")
