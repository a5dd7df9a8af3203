"""Build ``generated/`` (and the simulation loop) into a cached shared library; load it.

The library is built once per content of its sources and flags, in the user's cache
folder (``$XDG_CACHE_HOME/mkrobot``, else ``~/.cache/mkrobot``).
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from codegen.build import WARNINGS, BuildOptions, cached_shared_library
from codegen.load import Arg, CFunction, load_library
from mkrobot.emission.capi import SOURCES
from mkrobot.emission.generate import generate
from mkrobot.model import MKModel
from mkrobot.params import RobotParams

PACKAGE_DIR = Path(__file__).resolve().parent.parent
CSRC_DIR = Path(__file__).resolve().parent / "csrc"
DEFAULT_GENERATED = PACKAGE_DIR.parent / "generated"
SIMULATION_SOURCE = CSRC_DIR / "mk_sim.c"


def cache_dir() -> Path:
    """Where built libraries are kept."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "mkrobot"


def library_path(generated: Path = DEFAULT_GENERATED, extra_flags: tuple[str, ...] = ()) -> Path:
    """Build (or find in the cache) the host library of ``generated`` and the simulation loop."""
    generated = Path(generated)
    sources = [generated / name for name in SOURCES]
    missing = [str(s) for s in sources if not s.is_file()]
    if missing:
        raise FileNotFoundError(f"generated C missing: {', '.join(missing)} "
                                f"(run: mkrobot generate --out {generated})")
    sources.append(SIMULATION_SOURCE)
    options = BuildOptions(flags=WARNINGS + ("-O2",) + tuple(extra_flags),
                           include_dirs=(generated,))
    return cached_shared_library(sources, cache_dir(), "mkrobot", options)


def generated_for(params) -> Path:
    """A ``generated/`` folder for ``params`` (a :class:`RobotParams`, or a model such as a
    :class:`~mkrobot.model.mechanics.DerivedModel`) in the cache, written once per model.

    The paper's parameters use the checked-in ``generated/``.
    """
    model = MKModel(params) if isinstance(params, RobotParams) else params
    if model == MKModel():
        return DEFAULT_GENERATED
    if isinstance(model, MKModel):
        text = json.dumps(model.params.as_dict(), sort_keys=True)
    else:
        text = model.cache_key()
    key = hashlib.sha256(text.encode()).hexdigest()[:16]
    folder = cache_dir() / f"generated-{key}"
    if not folder.is_dir():
        cache_dir().mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(dir=cache_dir(), prefix=".generated-"))
        try:
            generate(model, staging / "g")
            try:
                (staging / "g").rename(folder)
            except OSError:  # another process put the same folder there first
                pass
        finally:
            shutil.rmtree(staging, ignore_errors=True)
    return folder


def _api(library, precision: str) -> dict[str, CFunction]:
    dt = "float32" if precision == "f32" else "float64"
    vec = lambda name, kind, n: Arg(name, kind, (n,), dt)  # noqa: E731
    scalar = lambda name, kind="scalar": Arg(name, kind, (), dt)  # noqa: E731
    return {
        "decoupling": CFunction(library, f"mk_decoupling_{precision}",
                                [vec("s", "in", 8), scalar("q"), vec("g", "out", 2),
                                 vec("D", "out", 4)]),
        "control": CFunction(library, f"mk_control_{precision}",
                             [vec("s", "in", 8), scalar("q"), vec("ref", "in", 8),
                              vec("gains", "in", 6), vec("eps", "in", 2), vec("u", "out", 2),
                              scalar("qdot", "out_scalar")]),
        "dynamics": CFunction(library, f"mk_dynamics_{precision}",
                              [vec("s", "in", 8), vec("u", "in", 2), vec("sdot", "out", 8)]),
    }


@dataclass(frozen=True)
class CompiledController:
    """The C API of one precision, callable with numpy arrays.

    Each call returns ``(code, outputs)``: ``decoupling(s, q) -> {g, D}`` (D 2x2),
    ``control(s, q, ref, gains, eps) -> {u, qdot}``, ``dynamics(s, u) -> {sdot}``.
    """

    precision: str
    path: Path
    library: object
    functions: dict

    def decoupling(self, s, q):
        code, out = self.functions["decoupling"](s, q)
        return code, {"g": out["g"], "D": out["D"].reshape(2, 2)}

    def control(self, s, q, ref, gains, eps):
        return self.functions["control"](s, q, ref, gains, eps)

    def dynamics(self, s, u):
        return self.functions["dynamics"](s, u)


@lru_cache(maxsize=None)
def _loaded(path: Path):
    return load_library(path)


def load_controller(precision: str = "f64", generated: Path = DEFAULT_GENERATED,
                    extra_flags: tuple[str, ...] = ()) -> CompiledController:
    """Build if needed and load the C API of ``precision`` (``"f64"`` or ``"f32"``)."""
    if precision not in ("f64", "f32"):
        raise ValueError(f"precision: must be f64 or f32, got {precision!r}")
    path = library_path(Path(generated), tuple(extra_flags))
    library = _loaded(path)
    return CompiledController(precision, path, library, _api(library, precision))
