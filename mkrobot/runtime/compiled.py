"""Build ``generated/`` (and the simulation loop) into a cached shared library; load it.

The library is built once per content of its sources and flags, in the user's cache
folder (``$XDG_CACHE_HOME/mkrobot``, else ``~/.cache/mkrobot``); a cache that cannot be
written is a :class:`CacheError` (one line, exit 2 on the command line).

Where the paper's C comes from: in a clone of the repository, its checked-in
``generated/``; in an installed package (a wheel, ``pip install .``), the copy of that
folder that the build put into the package as ``mkrobot/runtime/generated/``. The loop's C
(``csrc/``) is package data in both.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from codegen.build import WARNINGS, BuildError, BuildOptions, cached_shared_library
from codegen.load import Arg, CFunction, load_library
from mkrobot.emission.capi import HEADER, SOURCES
from mkrobot.emission.fused import SOURCE as FUSED_SOURCE
from mkrobot.emission.generate import generate
from mkrobot.emission.manifest import JOURNAL, MANIFEST, require_settled
from mkrobot.files import OutputError, probe_writable
from mkrobot.model import MKModel
from mkrobot.outputs.tracked import AXLE, Output
from mkrobot.params import RobotParams
from mkrobot.progress import report

PACKAGE_DIR = Path(__file__).resolve().parent.parent
RUNTIME_DIR = Path(__file__).resolve().parent
CSRC_DIR = RUNTIME_DIR / "csrc"
SIMULATION_SOURCE = CSRC_DIR / "mk_sim.c"
#: The copy of the repository's ``generated/`` inside an installed package.
SHIPPED_GENERATED = RUNTIME_DIR / "generated"


def repository_root() -> Path | None:
    """The clone this package runs from (``pyproject.toml``, ``generated/`` and ``mkrobot/``
    side by side), or None for an installed package."""
    root = PACKAGE_DIR.parent
    if (root / "pyproject.toml").is_file() and (root / "generated" / HEADER).is_file():
        return root
    return None


def paper_generated() -> Path:
    """The folder of the paper's generated C: the clone's ``generated/``, else the copy
    shipped in the package (which may be absent: :func:`library_path` then says so)."""
    root = repository_root()
    return root / "generated" if root is not None else SHIPPED_GENERATED


DEFAULT_GENERATED = paper_generated()
#: The examples inside an installed package (examples/robots, studies, hand_derived, sensors,
#: paths).
SHIPPED_EXAMPLES = PACKAGE_DIR / "examples"


def examples_dir() -> Path:
    """The clone's ``examples/``, else the copy shipped in the package."""
    root = repository_root()
    return root / "examples" if root is not None else SHIPPED_EXAMPLES
#: The closed loop, the plant kernels (parameters as run-time inputs), the PRNG and the
#: simulated sensors.
SIMULATION_SOURCES = (SIMULATION_SOURCE, CSRC_DIR / "mk_sim_controller.c",
                      CSRC_DIR / "mk_sim_sensing.c", CSRC_DIR / "mk_plant.c",
                      CSRC_DIR / "mk_random.c", CSRC_DIR / "mk_sensors.c")


def cache_dir() -> Path:
    """Where built libraries and generated folders are kept (not created here)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "mkrobot"


class CacheError(OutputError):
    """The cache folder cannot be written (read-only, full, not permitted)."""


def _cache_label() -> str:
    source = "XDG_CACHE_HOME" if os.environ.get("XDG_CACHE_HOME") else "~/.cache"
    return f"cache folder {cache_dir()} (from {source})"


def require_cache() -> Path:
    """The cache folder, created and proved writable and not full.

    Raises
    ------
    CacheError
        One line naming the folder, where its location comes from, and the reason.
    """
    folder = cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CacheError(f"{_cache_label()}: cannot create ({exc.strerror})") from None
    try:
        probe_writable(folder, _cache_label())
    except OutputError as exc:
        raise CacheError(str(exc)) from None
    return folder


#: What the generated C is made from: a change in any of these makes new C.
GENERATOR_SOURCES = ("codegen", "mkrobot/emission", "mkrobot/model", "mkrobot/derivation",
                     "mkrobot/control", "mkrobot/outputs", "mkrobot/params.py")


@lru_cache(maxsize=1)
def generator_fingerprint() -> str:
    """sha256 of the versions of mkrobot and CasADi and of every source in
    :data:`GENERATOR_SOURCES` (relative path and content)."""
    import casadi

    from mkrobot import __version__

    digest = hashlib.sha256(f"mkrobot {__version__}\0casadi {casadi.__version__}\0".encode())
    root = PACKAGE_DIR.parent
    for entry in GENERATOR_SOURCES:
        path = root / entry
        files = sorted(path.rglob("*.py")) if path.is_dir() else [path]
        for file in files:
            digest.update(str(file.relative_to(root)).encode() + b"\0" + file.read_bytes() + b"\0")
    return digest.hexdigest()


def family_folder(family) -> Path:
    """The cache folder of a plant family emitted at run time (a description's; written once
    per family and :func:`generator_fingerprint`), with ``mk_plant_family.c`` and ``.h``.

    Raises
    ------
    CacheError
        When the cache folder cannot be written.
    """
    from mkrobot.files import write_atomic
    from mkrobot.runtime.plant_source import family_sources

    key = hashlib.sha256(json.dumps({"family": [family.name, list(family.parameter_names),
                                                family.key],
                                     "generator": generator_fingerprint()},
                                    sort_keys=True).encode()).hexdigest()[:16]
    folder = cache_dir() / f"plant-{key}"
    files = family_sources(family)
    if all((folder / name).is_file() for name in files):
        return folder
    require_cache()
    try:
        folder.mkdir(exist_ok=True)
        for name in sorted(files, key=lambda n: not n.endswith(".h")):
            write_atomic(folder / name, files[name])
    except OSError as exc:
        raise CacheError(f"{_cache_label()}: {folder.name}: {_reason(exc)}") from None
    return folder


def library_path(generated: Path = DEFAULT_GENERATED, extra_flags: tuple[str, ...] = (),
                 family=None) -> Path:
    """Build (or find in the cache) the host library of ``generated`` and the simulation loop
    (with the plant kernel of ``family``, a family emitted at run time, when given: the
    loop's plant 2).

    Raises
    ------
    CacheError
        When the cache folder cannot be written.
    mkrobot.emission.manifest.GenerateError
        When ``generated`` holds the journal of an unfinished update (its files may be a mix
        of two sets).
    """
    generated = Path(generated)
    require_settled(generated)
    sources = [generated / name for name in (*SOURCES, FUSED_SOURCE)]
    missing = [str(s) for s in sources if not s.is_file()]
    if missing:
        raise FileNotFoundError(f"generated C missing: {', '.join(missing)} "
                                f"(run: mkrobot generate --out {generated})")
    sources.extend(SIMULATION_SOURCES)
    include_dirs = (generated, CSRC_DIR)
    flags = WARNINGS + ("-O2",) + tuple(extra_flags)
    if family is not None:
        from mkrobot.runtime.plant_source import FAMILY_SOURCE

        plants = family_folder(family)
        sources.append(plants / FAMILY_SOURCE)
        include_dirs += (plants,)
        flags += ("-DMK_SIM_FAMILY_PLANT",)
    options = BuildOptions(flags=flags, include_dirs=include_dirs)
    try:
        return cached_shared_library(
            sources, cache_dir(), "mkrobot", options,
            before_build=lambda: report(f"compiling {generated} with the simulation loop "
                                        f"(once; cached in {cache_dir()})"))
    except OSError as exc:
        raise CacheError(f"{_cache_label()}: cannot write ({exc.strerror})") from None
    except BuildError:
        require_cache()  # a cache that filled up meanwhile is a CacheError, not a build error
        raise


def generated_for(params, output: Output = AXLE) -> Path:
    """A ``generated/`` folder for ``params`` (a :class:`RobotParams`, or a model such as a
    :class:`~mkrobot.model.mechanics.DerivedModel`) and the tracked ``output`` in the cache,
    written once per model, output and :func:`generator_fingerprint` (so a changed emitter
    never reuses stale C).

    The paper's parameters use the checked-in ``generated/``. The folder is written by
    :func:`mkrobot.emission.generate.generate` (manifest, atomic, safe against concurrent
    runs); one whose manifest is there and whose journal is not is complete.

    Raises
    ------
    CacheError
        When the cache folder cannot be written.
    """
    model = MKModel(params) if isinstance(params, RobotParams) else params
    if model == MKModel() and output == AXLE:
        return DEFAULT_GENERATED
    identity = {"model": model.cache_key(), "generator": generator_fingerprint()}
    if output != AXLE:
        identity["output"] = output.cache_key()
    key = hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:16]
    folder = cache_dir() / f"generated-{key}"
    if (folder / MANIFEST).is_file() and not (folder / JOURNAL).exists():
        return folder
    require_cache()
    report(f"generating the C of this robot into {folder} (once per robot; then cached)")
    try:
        generate(model, folder, output=output)
    except OSError as exc:  # includes GenerateError
        raise CacheError(f"{_cache_label()}: {folder.name}: {_reason(exc)}") from None
    return folder


def _reason(exc: OSError | ValueError) -> str:
    return getattr(exc, "strerror", None) or str(exc)


def controller_state_size(generated: Path) -> int:
    """Entries of the controller's state of the C in ``generated``: 1 (``q``) for the axle,
    else ``MK_CONTROLLER_STATE_SIZE`` of its header (``q`` and the output's own states)."""
    text = (Path(generated) / HEADER).read_text(encoding="utf-8")
    match = re.search(r"^#define MK_CONTROLLER_STATE_SIZE (\d+)$", text, re.MULTILINE)
    return int(match.group(1)) if match else 1


def _api(library, precision: str, states: int = 1) -> dict[str, CFunction]:
    dt = "float32" if precision == "f32" else "float64"
    vec = lambda name, kind, n: Arg(name, kind, (n,), dt)  # noqa: E731
    scalar = lambda name, kind="scalar": Arg(name, kind, (), dt)  # noqa: E731
    if states > 1:   # mk_controller_state_* is layout-equal to an array of its reals
        return {
            "init": CFunction(library, f"mk_controller_init_{precision}",
                              [vec("c", "out", states), vec("s", "in", 8), scalar("q0")]),
            "decoupling": CFunction(library, f"mk_controller_decoupling_{precision}",
                                    [vec("c", "in", states), vec("s", "in", 8),
                                     vec("g", "out", 2), vec("D", "out", 4)]),
            "control": CFunction(library, f"mk_controller_rate_{precision}",
                                 [vec("c", "in", states), vec("s", "in", 8),
                                  vec("ref", "in", 8), vec("gains", "in", 6),
                                  vec("eps", "in", 2), vec("u", "out", 2),
                                  vec("rate", "out", states)]),
            "step": CFunction(library, f"mk_controller_step_{precision}",
                              [vec("c", "inout", states), vec("s", "in", 8),
                               vec("ref", "in", 8), vec("gains", "in", 6), vec("eps", "in", 2),
                               scalar("ts"), vec("u", "out", 2)]),
            "dynamics": CFunction(library, f"mk_dynamics_{precision}",
                                  [vec("s", "in", 8), vec("u", "in", 2), vec("sdot", "out", 8)]),
        }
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
    ``control(s, q, ref, gains, eps) -> {u, qdot}``, ``dynamics(s, u) -> {sdot}``. For an
    output with controller states of its own (``states > 1``) ``q`` is the controller's state
    ``c = (q, xi)`` (as an array), ``control`` gives ``{u, rate}`` (``mk_controller_rate``),
    and ``init(s, q0) -> {c}``, ``step(c, s, ref, gains, eps, ts) -> {c, u}`` are there too.
    """

    precision: str
    path: Path
    library: object
    functions: dict
    states: int = 1

    def decoupling(self, s, q):
        args = (q, s) if self.states > 1 else (s, q)
        code, out = self.functions["decoupling"](*args)
        return code, {"g": out["g"], "D": out["D"].reshape(2, 2)}

    def control(self, s, q, ref, gains, eps):
        if self.states > 1:
            return self.functions["control"](q, s, ref, gains, eps)
        return self.functions["control"](s, q, ref, gains, eps)

    def init(self, s, q0):
        """``(code, {c})``: the controller's state at the start (``states > 1``)."""
        return self.functions["init"](s, q0)

    def step(self, c, s, ref, gains, eps, ts):
        """``(code, {c, u})``: the torque and the state advanced over ``ts`` (``states > 1``)."""
        return self.functions["step"](c, s, ref, gains, eps, ts)

    def dynamics(self, s, u):
        return self.functions["dynamics"](s, u)


@lru_cache(maxsize=None)
def _loaded(path: Path):
    return load_library(path)


def load_controller(source=None, precision: str = "f64", *,
                    extra_flags: tuple[str, ...] = (), output: Output | None = None,
                    family=None) -> CompiledController:
    """Build if needed and load the C API of one robot in one precision.

    Parameters
    ----------
    source : what the C is for: None (the paper's parameters: the checked-in ``generated/``),
        a :class:`~mkrobot.params.RobotParams` or a model (``MKModel``, ``DerivedModel``:
        its C generated once into the cache), or a folder that ``generate`` wrote.
    precision : ``"f64"`` or ``"f32"``.
    extra_flags : more compiler flags (e.g. sanitizers); the library is cached per flags.
    output : the tracked output of a model's C (:mod:`mkrobot.outputs`); None: the model's
        default design (the axle for the printed model, a body point for a described robot).
    family : a plant family emitted at run time whose kernel the library's loop holds
        (:func:`mkrobot.runtime.plant_source.description_family`), or None.

    Examples
    --------
    ``load_controller(precision="f32")``, ``load_controller(RobotParams(mc=8.0))``,
    ``load_controller("my_generated", "f64")``. The former order ``load_controller("f64",
    folder)`` still works, with a DeprecationWarning.

    Raises
    ------
    ValueError
        For a precision other than f64 and f32.
    CacheError
        When the cache folder cannot be written.
    """
    legacy = (isinstance(source, str) and source in ("f64", "f32")
              and (precision == "f64" or precision not in ("f64", "f32")))
    if legacy:
        import warnings

        warnings.warn("load_controller(precision, generated) is deprecated: use "
                      "load_controller(generated, precision)", DeprecationWarning, stacklevel=2)
        source, precision = (None if precision == "f64" else precision), source
    if precision not in ("f64", "f32"):
        raise ValueError(f"precision: must be f64 or f32, got {precision!r}")
    if source is None:
        generated = DEFAULT_GENERATED
    elif isinstance(source, (str, os.PathLike)):
        generated = Path(source)
    else:
        model = MKModel(source) if isinstance(source, RobotParams) else source
        if output is None:
            from mkrobot.outputs.design import default_design

            output = default_design(model).output
        generated = generated_for(model, output)
    path = library_path(generated, tuple(extra_flags), family)
    library = _loaded(path)
    states = controller_state_size(Path(generated))
    return CompiledController(precision, path, library, _api(library, precision, states), states)
