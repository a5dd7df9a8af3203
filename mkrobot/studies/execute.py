"""Run a study's runs in chunks: in this process, on local worker processes, or on a Dask
distributed cluster; each finished chunk is written at once, so an interrupted study resumes.

A chunk is a fixed range of run ids (``chunk_size`` of them); its result is a list of rows
(one dict per run: ids, the grid point, every drawn input, every metric). Each worker process
builds the spec once and loads the compiled C once; a run costs its C loop and well under a
millisecond of Python around it.
"""
from __future__ import annotations

import concurrent.futures
import ctypes
import ctypes.util
import multiprocessing
import os
import signal
import threading
import time
from functools import lru_cache
from typing import Iterable, Iterator

from mkrobot.model import STATE_NAMES
from mkrobot.params import ParamsError
from mkrobot.simulation.simulate import outcome_of
from mkrobot.simulation.validate import OptionError
from mkrobot.studies.spec import StudySpec, spec_from_dict

#: Failure kind of a run whose drawn inputs are not a valid run (a parameter drawn <= 0).
INVALID_DRAW = "MK_STUDY_INVALID_DRAW"
#: Outcome fields copied into each row.
METRICS = ("completed", "failure_kind", "t_end", "t_fail", "final_error", "max_error",
           "max_error_after", "rms_error_after", "peak_torque", "rms_torque", "max_abs_alpha",
           "min_abs_eta123", "sim_wall_s")


def chunk_size_of(spec: StudySpec, workers: int) -> int:
    """The spec's ``chunk_size``, else about eight chunks per worker, 5 to 200 runs each."""
    if spec.chunk_size:
        return spec.chunk_size
    return max(5, min(200, spec.total_runs // (8 * max(1, workers)) or 1))


def chunks(spec: StudySpec, size: int) -> list[tuple[int, range]]:
    """``(chunk index, run ids)`` of every chunk."""
    return [(i, range(start, min(start + size, spec.total_runs)))
            for i, start in enumerate(range(0, spec.total_runs, size))]


def run_row(spec: StudySpec, run_id: int) -> dict:
    """Run ``run_id`` of ``spec``: its row."""
    inputs = spec.run(run_id)
    row = {"run_id": run_id, "point": inputs.point, "replicate": inputs.replicate}
    for name in spec.draws.drawn_parameters:
        row[f"factor.{name}"] = inputs.drawn["factor"][name]
    for name in spec.draws.drawn_states:
        row[f"delta.{name}"] = inputs.drawn["state"][name]
    if spec.draws.noise_seed:
        row["noise_seed"] = inputs.drawn["noise_seed"]
    controller = spec.controller if spec.robot else spec.params
    try:
        options = inputs.options(controller)
    except (OptionError, ParamsError) as exc:
        row.update({m: None for m in METRICS}, completed=False, failure_kind=INVALID_DRAW,
                   failure=str(exc), survived=False)
        return row
    plant = options.plant or controller
    values = plant.quantity_values() if hasattr(plant, "quantity_values") else None
    for name in spec.draws.drawn_parameters:
        row[f"plant.{name}"] = (values[spec.quantity(name)] if values is not None
                                else getattr(plant, name))
    for i, name in enumerate(STATE_NAMES):
        if name in spec.draws.drawn_states:
            row[f"s0.{name}"] = float(options.start[i])
    metrics = outcome_of(options, model=spec.controller).metrics()
    row.update({m: metrics[m] for m in METRICS}, failure=metrics["failure"])
    after = row["max_error_after"]
    row["survived"] = bool(row["completed"] and after is not None
                           and after < spec.survival_max_error)
    return row


@lru_cache(maxsize=4)
def _spec(digest: str, data_json: str) -> StudySpec:
    import json

    return spec_from_dict(json.loads(data_json))


def run_chunk(data_json: str, digest: str, run_ids: list[int]) -> list[dict]:
    """Rows of ``run_ids`` of the spec ``data_json`` (a worker's task; the spec is built once
    per process)."""
    spec = _spec(digest, data_json)
    return [run_row(spec, i) for i in run_ids]


def _spec_payload(spec: StudySpec) -> tuple[str, str]:
    import json

    return json.dumps(spec.as_dict(), sort_keys=True), spec.digest


def run_serial(spec: StudySpec, todo: Iterable[tuple[int, range]]) -> Iterator[tuple[int, list[dict]]]:
    """Chunks in this process, in order."""
    for index, ids in todo:
        yield index, [run_row(spec, i) for i in ids]


#: Seconds between a worker's checks that its parent is alive.
WATCH_PERIOD_S = 0.25
_PR_SET_PDEATHSIG = 1


def _exit_with_parent(parent: int) -> None:
    """End this process when ``parent`` (the study's process) is gone: at once by a
    parent-death signal on Linux (``prctl(PR_SET_PDEATHSIG, SIGKILL)``), and elsewhere by a
    daemon thread that checks ``os.getppid()`` every :data:`WATCH_PERIOD_S` seconds."""
    if hasattr(os, "sched_getaffinity"):   # Linux
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(WATCH_PERIOD_S)
        os._exit(1)

    if os.getppid() != parent:   # the parent died before the signal was armed
        os._exit(1)
    threading.Thread(target=watch, name="mkrobot-parent-watch", daemon=True).start()


def _warm(parent: int) -> None:
    """Worker initializer: exit with the parent ``parent``; build (or find) and load the
    compiled C once."""
    _exit_with_parent(parent)
    from mkrobot.runtime.compiled import DEFAULT_GENERATED
    from mkrobot.runtime.loop import loop_for

    loop_for(DEFAULT_GENERATED)


def run_local(spec: StudySpec, todo: list[tuple[int, range]], workers: int
              ) -> Iterator[tuple[int, list[dict]]]:
    """Chunks on ``workers`` local processes, as they finish (they exit when this process
    dies: :func:`_exit_with_parent`)."""
    payload = _spec_payload(spec)
    context = multiprocessing.get_context("spawn")   # workers are our children: their CPU time is ours
    with concurrent.futures.ProcessPoolExecutor(workers, mp_context=context, initializer=_warm,
                                                initargs=(os.getpid(),)) as pool:
        futures = {pool.submit(run_chunk, *payload, list(ids)): index for index, ids in todo}
        try:
            for future in concurrent.futures.as_completed(futures):
                yield futures[future], future.result()
        except BaseException:
            for future in futures:
                future.cancel()
            raise


class ClusterUnavailable(RuntimeError):
    """``--scheduler`` without the ``cluster`` extra, or a scheduler that does not answer."""


def run_cluster(spec: StudySpec, todo: list[tuple[int, range]], address: str
                ) -> Iterator[tuple[int, list[dict]]]:
    """Chunks as tasks on the Dask distributed cluster at ``address``, as they finish."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ClusterUnavailable("--scheduler needs dask distributed: pip install "
                                 "'mkrobot[cluster]'") from None
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise ClusterUnavailable(f"--scheduler {address}: no scheduler answers ({exc})") from None
    except ValueError as exc:   # an address distributed cannot parse
        raise ClusterUnavailable(f"--scheduler {address}: not a scheduler address "
                                 f"({exc})") from None
    with client:
        payload = _spec_payload(spec)
        data = client.scatter(payload[0], broadcast=True)
        indices = [index for index, _ in todo]
        futures = client.map(run_chunk, [data] * len(todo), [payload[1]] * len(todo),
                             [list(ids) for _, ids in todo], pure=False)
        by_key = {f.key: i for f, i in zip(futures, indices)}
        for future in as_completed(futures):
            yield by_key[future.key], future.result()


def execute(spec: StudySpec, todo: list[tuple[int, range]], workers: int,
            scheduler: str | None = None) -> Iterator[tuple[int, list[dict]]]:
    """The chunks of ``todo`` by the chosen executor: a scheduler address, else ``workers``
    local processes (1: in this process)."""
    if spec.robot:      # generate and build the robot's C once, before any worker
        from mkrobot.simulation.simulate import c_loop

        inputs = spec.run(0)
        c_loop(inputs.options(spec.controller), spec.controller)
    if scheduler:
        return run_cluster(spec, todo, scheduler)
    if workers <= 1 or len(todo) <= 1:
        return run_serial(spec, todo)
    return run_local(spec, todo, min(workers, len(todo)))


def default_workers() -> int:
    """All local cores."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


__all__ = ["execute", "run_row", "run_chunk", "chunks", "chunk_size_of", "default_workers",
           "ClusterUnavailable", "INVALID_DRAW", "METRICS"]
