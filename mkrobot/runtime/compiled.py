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
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from codegen.build import WARNINGS, BuildError, BuildOptions, cached_shared_library
from codegen.load import Arg, CFunction, load_library
from mkrobot.emission.capi import HEADER, SOURCES
from mkrobot.emission.fused import SOURCE as FUSED_SOURCE
from mkrobot.emission.generate import generate
from mkrobot.emission.manifest import JOURNAL, MANIFEST
from mkrobot.files import OutputError, probe_writable
from mkrobot.model import MKModel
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
#: The examples inside an installed package (examples/robots, studies, hand_derived).
SHIPPED_EXAMPLES = PACKAGE_DIR / "examples"


def examples_dir() -> Path:
    """The clone's ``examples/``, else the copy shipped in the package."""
    root = repository_root()
    return root / "examples" if root is not None else SHIPPED_EXAMPLES
#: The closed loop, the plant kernels (parameters as run-time inputs) and the PRNG.
SIMULATION_SOURCES = (SIMULATION_SOURCE, CSRC_DIR / "mk_plant.c", CSRC_DIR / "mk_random.c")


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
                     "mkrobot/control", "mkrobot/params.py")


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


def library_path(generated: Path = DEFAULT_GENERATED, extra_flags: tuple[str, ...] = ()) -> Path:
    """Build (or find in the cache) the host library of ``generated`` and the simulation loop.

    Raises
    ------
    CacheError
        When the cache folder cannot be written.
    """
    generated = Path(generated)
    sources = [generated / name for name in (*SOURCES, FUSED_SOURCE)]
    missing = [str(s) for s in sources if not s.is_file()]
    if missing:
        raise FileNotFoundError(f"generated C missing: {', '.join(missing)} "
                                f"(run: mkrobot generate --out {generated})")
    sources.extend(SIMULATION_SOURCES)
    options = BuildOptions(flags=WARNINGS + ("-O2",) + tuple(extra_flags),
                           include_dirs=(generated, CSRC_DIR))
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


def generated_for(params) -> Path:
    """A ``generated/`` folder for ``params`` (a :class:`RobotParams`, or a model such as a
    :class:`~mkrobot.model.mechanics.DerivedModel`) in the cache, written once per model and
    :func:`generator_fingerprint` (so a changed emitter never reuses stale C).

    The paper's parameters use the checked-in ``generated/``. The folder is written by
    :func:`mkrobot.emission.generate.generate` (manifest, atomic, safe against concurrent
    runs); one whose manifest is there and whose journal is not is complete.

    Raises
    ------
    CacheError
        When the cache folder cannot be written.
    """
    model = MKModel(params) if isinstance(params, RobotParams) else params
    if model == MKModel():
        return DEFAULT_GENERATED
    key = hashlib.sha256(json.dumps({"model": model.cache_key(),
                                     "generator": generator_fingerprint()},
                                    sort_keys=True).encode()).hexdigest()[:16]
    folder = cache_dir() / f"generated-{key}"
    if (folder / MANIFEST).is_file() and not (folder / JOURNAL).exists():
        return folder
    require_cache()
    report(f"generating the C of this robot into {folder} (once per robot; then cached)")
    try:
        generate(model, folder)
    except OSError as exc:  # includes GenerateError
        raise CacheError(f"{_cache_label()}: {folder.name}: {_reason(exc)}") from None
    return folder


def _reason(exc: OSError | ValueError) -> str:
    return getattr(exc, "strerror", None) or str(exc)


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


def load_controller(source=None, precision: str = "f64", *,
                    extra_flags: tuple[str, ...] = ()) -> CompiledController:
    """Build if needed and load the C API of one robot in one precision.

    Parameters
    ----------
    source : what the C is for: None (the paper's parameters: the checked-in ``generated/``),
        a :class:`~mkrobot.params.RobotParams` or a model (``MKModel``, ``DerivedModel``:
        its C generated once into the cache), or a folder that ``generate`` wrote.
    precision : ``"f64"`` or ``"f32"``.
    extra_flags : more compiler flags (e.g. sanitizers); the library is cached per flags.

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
        generated = generated_for(source)
    path = library_path(generated, tuple(extra_flags))
    library = _loaded(path)
    return CompiledController(precision, path, library, _api(library, precision))
