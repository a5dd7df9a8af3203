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

from mkrobot.files import read_toml
from mkrobot.model import STATE_NAMES
from mkrobot.params import PARAM_KEYS, ParamsError, RobotParams, params_from_mapping
from mkrobot.simulation.options import (MEMORY_LIMIT_BYTES, RUN_KEYS, SimulationOptions,
                                        options_from_mapping, with_start)
from mkrobot.simulation.validate import OptionError, show


class SpecError(ValueError):
    """A spec that breaks a rule; the message names the key (``grid.torque_limit``)."""


#: Study-level keys beside the tables.
TOP_KEYS = ("runs", "seed", "survival_max_error", "survival_after", "chunk_size", "params",
            "robot", "title", "scenario", "plant", "initial_state", "grid", "cases", "sensors")
#: Keys of a scenario, a case and a grid beside the run options: a plant parameter's factor,
#: and the scale of the drawn plant factors' deviations from 1 (a mismatch level).
PLANT_SCALE = "plant_scale"
MISMATCH_SCALE = "mismatch_scale"
#: The value of ``noise_seed`` that draws a seed per run.
RANDOM = "random"
_DISTRIBUTIONS = {"plant": ("relative_uniform", "relative_normal"),
                  "initial_state": ("additive_uniform", "additive_normal")}
#: Columns of every row of ``runs.parquet`` besides the grid point's keys and the draws:
#: run_id, point, replicate, the 12 metrics, failure, survived (``results.row_schema``).
FIXED_COLUMNS = 18
#: Memory of the results table per value (the merged arrow table and its sorted copy) and
#: per run (the summary's lists, the parquet bytes): a study of R runs of C columns holds
#: about R (16 C + 256) bytes at the end (measured: 390 B per run of 50 columns in arrow,
#: 145 B in the summary; the plots draw at most 100000 runs).
BYTES_PER_VALUE = 16
BYTES_PER_RUN = 256
#: The largest spread of a uniform draw: ``U(-h, h)`` spans ``2 h``, a finite double.
UNIFORM_SPREAD_MAX = float(np.finfo(float).max) / 2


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
    robot: str = ""
    aliases: tuple[tuple[str, str], ...] = ()

    @cached_property
    def controller(self):
        """The controller's model: the paper's printed model of ``params``, or the model
        derived from the description of ``robot`` (its canonical JSON)."""
        if not self.robot:
            from mkrobot.model import MKModel

            return MKModel(self.params)
        from mkrobot.model.mechanics import DerivedModel
        from mkrobot.model.mechanics.description import description_from_dict

        return DerivedModel(description_from_dict(json.loads(self.robot)))

    @property
    def plant_names(self) -> tuple[str, ...]:
        """The names a plant table and the plant draws take: the paper's parameters, or the
        quantities of the robot's description (and, for factors, their aliases)."""
        return plant_names(self.controller) + tuple(k for k, _ in self.aliases)

    def quantity(self, name: str) -> str:
        """The plant parameter a name of the spec stands for (an alias's quantity)."""
        return dict(self.aliases).get(name, name)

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

    @property
    def columns(self) -> int:
        """Columns of a row of ``runs.parquet``."""
        keys = (1 if self.cases else 0) + len(self.axes)
        draws = len(self.draws.drawn_parameters) + len(self.draws.drawn_states)
        return FIXED_COLUMNS + keys + 2 * draws + (1 if self.draws.noise_seed else 0)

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
                         self.draws.draw(self.seed, replicate), self._bases, self.aliases)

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
                "title": self.title, "robot": self.robot,
                "aliases": [list(a) for a in self.aliases]}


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
        title=data.get("title", ""), robot=data.get("robot", ""),
        aliases=tuple((k, v) for k, v in data.get("aliases", [])))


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
    aliases: tuple[tuple[str, str], ...] = ()

    def plant(self, controller):
        """The plant: the controller's parameters (``RobotParams``, or a model derived from a
        description: its quantities), then ``plant_params``, ``plant_scale`` and the drawn
        factors; None when nothing changes the plant (the controller's model)."""
        given = self.values.get("plant_params")
        if given is None and not self.plant_scale and not self.drawn["factor"]:
            return None
        derived = hasattr(controller, "quantity_values")
        values = {**(controller.quantity_values() if derived else controller.as_dict()),
                  **(given or {})}
        alias = dict(self.aliases)
        spread = self.values.get(MISMATCH_SCALE, 1.0)
        drawn = {k: 1.0 + spread * (f - 1.0) for k, f in self.drawn["factor"].items()}
        for name, factor in (*self.plant_scale.items(), *drawn.items()):
            name = alias.get(name, name)
            values[name] = values[name] * factor
        if derived:
            from mkrobot.simulation.options import plant_from_value

            return plant_from_value(values, controller)
        return params_from_mapping(values)

    def options(self, controller) -> SimulationOptions:
        """The run's options (OptionError or ParamsError for an invalid draw). The grid
        point's options are built once; a run replaces only what it draws."""
        key = (self.point, controller)
        if key not in self.bases:
            values = {k: v for k, v in self.values.items()
                      if k not in ("plant_params", MISMATCH_SCALE)}
            self.bases[key] = with_start(options_from_mapping(values, controller), controller)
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


def _run_values(table: dict, where: str, base: Path, allow_random_seed: bool = False,
                names: tuple[str, ...] = PARAM_KEYS) -> dict:
    """Run option values of a scenario or case table (plant_params files read)."""
    values = {}
    table = _path_key(table, where)
    for key, value in table.items():
        if key not in RUN_KEYS and key not in (PLANT_SCALE, MISMATCH_SCALE):
            _fail(f"{where}.{key}", f"unknown key (known: {' '.join(RUN_KEYS)} {PLANT_SCALE} "
                                    f"{MISMATCH_SCALE})")
        if key == "metrics_after":
            _fail(f"{where}.{key}", "set by survival_after in a study")
        values[key] = _value(key, value, f"{where}.{key}", base, allow_random_seed, names)
    return values


def plant_names(controller) -> tuple[str, ...]:
    """The parameter names of ``controller``'s plant family: the paper's, or the quantities
    of a model derived from a description."""
    if hasattr(controller, "quantity_values"):
        return tuple(controller.quantity_values())
    return PARAM_KEYS


def _sensors(value, where: str, base: Path) -> dict:
    """A sensor description's tables: inline, or a file's (a path relative to the spec),
    validated."""
    from mkrobot.sensors.description import SensorError, load_sensors, sensors_from_mapping

    try:
        if isinstance(value, str):
            path = (base / value) if not Path(value).is_absolute() else Path(value)
            return load_sensors(path).as_dict()
        return sensors_from_mapping(_table(value, where)).as_dict()
    except SensorError as exc:
        _fail(where, str(exc))


def _value(key: str, value, where: str, base: Path, allow_random_seed: bool = False,
           names: tuple[str, ...] = PARAM_KEYS):
    if key == "plant_params":
        return _plant_params(value, where, base, names)
    if key == "sensors" and value is not None:
        return _sensors(value, where, base)
    if key == "trajectory" and isinstance(value, dict) and set(value) == {"path"}:
        return {"path": _path_content(value["path"], where, base)}
    if key == PLANT_SCALE:
        scale = _table(value, where)
        for name, factor in scale.items():
            if name not in names:
                _fail(f"{where}.{name}", f"unknown parameter (known: {' '.join(names)})")
            _number(factor, f"{where}.{name}", "positive")
        return {k: float(v) for k, v in scale.items()}
    if key == MISMATCH_SCALE:
        return _number(value, where, "non-negative")
    if key == "noise_seed" and value == RANDOM:
        if not allow_random_seed:
            _fail(where, '"random" only in [scenario]')
    return value


#: The spec's key for a path file: ``path = "f.toml"`` is ``trajectory = {path = "f.toml"}``.
PATH_KEY = "path"


def _path_key(table: dict, where: str) -> dict:
    """``table`` with its ``path`` key as the ``trajectory`` it stands for."""
    if PATH_KEY not in table:
        return table
    if "trajectory" in table:
        _fail(f"{where}.{PATH_KEY}", "and trajectory: one reference")
    return {("trajectory" if k == PATH_KEY else k): ({"path": v} if k == PATH_KEY else v)
            for k, v in table.items()}


def _path_content(value, where: str, base: Path) -> dict:
    """The content of a ``trajectory = {path = "file.toml"}`` (relative to the spec), as the
    run's key value records it (docs/paths.md)."""
    from mkrobot.paths import PathError, load_path, path_from_dict, path_to_dict

    try:
        if isinstance(value, str):
            path = (base / value) if not Path(value).is_absolute() else Path(value)
            return path_to_dict(load_path(path))
        return path_to_dict(path_from_dict(value, f"{where}.path"))
    except PathError as exc:
        _fail(where, str(exc))


def _plant_params(value, where: str, base: Path, names: tuple[str, ...] = PARAM_KEYS) -> dict:
    if isinstance(value, str):
        path = (base / value) if not Path(value).is_absolute() else Path(value)
        try:
            value = tomllib.loads(path.read_bytes().decode("utf-8"))
        except OSError as exc:
            _fail(where, f"cannot read {path} ({exc.strerror})")
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            _fail(where, f"{path}: malformed TOML ({exc})")
        except RecursionError:
            _fail(where, f"{path}: malformed TOML (nested too deeply)")
    table = _table(value, where)
    unknown = sorted(set(table) - set(names))
    if unknown:
        _fail(f"{where}.{unknown[0]}", f"unknown parameter (known: {' '.join(names)})")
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
            if dist.endswith("uniform") and spread > UNIFORM_SPREAD_MAX:
                _fail(f"{kind}.{dist}.{name}", f"must be at most {UNIFORM_SPREAD_MAX:.6g} (the "
                      f"draw spans 2 x {spread!r}, beyond the largest double), got {spread!r}")
        out[dist] = tuple((n, float(spreads[n])) for n in names if n in spreads)
    return out


def load_spec(path: str | Path, robot: str | Path | None = None) -> StudySpec:
    """Read and validate a study spec (with ``robot``, a description's path, as its
    controller and plant in place of the spec's ``params`` or ``robot``).

    Raises
    ------
    SpecError
        With one line naming the file and the key, for a missing file, malformed TOML, an
        unknown key, a negative spread, an empty grid, a wrong type or an invalid run.
    """
    path = Path(path)
    data = read_toml(path, SpecError)
    try:
        return spec_from_toml(data, path.parent, robot)
    except SpecError as exc:
        raise SpecError(f"{path}: {exc}") from None


def spec_from_toml(data: dict, base: Path = Path("."), robot: str | Path | None = None
                   ) -> StudySpec:
    """Validate parsed TOML (see :func:`load_spec`); paths relative to ``base``; ``robot``
    (a description's path) in place of the spec's ``robot`` (a spec with ``params`` is
    refused with it)."""
    if robot is not None:
        if "params" in data:
            _fail("params", "given with --robot: the robot's description is the controller "
                            "(scale its quantities with plant_scale or draws instead)")
        data = {k: v for k, v in data.items() if k != "robot"}
        data["robot"] = str(Path(robot).resolve())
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
    if "params" in data and "robot" in data:
        _fail("robot", "give params (the paper's printed model) or robot (a description), "
                       "not both")
    if "params" in data:
        try:
            params = params_from_mapping(_plant_params(data["params"], "params", base))
        except ParamsError as exc:
            _fail("params", str(exc))
    robot, design = _robot(data, base)
    aliases = design[2] if robot else ()
    quantities = tuple(design[0].quantity_values()) if robot else ()
    names = PARAM_KEYS if not robot else quantities + tuple(k for k, _ in aliases)
    scenario = _run_values(_table(data.get("scenario", {}), "scenario"), "scenario", base, True,
                           names)
    if robot:   # the description's [controller] design, unless the scenario sets its own
        for key, value in design[1].items():
            scenario.setdefault(key, value)
    if "sensors" in data:   # [sensors]: the description of every run's sensors
        if "sensors" in scenario:
            _fail("sensors", "given twice: as [sensors] and in [scenario]")
        scenario["sensors"] = _sensors(data["sensors"], "sensors", base)
    random_seed = scenario.get("noise_seed") == RANDOM
    if random_seed:
        del scenario["noise_seed"]
    plant = _spreads(data.get("plant", {}), "plant", names)
    state = _spreads(data.get("initial_state", {}), "initial_state", STATE_NAMES)
    draws = Draws(plant.get("relative_uniform", ()), plant.get("relative_normal", ()),
                  state.get("additive_uniform", ()), state.get("additive_normal", ()),
                  random_seed)
    axes = []
    grid = dict(_table(data.get("grid", {}), "grid"))
    if PATH_KEY in grid:
        if "trajectory" in grid:
            _fail(f"grid.{PATH_KEY}", "and grid.trajectory: one axis of references")
        grid["trajectory"] = [{"path": v} for v in grid.pop(PATH_KEY)] if isinstance(
            grid[PATH_KEY], list) else grid.pop(PATH_KEY)
    for key, values in grid.items():
        if key not in RUN_KEYS and key not in (PLANT_SCALE, MISMATCH_SCALE):
            _fail(f"grid.{key}", f"unknown key (known: {' '.join(RUN_KEYS)} {PLANT_SCALE} "
                                 f"{MISMATCH_SCALE})")
        if key == "metrics_after":
            _fail(f"grid.{key}", "set by survival_after in a study")
        if not isinstance(values, list):
            _fail(f"grid.{key}", f"must be a list of values, got {show(values)}")
        if not values:
            _fail(f"grid.{key}", "empty list (a grid axis needs at least one value)")
        axes.append((key, tuple(_value(key, v, f"grid.{key}[{i}]", base, names=names)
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
        overrides = _run_values(case, f"cases[{i}]", base, names=names)
        cases.append((name, tuple(overrides.items()), case_runs))
    names = [c[0] for c in cases]
    if len(set(names)) != len(names):
        _fail("cases", "names must differ")
    for key, value in [*scenario.items(), *((k, v) for _, o, _ in cases for k, v in o)]:
        if key == "plant_params" and robot:
            unknown = [n for n in value if n not in quantities]
            if unknown:
                _fail(f"plant_params.{unknown[0]}", "an alias takes factors only (plant_scale, "
                      f"draws); give the quantity (known: {' '.join(quantities)})")
    spec = StudySpec(runs, seed, survival_max_error, survival_after, tuple(scenario.items()),
                     draws, tuple(axes), tuple(cases), params, chunk_size, title, robot,
                     aliases)
    _check_size(spec)
    _check_points(spec)
    return spec


def _robot(data: dict, base: Path) -> tuple[str, tuple]:
    """``(the description's canonical JSON, (its model, its [controller] design as run
    values, its aliases))`` of the spec's ``robot`` (a path relative to the spec), or
    ``("", ())``."""
    if "robot" not in data:
        return "", ()
    value = data["robot"]
    if not isinstance(value, str) or not value:
        _fail("robot", "must be the path of a robot description (TOML)")
    path = (base / value) if not Path(value).is_absolute() else Path(value)
    from mkrobot.model.mechanics import DerivedModel, DescriptionError, load_robot
    from mkrobot.model.mechanics.description import load_aliases
    from mkrobot.outputs.design import controller_table, design_from_mapping
    from mkrobot.outputs.tracked import OutputError
    from mkrobot.simulation.options import output_value

    try:
        description = load_robot(path)
        model = DerivedModel(description)
        design = design_from_mapping(model, controller_table(path))
        aliases = load_aliases(path)
    except (DescriptionError, OutputError) as exc:
        _fail("robot", str(exc))
    known = model.quantity_values()
    for name, quantity in aliases.items():
        if quantity not in known or name in known:
            _fail("robot", f"{path}: aliases: {name} = {quantity!r}: must name a quantity "
                           f"(known: {' '.join(known)}) and not be one")
    values = {"output": output_value(design.output), "gains": list(design.gains.as_tuple())}
    return (json.dumps(description.as_dict(), sort_keys=True),
            (model, values, tuple(sorted(aliases.items()))))


def _check_size(spec: StudySpec) -> None:
    """Refuse, before anything is built, a study whose results cannot fit the
    ``MEMORY_LIMIT_BYTES`` that a run's rows have: runs x (columns x BYTES_PER_VALUE +
    BYTES_PER_RUN) (exact integer arithmetic: no grid point is built for it)."""
    combos = math.prod(len(values) for _, values in spec.axes)
    per_combo = sum(r for _, _, r in spec.cases) if spec.cases else spec.runs
    runs, row = combos * per_combo, spec.columns * BYTES_PER_VALUE + BYTES_PER_RUN
    if runs * row <= MEMORY_LIMIT_BYTES:
        return
    limit = MEMORY_LIMIT_BYTES // row
    points = combos * max(1, len(spec.cases))
    if points > limit:
        where = "grid" if spec.axes else "cases"
        what = f"{points} grid points"
    elif spec.cases:
        where = f"cases[{max(range(len(spec.cases)), key=lambda i: spec.cases[i][2])}].runs"
        what = f"{runs} runs in all"
    else:
        where, what = "runs", f"{runs} runs in all"
    _fail(where, f"{what}: the results table ({spec.columns} columns, ~{runs * row / 2**30:.3g} "
                 f"GiB) passes the {MEMORY_LIMIT_BYTES / 2**30:g} GiB limit: at most {limit} "
                 "runs; split the study")


def _check_points(spec: StudySpec) -> None:
    """Build the options of every grid point's first run: a bad value, or rows beyond the
    memory limit of a run (``SimulationOptions.check_memory``), fails here, not in a worker.
    The message names the grid point."""
    for point in spec.points:
        inputs = spec.run(point.first_run)
        try:
            inputs.options(spec.controller if spec.robot else spec.params).check_memory()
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
           "spec_from_toml", "spec_from_dict"]
