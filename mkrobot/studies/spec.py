"""A study spec (TOML) validated into a list of runs.

A study is a scenario (any run option), optional cases (named sets of overrides), an optional
grid (a cross product over any option), random draws per run (plant parameters as relative
spreads, initial-state perturbations, noise seeds), a number of runs per grid point, a seed,
and the survival criterion. Run ``i`` is replicate ``r`` of grid point ``g``; its random
numbers come from ``numpy.random.default_rng([seed, r])`` alone, so every grid point sees the
same draws (common random numbers) and no execution order can change a result.
"""
from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from mkrobot.model import STATE_NAMES
from mkrobot.model.mechanics.description import RobotDescription, description_from_dict
from mkrobot.params import PARAM_KEYS, ParamsError, RobotParams, params_from_mapping
from mkrobot.simulation.options import RUN_KEYS, SimulationOptions, options_from_mapping
from mkrobot.simulation.validate import OptionError, show


class SpecError(ValueError):
    """A spec that breaks a rule; the message names the key (``grid.torque_limit``)."""


#: Study-level keys beside the tables.
TOP_KEYS = ("runs", "seed", "survival_max_error", "survival_after", "chunk_size", "params",
            "title", "scenario", "plant", "initial_state", "grid", "cases")
#: Keys of a scenario, a case and a grid beside the run options: a plant parameter's factor.
PLANT_SCALE = "plant_scale"
#: The value of ``noise_seed`` that draws a seed per run.
RANDOM = "random"
_DISTRIBUTIONS = {"plant": ("relative_uniform", "relative_normal"),
                  "initial_state": ("additive_uniform", "additive_normal")}


@dataclass(frozen=True)
class Draws:
    """The random inputs of every run (spreads by name, in a fixed order).

    ``plant_uniform``: factor ``U(1 - a, 1 + a)``; ``plant_normal``: factor ``N(1, a)``;
    ``state_uniform``: ``s0_i += U(-h, h)``; ``state_normal``: ``s0_i += N(0, h)``.
    """

    plant_uniform: tuple[tuple[str, float], ...] = ()
    plant_normal: tuple[tuple[str, float], ...] = ()
    state_uniform: tuple[tuple[str, float], ...] = ()
    state_normal: tuple[tuple[str, float], ...] = ()
    noise_seed: bool = False

    def draw(self, seed: int, replicate: int) -> dict:
        """The draws of replicate ``replicate``: ``{"factor": {...}, "state": {...},
        "noise_seed": int | None}``; every spread is drawn, in order, whatever its value."""
        rng = np.random.default_rng([seed, replicate])
        factor, state = {}, {}
        groups = ((self.plant_uniform, factor, lambda a: rng.uniform(1 - a, 1 + a), 1.0),
                  (self.plant_normal, factor, lambda a: rng.normal(1.0, a), 1.0),
                  (self.state_uniform, state, lambda h: rng.uniform(-h, h), 0.0),
                  (self.state_normal, state, lambda h: rng.normal(0.0, h), 0.0))
        for spreads, out, sample, neutral in groups:
            if not spreads:
                continue
            values = sample(np.array([a for _, a in spreads]))   # one call: the same stream
            for (name, _), value in zip(spreads, values.tolist()):
                out[name] = out[name] * value if neutral == 1.0 and name in out else (
                    out[name] + value if name in out else value)
        noise_seed = int(rng.integers(0, 2**63)) if self.noise_seed else None
        return {"factor": factor, "state": state, "noise_seed": noise_seed}

    @cached_property
    def drawn_parameters(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(n for n, _ in self.plant_uniform + self.plant_normal))

    @cached_property
    def drawn_states(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(n for n, _ in self.state_uniform + self.state_normal))


@dataclass(frozen=True)
class Point:
    """One grid point: its index, its values by key (``case`` first) and its runs."""

    index: int
    values: tuple[tuple[str, object], ...]
    overrides: tuple[tuple[str, object], ...]
    runs: int
    first_run: int

    @property
    def label(self) -> str:
        return ", ".join(f"{k} {v if isinstance(v, str) else json.dumps(v)}"
                         for k, v in self.values) or "all"


@dataclass(frozen=True)
class StudySpec:
    """A validated study; :meth:`run` gives the inputs of run ``i``."""

    runs: int
    seed: int
    survival_max_error: float
    survival_after: float
    scenario: tuple[tuple[str, object], ...]
    draws: Draws
    axes: tuple[tuple[str, tuple], ...]
    cases: tuple[tuple[str, tuple[tuple[str, object], ...], int], ...]
    params: RobotParams = field(default_factory=RobotParams)
    chunk_size: int = 0
    title: str = ""
    #: A robot's description (``mkrobot study --robot``): the controller and the plant are
    #: derived from it, instead of the printed model with ``params``.
    robot: RobotDescription | None = None

    @cached_property
    def points(self) -> tuple[Point, ...]:
        """Every grid point: cases x grid axes, in order."""
        cases = self.cases or (("", (), self.runs),)
        points, first = [], 0
        for (name, overrides, runs), combo in itertools.product(
                cases, itertools.product(*(values for _, values in self.axes))):
            values = ((("case", name),) if name else ()) + tuple(
                (key, value) for (key, _), value in zip(self.axes, combo))
            points.append(Point(len(points), values, overrides + tuple(
                (key, value) for (key, _), value in zip(self.axes, combo)), runs, first))
            first += runs
        return tuple(points)

    @property
    def total_runs(self) -> int:
        return sum(p.runs for p in self.points)

    def point_of(self, run_id: int) -> Point:
        """The grid point of run ``run_id``."""
        for point in self.points:
            if point.first_run <= run_id < point.first_run + point.runs:
                return point
        raise IndexError(f"run {run_id} not in 0..{self.total_runs - 1}")

    def run(self, run_id: int) -> "RunInputs":
        """The inputs of run ``run_id``."""
        point = self.point_of(run_id)
        replicate = run_id - point.first_run
        values, scale = self._point_values(point.index)
        return RunInputs(run_id, point.index, replicate, values, scale,
                         self.draws.draw(self.seed, replicate), self._bases)

    def _point_values(self, index: int) -> tuple[dict, dict]:
        values = {**dict(self.scenario), "metrics_after": self.survival_after}
        scale = dict(values.pop(PLANT_SCALE, {}))
        for key, value in self.points[index].overrides:
            if key == PLANT_SCALE:
                scale = {**scale, **value}
            else:
                values[key] = value
        return values, scale

    @cached_property
    def _bases(self) -> dict:
        """Options of each grid point before its draws, built once (``RunInputs.options``)."""
        return {}

    @cached_property
    def digest(self) -> str:
        """A hash of everything that defines the results."""
        content = json.dumps(self.as_dict(), sort_keys=True, default=str)
        return hashlib.sha256(content.encode()).hexdigest()[:16]

    def as_dict(self) -> dict:
        """The spec as plain data (the manifest; rebuilt by :func:`spec_from_dict`)."""
        return {"runs": self.runs, "seed": self.seed,
                "survival_max_error": self.survival_max_error,
                "survival_after": self.survival_after, "scenario": dict(self.scenario),
                "draws": {"plant_uniform": list(self.draws.plant_uniform),
                          "plant_normal": list(self.draws.plant_normal),
                          "state_uniform": list(self.draws.state_uniform),
                          "state_normal": list(self.draws.state_normal),
                          "noise_seed": self.draws.noise_seed},
                "axes": [[k, list(v)] for k, v in self.axes],
                "cases": [[n, [list(kv) for kv in o], r] for n, o, r in self.cases],
                "params": self.params.as_dict(), "chunk_size": self.chunk_size,
                "title": self.title,
                **({"robot": self.robot.as_dict()} if self.robot is not None else {})}


def spec_from_dict(data: dict) -> StudySpec:
    """The inverse of :meth:`StudySpec.as_dict`."""
    d = data["draws"]
    return StudySpec(
        runs=data["runs"], seed=data["seed"], survival_max_error=data["survival_max_error"],
        survival_after=data["survival_after"], scenario=tuple(data["scenario"].items()),
        draws=Draws(*(tuple((n, float(a)) for n, a in d[k]) for k in
                      ("plant_uniform", "plant_normal", "state_uniform", "state_normal")),
                    d["noise_seed"]),
        axes=tuple((k, tuple(v)) for k, v in data["axes"]),
        cases=tuple((n, tuple((k, v) for k, v in o), r) for n, o, r in data["cases"]),
        params=RobotParams(**data["params"]), chunk_size=data["chunk_size"],
        title=data.get("title", ""),
        robot=description_from_dict(data["robot"]) if data.get("robot") else None)


def with_robot(spec: StudySpec, robot: RobotDescription, label: str = "--robot") -> StudySpec:
    """``spec`` run with the controller and plant derived from ``robot``.

    Raises
    ------
    SpecError
        When the spec sets ``params`` (the robot gives the controller), draws or scales plant
        parameters, or a run needs another plant or a disturbance: a described robot is its
        own plant (``simulate --robot`` alike).
    """
    if spec.params != RobotParams():
        _fail("params", f"given with {label}: the robot's description is the controller")
    if spec.draws.plant_uniform or spec.draws.plant_normal:
        _fail("plant", f"draws plant parameters, which {label} does not have (a described "
                       "robot is its own plant)")
    spec = dataclasses.replace(spec, robot=robot)
    for point in spec.points:
        inputs = spec.run(point.first_run)
        options = inputs.options(spec.params)
        if inputs.plant_scale or options.plant is not None or options.conditions.disturbed:
            key = ("plant_scale" if inputs.plant_scale else "plant_params"
                   if options.plant is not None else "disturbance")
            _fail(_where(spec, point, key), f"needs the paper's model family; with {label} "
                                             "the described robot is its own plant")
    return spec


@dataclass(frozen=True)
class RunInputs:
    """The inputs of one run: run options by key, plant factors, draws."""

    run_id: int
    point: int
    replicate: int
    values: dict
    plant_scale: dict
    drawn: dict
    bases: dict = field(default_factory=dict, repr=False, compare=False)

    def plant(self, controller: RobotParams) -> RobotParams | None:
        """The plant: the controller's parameters, then ``plant_params``, ``plant_scale`` and
        the drawn factors; None when nothing changes the plant (the controller's model)."""
        given = self.values.get("plant_params")
        if given is None and not self.plant_scale and not self.drawn["factor"]:
            return None
        values = {**controller.as_dict(), **(given or {})}
        for name, factor in (*self.plant_scale.items(), *self.drawn["factor"].items()):
            values[name] = values[name] * factor
        return params_from_mapping(values)

    def options(self, controller: RobotParams) -> SimulationOptions:
        """The run's options (OptionError or ParamsError for an invalid draw). The grid
        point's options are built once; a run replaces only what it draws."""
        key = (self.point, controller)
        if key not in self.bases:
            values = {k: v for k, v in self.values.items() if k != "plant_params"}
            self.bases[key] = options_from_mapping(values, controller)
        base = self.bases[key]
        changes = {}
        if self.drawn["noise_seed"] is not None:
            changes["conditions"] = dataclasses.replace(base.conditions,
                                                        noise_seed=self.drawn["noise_seed"])
        if self.drawn["state"]:
            start = base.start.copy()
            for name, delta in self.drawn["state"].items():
                start[STATE_NAMES.index(name)] += delta
            changes["initial_state"] = start
        plant = self.plant(controller)
        if plant is not None:
            changes["plant"] = plant
        return dataclasses.replace(base, **changes) if changes else base


# ---- loading and validation ------------------------------------------------------------

def _fail(where: str, message: str):
    raise SpecError(f"{where}: {message}")


def _table(data, where: str) -> dict:
    if not isinstance(data, dict):
        _fail(where, f"must be a table, got {show(data)}")
    return data


def _number(value, where: str, rule: str = "non-negative") -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        _fail(where, f"must be a finite number, got {value!r}")
    if rule == "non-negative" and value < 0:
        _fail(where, f"must be non-negative, got {value!r}")
    if rule == "positive" and not value > 0:
        _fail(where, f"must be positive, got {value!r}")
    return float(value)


def _integer(value, where: str, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        _fail(where, f"must be an integer >= {low}, got {value!r}")
    return value


def _run_values(table: dict, where: str, base: Path, allow_random_seed: bool = False) -> dict:
    """Run option values of a scenario or case table (plant_params files read)."""
    values = {}
    for key, value in table.items():
        if key not in RUN_KEYS and key != PLANT_SCALE:
            _fail(f"{where}.{key}", f"unknown key (known: {' '.join(RUN_KEYS)} {PLANT_SCALE})")
        if key == "metrics_after":
            _fail(f"{where}.{key}", "set by survival_after in a study")
        values[key] = _value(key, value, f"{where}.{key}", base, allow_random_seed)
    return values


def _value(key: str, value, where: str, base: Path, allow_random_seed: bool = False):
    if key == "plant_params":
        return _plant_params(value, where, base)
    if key == PLANT_SCALE:
        scale = _table(value, where)
        for name, factor in scale.items():
            if name not in PARAM_KEYS:
                _fail(f"{where}.{name}", f"unknown parameter (known: {' '.join(PARAM_KEYS)})")
            _number(factor, f"{where}.{name}", "positive")
        return {k: float(v) for k, v in scale.items()}
    if key == "noise_seed" and value == RANDOM:
        if not allow_random_seed:
            _fail(where, '"random" only in [scenario]')
    return value


def _plant_params(value, where: str, base: Path) -> dict:
    if isinstance(value, str):
        path = (base / value) if not Path(value).is_absolute() else Path(value)
        try:
            value = tomllib.loads(path.read_text())
        except OSError as exc:
            _fail(where, f"cannot read {path} ({exc.strerror})")
        except tomllib.TOMLDecodeError as exc:
            _fail(where, f"{path}: malformed TOML ({exc})")
    table = _table(value, where)
    unknown = sorted(set(table) - set(PARAM_KEYS))
    if unknown:
        _fail(f"{where}.{unknown[0]}", f"unknown parameter (known: {' '.join(PARAM_KEYS)})")
    return dict(table)


def _spreads(data: dict, kind: str, names: tuple[str, ...]) -> dict[str, tuple]:
    table = _table(data, kind)
    out = {}
    for dist, spreads in table.items():
        if dist not in _DISTRIBUTIONS[kind]:
            _fail(f"{kind}.{dist}", f"unknown key (known: {' '.join(_DISTRIBUTIONS[kind])})")
        for name, spread in _table(spreads, f"{kind}.{dist}").items():
            if name not in names:
                _fail(f"{kind}.{dist}.{name}", f"unknown name (known: {' '.join(names)})")
            _number(spread, f"{kind}.{dist}.{name}")
        out[dist] = tuple((n, float(spreads[n])) for n in names if n in spreads)
    return out


def load_spec(path: str | Path) -> StudySpec:
    """Read and validate a study spec.

    Raises
    ------
    SpecError
        With one line naming the file and the key, for a missing file, malformed TOML, an
        unknown key, a negative spread, an empty grid, a wrong type or an invalid run.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise SpecError(f"{path}: cannot read ({exc.strerror})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SpecError(f"{path}: malformed TOML ({exc})") from None
    try:
        return spec_from_toml(data, path.parent)
    except SpecError as exc:
        raise SpecError(f"{path}: {exc}") from None


def spec_from_toml(data: dict, base: Path = Path(".")) -> StudySpec:
    """Validate parsed TOML (see :func:`load_spec`); paths relative to ``base``."""
    for key in data:
        if key not in TOP_KEYS:
            _fail(key, f"unknown key (known: {' '.join(TOP_KEYS)})")
    for key in ("runs", "seed", "survival_max_error"):
        if key not in data:
            _fail(key, "missing")
    runs = _integer(data["runs"], "runs", 1)
    seed = _integer(data["seed"], "seed", 0)
    survival_max_error = _number(data["survival_max_error"], "survival_max_error", "positive")
    survival_after = _number(data.get("survival_after", 10.0), "survival_after")
    chunk_size = _integer(data.get("chunk_size", 0), "chunk_size", 0)
    title = data.get("title", "")
    if not isinstance(title, str):
        _fail("title", "must be a string")
    params = RobotParams()
    if "params" in data:
        try:
            params = params_from_mapping(_plant_params(data["params"], "params", base))
        except ParamsError as exc:
            _fail("params", str(exc))
    scenario = _run_values(_table(data.get("scenario", {}), "scenario"), "scenario", base, True)
    random_seed = scenario.get("noise_seed") == RANDOM
    if random_seed:
        del scenario["noise_seed"]
    plant = _spreads(data.get("plant", {}), "plant", PARAM_KEYS)
    state = _spreads(data.get("initial_state", {}), "initial_state", STATE_NAMES)
    draws = Draws(plant.get("relative_uniform", ()), plant.get("relative_normal", ()),
                  state.get("additive_uniform", ()), state.get("additive_normal", ()),
                  random_seed)
    axes = []
    for key, values in _table(data.get("grid", {}), "grid").items():
        if key not in RUN_KEYS and key != PLANT_SCALE:
            _fail(f"grid.{key}", f"unknown key (known: {' '.join(RUN_KEYS)} {PLANT_SCALE})")
        if key == "metrics_after":
            _fail(f"grid.{key}", "set by survival_after in a study")
        if not isinstance(values, list):
            _fail(f"grid.{key}", f"must be a list of values, got {show(values)}")
        if not values:
            _fail(f"grid.{key}", "empty list (a grid axis needs at least one value)")
        axes.append((key, tuple(_value(key, v, f"grid.{key}[{i}]", base)
                                for i, v in enumerate(values))))
    cases = []
    raw_cases = data.get("cases", [])
    if not isinstance(raw_cases, list) or not raw_cases and "cases" in data:
        _fail("cases", "must be a non-empty array of tables ([[cases]])")
    for i, case in enumerate(raw_cases):
        case = dict(_table(case, f"cases[{i}]"))
        name = case.pop("name", None)
        if not isinstance(name, str) or not name:
            _fail(f"cases[{i}].name", "missing (each case needs a name)")
        case_runs = _integer(case.pop("runs", runs), f"cases[{i}].runs", 1)
        overrides = _run_values(case, f"cases[{i}]", base)
        cases.append((name, tuple(overrides.items()), case_runs))
    names = [c[0] for c in cases]
    if len(set(names)) != len(names):
        _fail("cases", "names must differ")
    spec = StudySpec(runs, seed, survival_max_error, survival_after, tuple(scenario.items()),
                     draws, tuple(axes), tuple(cases), params, chunk_size, title)
    _check_points(spec)
    return spec


def _check_points(spec: StudySpec) -> None:
    """Build the options of every grid point's first run: a bad value fails here, not in a
    worker. The message names the grid point."""
    for point in spec.points:
        inputs = spec.run(point.first_run)
        try:
            inputs.options(spec.params)
        except (OptionError, ParamsError) as exc:
            where = _where(spec, point, getattr(exc, "key", ""))
            _fail(where, str(exc))


def _where(spec: StudySpec, point: Point, key: str) -> str:
    if key and any(k == key for k, _ in spec.axes):
        return f"grid.{key} ({point.label})"
    if key and point.values and point.values[0][0] == "case":
        case = point.values[0][1]
        overrides = dict(next(o for n, o, _ in spec.cases if n == case))
        if key in overrides:
            return f"cases[{[n for n, _, _ in spec.cases].index(case)}].{key}"
    return f"scenario ({point.label})" if point.values else "scenario"


__all__ = ["StudySpec", "SpecError", "Draws", "Point", "RunInputs", "load_spec",
           "spec_from_toml", "spec_from_dict", "with_robot"]
