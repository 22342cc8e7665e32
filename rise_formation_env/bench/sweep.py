"""Sweeps: many independent evaluations, on this machine's cores or on a Ray cluster.

A sweep is a grid (or an explicit list) of **cells**; a cell is one
:func:`rise_formation_env.evaluate` call (one scenario, controller, variant,
set of env overrides and controller parameters, batched over its seeds)::

    rise-formation sweep configs/sweeps/example.yaml --engine local --out sweep_out
    rise-formation sweep configs/sweeps/example.yaml --engine ray   --out sweep_out
    rise-formation sweep configs/sweeps/example.yaml --engine ray --address HEAD:6379 --out sweep_out

The sweep file (YAML, read with ``yaml.safe_load`` into the frozen
:class:`SweepSpec`; an unknown key is an error naming it)::

    name: example
    seeds: "0-3"                    # every cell: these seeds, one evaluate call
    scenarios: [paper_scenario1, paper_scenario2]
    controllers: [nn_rise, nn]
    variants: [stabilised]          # or {nn_rise: [paper, stabilised], nn: [stabilised]}
    overrides: {max_cycles: 8000}   # env overrides (dotted config fields) of every cell
    params: {}                      # controller parameters of every cell
    grid: {robot.tau_max: [50.0, 100.0]}   # swept env overrides (cartesian product)
    param_grid: {k_s: [35.0, 70.0]}        # swept controller parameters
    cells:                          # and/or an explicit list (keys as Cell)
      - {scenario: paper_scenario1, controller: computed_torque, variant: paper}

Outputs in ``--out``: ``results.jsonl`` (one line per cell, written as the
cell finishes: the JSON of :meth:`EvaluationResult.to_dict` -- the schema of
``rise-formation evaluate --json`` -- plus ``cell_id``, ``cell`` (the cell's
keys) and ``status``; a cell that raised has ``status: "error"`` and
``error: {type, message, traceback}`` instead of the result) and
``summary.txt`` (mean ± std per follower of every cell).

Robustness: a cell that raises is recorded and the sweep goes on; a cell whose
worker process dies is run again (Ray: the task's ``max_retries``; local: the
pool is rebuilt and the cells that were running are resubmitted once, one at a
time so that a second death names its cell); a stopped sweep started again with
the same ``--out`` reads ``results.jsonl``, drops a half-written last line and
runs only the cells whose id is not there (``--retry-errors`` also re-runs
those recorded as errors), so every cell appears exactly once.

Results do not depend on the engine: each cell is deterministic given its
seeds, and the engines only decide where it runs (``wall_time_s`` is the one
field that differs between runs).

Engine API (used by ``rise-formation reproduce --engine`` and meant for every
multi-run command):

* :func:`run_tasks` ``(fn, items, engine=, address=, workers=)``: ``fn(item)``
  for every item, yielding ``(index, value)`` as they finish; ``fn`` must be a
  module-level function (pickled by reference) and ``item`` picklable. A task's
  exception is raised by the iterator; a dead worker is retried.
* :func:`run_cells` ``(cells, engine=, address=, out=)``: cells with the
  error capture, streaming and resume described above; returns the records.

``engine="local"`` is the standard library's :class:`ProcessPoolExecutor`
(no Ray needed); ``engine="ray"`` submits Ray tasks to the cluster at
``address`` (``ray start --head`` on one node, ``ray start --address HEAD:6379``
on the others, the package installed on every node), to an already
initialised Ray, or to a local Ray instance it starts (``ray.init(num_cpus=workers)``)
and stops. Ray is the optional extra ``ray``; nothing imports it until the
Ray engine is asked for.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import os
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np

from ..sim.config import ConfigError, did_you_mean
from .formatting import mean_std_text

__all__ = [
    "ENGINES",
    "ExtraMissingError",
    "require_extra",
    "Cell",
    "SweepSpec",
    "CellRecord",
    "load_sweep",
    "cell_id",
    "evaluate_cell",
    "guarded",
    "run_tasks",
    "run_cells",
    "read_results",
    "summary_table",
    "run_sweep",
    "strip_timing",
    "ray_session",
    "WorkerDiedError",
]

#: engine names accepted by :func:`run_tasks` / ``--engine``.
ENGINES = ("local", "ray")

#: keys a ``results.jsonl`` line adds to the :meth:`EvaluationResult.to_dict` object.
LINE_KEYS = ("cell_id", "cell", "status", "error")


# ---------------------------------------------------------------------------
# Optional extras
# ---------------------------------------------------------------------------


class ExtraMissingError(ImportError):
    """A feature needs an optional extra that is not installed; the message names it."""


def require_extra(module: str, extra: str, feature: str) -> Any:
    """Import ``module`` or raise :class:`ExtraMissingError` naming the extra that provides it.

    >>> ray = require_extra("ray", "ray", "--engine ray")      # doctest: +SKIP
    """
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise ExtraMissingError(
            f"{feature} needs the optional extra {extra!r} ({module} is not installed: {exc}); install it with "
            f"pip install \"rise-formation-env[{extra}]\"") from None


# ---------------------------------------------------------------------------
# Spec
# ---------------------------------------------------------------------------


def _frozen_mapping(x: Mapping[str, Any] | None, where: str) -> dict[str, Any]:
    if x is None:
        return {}
    if not isinstance(x, Mapping):
        raise ConfigError(f"{where}: a mapping of name: value, got {type(x).__name__}")
    return {str(k): v for k, v in x.items()}


def _json_ok(value: Any, where: str) -> Any:
    try:
        json.dumps(value, allow_nan=False, sort_keys=True)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: a plain YAML value (number, string, bool, list, mapping), got {value!r}: "
                          f"{exc}") from None
    return value


def cell_id(scenario: str, controller: str, variant: str, seeds: Sequence[int], overrides: Mapping[str, Any],
            params: Mapping[str, Any]) -> str:
    """Stable id of a cell: 16 hex digits of the SHA-256 of its canonical JSON keys.

    The same keys give the same id on every machine and run (resume relies on it).
    """
    key = json.dumps({"scenario": scenario, "controller": controller, "variant": variant,
                      "seeds": [int(s) for s in seeds], "overrides": dict(overrides), "params": dict(params)},
                     sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(key.encode()).hexdigest()[:16]


def _check_keys(cls: type, data: Any, where: str) -> None:
    """``data`` is a mapping whose keys are fields of the dataclass ``cls``, else a :class:`ConfigError` naming them."""
    names = [f.name for f in dataclasses.fields(cls)]
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: a mapping with keys {names}, got {type(data).__name__}")
    unknown = sorted(map(str, set(data) - set(names)))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}{did_you_mean(unknown[0], names)}; allowed: {names}")


def _scenario_ref(scenario: str) -> str:
    """A scenario YAML path made absolute (worker processes and Ray tasks may run in another
    folder); a shipped scenario's name as it is."""
    if scenario.endswith((".yaml", ".yml")) and os.path.isfile(scenario):
        return os.path.abspath(scenario)
    return scenario


@dataclass(frozen=True)
class Cell:
    """One evaluation of a sweep: ``evaluate(controller, scenario, seeds, variant, params=..., **overrides)``.

    Attributes:
        scenario: scenario name or YAML path (an existing path is made absolute).
        controller: controller name (``rise-formation list``).
        variant: controller variant.
        seeds: seeds, one episode each (batched).
        overrides: env overrides (dotted config fields or aliases such as ``max_cycles``).
        params: controller parameter overrides.
    """

    scenario: str
    controller: str
    variant: str = "paper"
    seeds: tuple[int, ...] = (0,)
    overrides: Mapping[str, Any] = field(default_factory=dict)
    params: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from .evaluation import parse_seeds

        for name in ("scenario", "controller", "variant"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                raise ConfigError(f"cell: {name}: a non-empty string, got {getattr(self, name)!r}")
        try:
            seeds = tuple(parse_seeds(self.seeds if not isinstance(self.seeds, tuple) else list(self.seeds)))
        except ValueError as exc:
            raise ConfigError(f"cell: {exc}") from None
        object.__setattr__(self, "seeds", seeds)
        object.__setattr__(self, "scenario", _scenario_ref(self.scenario))
        if os.path.isabs(self.scenario):  # a file of one's own travels with the cell as its loaded config
            from ..sim.config import load_scenario, to_dict   # (a Ray node elsewhere need not have the file)

            object.__setattr__(self, "_scenario_data", to_dict(load_scenario(self.scenario)))
        for name in ("overrides", "params"):
            m = _frozen_mapping(getattr(self, name), f"cell: {name}")
            _json_ok(m, f"cell: {name}")
            object.__setattr__(self, name, m)

    @property
    def id(self) -> str:
        """:func:`cell_id` of this cell."""
        return cell_id(self.scenario, self.controller, self.variant, self.seeds, self.overrides, self.params)

    def keys(self) -> dict[str, Any]:
        """The cell as a JSON object (the ``cell`` entry of a results line)."""
        return {"scenario": self.scenario, "controller": self.controller, "variant": self.variant,
                "seeds": list(self.seeds), "overrides": dict(self.overrides), "params": dict(self.params)}

    @property
    def label(self) -> str:
        """Short human-readable name: ``controller[variant] scenario k=v ...``."""
        extra = " ".join(f"{k}={v}" for k, v in {**self.overrides, **self.params}.items())
        return f"{self.controller}[{self.variant}] {os.path.basename(self.scenario)}" + (f" {extra}" if extra else "")

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], where: str = "cell") -> "Cell":
        _check_keys(cls, data, where)
        return cls(**dict(data))


def _str_tuple(x: Any, where: str) -> tuple[str, ...]:
    if x is None:
        return ()
    if isinstance(x, str):
        x = [x]
    if not isinstance(x, (list, tuple)) or not all(isinstance(v, str) and v for v in x):
        raise ConfigError(f"{where}: a list of names, got {x!r}")
    return tuple(x)


@dataclass(frozen=True)
class SweepSpec:
    """A sweep file (see the module docstring for the YAML form).

    The grid is ``scenarios × controllers × variants × grid × param_grid``
    (each grid axis a dotted env override or a controller parameter with a list
    of values); :attr:`cells` are added after it. Every cell gets :attr:`seeds`,
    :attr:`overrides` and :attr:`params` unless it sets its own.

    Attributes:
        name: sweep name (the default output folder ``sweep_out/<name>``).
        seeds: seeds of every cell (``"0-3"``, ``[0, 1]``, ``5``).
        scenarios, controllers: the grid's scenarios and controllers.
        variants: a list (every controller) or ``{controller: [variants]}``.
        overrides: env overrides of every cell.
        params: controller parameters of every cell.
        grid: ``{dotted env override: [values]}``, swept.
        param_grid: ``{controller parameter: [values]}``, swept.
        cells: explicit cells (mappings with the keys of :class:`Cell`).
    """

    name: str = "sweep"
    seeds: Any = "0"
    scenarios: tuple[str, ...] = ()
    controllers: tuple[str, ...] = ()
    variants: Any = ("paper",)
    overrides: Mapping[str, Any] = field(default_factory=dict)
    params: Mapping[str, Any] = field(default_factory=dict)
    grid: Mapping[str, Any] = field(default_factory=dict)
    param_grid: Mapping[str, Any] = field(default_factory=dict)
    cells: tuple[Any, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or "/" in self.name:
            raise ConfigError(f"sweep: name: a non-empty string without '/', got {self.name!r}")
        object.__setattr__(self, "scenarios", _str_tuple(self.scenarios, "sweep: scenarios"))
        object.__setattr__(self, "controllers", _str_tuple(self.controllers, "sweep: controllers"))
        if isinstance(self.variants, Mapping):
            v = {str(c): _str_tuple(vs, f"sweep: variants: {c}") for c, vs in self.variants.items()}
            extra = sorted(set(v) - set(self.controllers))
            if extra:
                raise ConfigError(f"sweep: variants: controller(s) {extra} are not in controllers "
                                  f"{list(self.controllers)}")
            missing = sorted(set(self.controllers) - set(v))
            if missing:
                raise ConfigError(f"sweep: variants: no variants for controller(s) {missing}")
        else:
            v = _str_tuple(self.variants, "sweep: variants")
        object.__setattr__(self, "variants", v)
        for name in ("overrides", "params"):
            m = _frozen_mapping(getattr(self, name), f"sweep: {name}")
            object.__setattr__(self, name, _json_ok(m, f"sweep: {name}"))
        for name in ("grid", "param_grid"):
            m = _frozen_mapping(getattr(self, name), f"sweep: {name}")
            for k, vals in m.items():
                if not isinstance(vals, (list, tuple)) or not vals:
                    raise ConfigError(f"sweep: {name}: {k}: a non-empty list of values, got {vals!r}")
                m[k] = tuple(_json_ok(x, f"sweep: {name}: {k}") for x in vals)
            object.__setattr__(self, name, m)
        cells = self.cells if self.cells is not None else ()
        if not isinstance(cells, (list, tuple)):
            raise ConfigError(f"sweep: cells: a list of mappings, got {type(cells).__name__}")
        object.__setattr__(self, "cells", tuple(cells))
        if bool(self.scenarios) != bool(self.controllers):
            raise ConfigError("sweep: scenarios and controllers: both or neither (the grid needs both)")
        if not self.scenarios and not self.cells:
            raise ConfigError("sweep: no cells: give scenarios and controllers (a grid) and/or cells (a list)")
        self.expand()  # validates every cell once

    def _variants_of(self, controller: str) -> tuple[str, ...]:
        return self.variants[controller] if isinstance(self.variants, dict) else self.variants

    def expand(self) -> list[Cell]:
        """The cells, grid first (in the order of the file), then the explicit list.

        Raises:
            ConfigError: an unknown controller or variant, a duplicate cell, or a bad cell key.
        """
        from .. import controllers as ctl

        out: list[Cell] = []
        g_keys, g_vals = list(self.grid), [self.grid[k] for k in self.grid]
        p_keys, p_vals = list(self.param_grid), [self.param_grid[k] for k in self.param_grid]
        for scen in self.scenarios:
            for c in self.controllers:
                for var in self._variants_of(c):
                    for gv in itertools.product(*g_vals):
                        for pv in itertools.product(*p_vals):
                            out.append(Cell(scen, c, var, self.seeds, {**self.overrides, **dict(zip(g_keys, gv))},
                                            {**self.params, **dict(zip(p_keys, pv))}))
        for i, d in enumerate(self.cells):
            if not isinstance(d, Mapping):
                raise ConfigError(f"sweep: cells[{i}]: a mapping with keys {[f.name for f in dataclasses.fields(Cell)]}"
                                  f", got {d!r}")
            base = {"seeds": self.seeds, "overrides": dict(self.overrides), "params": dict(self.params)}
            out.append(Cell.from_mapping({**base, **dict(d)}, where=f"sweep: cells[{i}]"))
        from ..sim.config import load_scenario

        checked = set()
        for c in out:  # the scenario and its overrides load (names the bad field)
            key = (c.scenario, json.dumps(c.overrides, sort_keys=True))
            if key not in checked:
                checked.add(key)
                load_scenario(c.scenario, **dict(c.overrides))
        avail = ctl.available()
        seen: dict[str, int] = {}
        for i, c in enumerate(out):
            if c.controller not in avail:
                raise ConfigError(f"sweep: controller {c.controller!r} unknown; available: {sorted(avail)}")
            if c.variant not in avail[c.controller]:
                raise ConfigError(f"sweep: variant {c.variant!r} of {c.controller!r} unknown; available: "
                                  f"{avail[c.controller]}")
            if c.id in seen:
                raise ConfigError(f"sweep: cell {i} ({c.label}) duplicates cell {seen[c.id]}")
            seen[c.id] = i
        return out

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], base_dir: str | None = None) -> "SweepSpec":
        _check_keys(cls, data, "sweep")
        d = dict(data)
        if base_dir is not None:  # scenario YAML paths relative to the sweep file
            def fix(s):
                if isinstance(s, str) and s.endswith((".yaml", ".yml")) and not os.path.isabs(s) \
                        and not os.path.exists(s) and os.path.exists(os.path.join(base_dir, s)):
                    return os.path.join(base_dir, s)
                return s
            if isinstance(d.get("scenarios"), list):
                d["scenarios"] = [fix(s) for s in d["scenarios"]]
            if isinstance(d.get("cells"), list):
                d["cells"] = [{**c, "scenario": fix(c.get("scenario"))} if isinstance(c, Mapping) and "scenario" in c
                              else c for c in d["cells"]]
        return cls(**d)


def load_sweep(spec: str | os.PathLike | Mapping[str, Any] | SweepSpec) -> SweepSpec:
    """A :class:`SweepSpec` from a YAML path, a mapping or a spec (validated once).

    Raises:
        ConfigError: unreadable file, unknown key (named), bad value.
    """
    if isinstance(spec, SweepSpec):
        return spec
    if isinstance(spec, Mapping):
        return SweepSpec.from_mapping(spec)
    import yaml

    path = os.fspath(spec)
    try:
        with open(path, encoding="utf-8") as fh:
            data = yaml.safe_load(fh)
    except OSError as exc:
        raise ConfigError(f"sweep file {path!r}: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"sweep file {path!r}: not valid YAML: {exc}") from None
    if data is None:
        raise ConfigError(f"sweep file {path!r}: empty")
    if isinstance(data, Mapping) and "name" not in data:
        data = {**data, "name": os.path.splitext(os.path.basename(path))[0]}
    return SweepSpec.from_mapping(data, base_dir=os.path.dirname(os.path.abspath(path)))


# ---------------------------------------------------------------------------
# One cell
# ---------------------------------------------------------------------------


def _single_thread() -> None:
    """One numba thread per task (the engines run one task per core)."""
    try:
        import numba

        numba.set_num_threads(1)
    except Exception:  # noqa: BLE001 - numba missing or no threading layer: nothing to limit
        pass


def evaluate_cell(cell: Cell) -> dict[str, Any]:
    """Run one cell: the :meth:`EvaluationResult.to_dict` of its :func:`evaluate` call (no histories)."""
    from .evaluation import evaluate

    scenario = getattr(cell, "_scenario_data", None) or cell.scenario
    res = evaluate(cell.controller, scenario, list(cell.seeds), cell.variant, params=dict(cell.params),
                   keep_histories=False, **dict(cell.overrides))
    return res.to_dict()


def guarded(fn: Callable[[Cell], Mapping[str, Any]], cell: Cell) -> dict[str, Any]:
    """``fn(cell)`` as a ``results.jsonl`` line (:data:`LINE_KEYS` and ``fn``'s keys).

    An ``Exception`` of ``fn`` becomes an error line (``status: "error"``, its type, message and
    traceback), so one failing cell does not stop a sweep or a tuning study; a ``BaseException``
    (``KeyboardInterrupt``) does. ``partial(guarded, fn)`` is what :func:`run_tasks` runs per cell.
    """
    head = {"cell_id": cell.id, "cell": cell.keys()}
    try:
        out = fn(cell)
    except Exception as exc:  # noqa: BLE001 - recorded, the sweep goes on
        return {**head, "status": "error",
                "error": {"type": type(exc).__name__, "message": str(exc), "traceback": traceback.format_exc()}}
    return {**head, "status": "ok", "error": None, **dict(out)}


# ---------------------------------------------------------------------------
# Engines
# ---------------------------------------------------------------------------


def _call(fn: Callable[[Any], Any], item: Any) -> Any:
    _single_thread()
    return fn(item)


def _check_engine(engine: str) -> None:
    if engine not in ENGINES:
        raise ValueError(f"engine: one of {list(ENGINES)}, got {engine!r}")


def _default_workers(workers: int | None) -> int:
    if workers is None:
        return max(1, os.cpu_count() or 1)
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"workers: an integer >= 1, got {workers!r}")
    return int(workers)


class WorkerDiedError(RuntimeError):
    """A task's worker process died on every attempt."""


class _RecordingContext:
    """A multiprocessing context that keeps the worker processes a pool starts with it.

    ``ProcessPoolExecutor(mp_context=...)`` starts its workers with ``mp_context.Process``;
    :attr:`processes` are those workers, so that a sweep stopped early can end them
    (the executor has no public list of its workers).
    """

    def __init__(self, ctx: Any):
        self._ctx = ctx
        self.processes: list[Any] = []

    def Process(self, *args: Any, **kwargs: Any) -> Any:  # noqa: N802 - the context's method name
        proc = self._ctx.Process(*args, **kwargs)
        self.processes.append(proc)
        return proc

    def __getattr__(self, name: str) -> Any:
        if name == "_ctx":
            raise AttributeError(name)
        return getattr(self._ctx, name)


def _run_local(fn, items, workers: int, max_retries: int, idle: Callable[[], None] | None = None,
               idle_s: float = 15.0) -> Iterator[tuple[int, Any]]:
    """ProcessPoolExecutor engine, at most ``workers`` tasks in flight; ``idle()`` after every
    ``idle_s`` seconds in which no task finished.

    A dead worker breaks the whole pool (``BrokenProcessPool`` for every task in
    flight): the pool is rebuilt and those tasks are run again, one at a time
    (so that a second death is charged to the task that caused it), up to
    ``max_retries`` times each.
    """
    import multiprocessing as mp
    from collections import deque

    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else mp.get_context()
    queue = deque(range(len(items)))
    suspects: deque[int] = deque()
    attempts = [0] * len(items)
    while queue or suspects:
        started = _RecordingContext(ctx)
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=started)
        pending: dict[Any, int] = {}
        lost: list[int] = []
        clean = False
        try:
            while not lost and (queue or suspects or pending):
                source = suspects if suspects else queue
                limit = 1 if suspects else workers
                while source and len(pending) < limit and not lost:
                    i = source.popleft()
                    try:
                        fut = pool.submit(_call, fn, items[i])
                    except BrokenProcessPool:
                        source.appendleft(i)
                        lost.append(-1)  # the pool is gone; rebuild it
                        break
                    attempts[i] += 1
                    pending[fut] = i
                if not pending:
                    break
                done, _ = wait(pending, timeout=idle_s if idle is not None else None, return_when=FIRST_COMPLETED)
                if not done:
                    idle()
                    continue
                if any(isinstance(f.exception(), BrokenProcessPool) for f in done):
                    done, _ = wait(pending)  # every other task in flight fails the same way
                for fut in done:
                    i = pending.pop(fut)
                    if isinstance(fut.exception(), BrokenProcessPool):
                        lost.append(i)
                    else:
                        yield i, fut.result()  # raises the task's own exception
            clean = not pending
        finally:
            pool.shutdown(wait=clean, cancel_futures=True)
            if not clean:  # stopped early (a task raised, an interrupt): do not wait for running tasks
                for p in started.processes:
                    if p.is_alive():
                        p.terminate()
        for i in lost:
            if i < 0:
                continue
            if attempts[i] > max_retries:
                yield i, WorkerDiedError(f"task {i}: its worker process died on each of {attempts[i]} attempts")
            else:
                suspects.append(i)


@contextmanager
def ray_session(address: str | None = None, num_cpus: int | None = None) -> Iterator[Any]:
    """The ``ray`` module, connected: an already initialised Ray as it is; else
    ``ray.init(address=address)`` (a running cluster) or a local instance with
    ``num_cpus`` CPUs, shut down on exit.

    Raises:
        ExtraMissingError: Ray is not installed (names the ``ray`` extra).
    """
    ray = require_extra("ray", "ray", "the Ray engine (--engine ray)")
    if ray.is_initialized():
        yield ray
        return
    kwargs: dict[str, Any] = dict(include_dashboard=False, logging_level="WARNING", log_to_driver=True)
    if address:
        ray.init(address=address, **kwargs)
    else:
        ray.init(num_cpus=num_cpus, **kwargs)
    try:
        yield ray
    finally:
        ray.shutdown()


def _run_ray(fn, items, address: str | None, workers: int | None, max_retries: int,
             idle: Callable[[], None] | None = None, idle_s: float = 15.0) -> Iterator[tuple[int, Any]]:
    with ray_session(address, workers) as ray:
        remote = ray.remote(num_cpus=1, max_retries=max_retries, retry_exceptions=False)(_call)
        fn_ref = ray.put(fn)
        refs = {remote.remote(fn_ref, item): i for i, item in enumerate(items)}
        try:
            while refs:
                done, _ = ray.wait(list(refs), num_returns=1, timeout=idle_s if idle is not None else None)
                if not done:
                    idle()
                for ref in done:
                    i = refs.pop(ref)
                    try:
                        value = ray.get(ref)
                    except ray.exceptions.RayTaskError as exc:  # the task raised: re-raise its cause
                        cause = getattr(exc, "cause", None)
                        raise (cause if isinstance(cause, BaseException) else exc) from None
                    except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError,
                            ray.exceptions.LocalRayletDiedError) as exc:
                        value = WorkerDiedError(f"task {i}: its worker died on each of {max_retries + 1} "
                                                f"attempts ({type(exc).__name__})")
                    yield i, value
        finally:
            for ref in refs:
                ray.cancel(ref, force=True)


def run_tasks(fn: Callable[[Any], Any], items: Sequence[Any], *, engine: str = "local", address: str | None = None,
              workers: int | None = None, max_retries: int = 1, idle: Callable[[], None] | None = None,
              idle_s: float = 15.0) -> Iterator[tuple[int, Any]]:
    """``fn(item)`` for every item on an engine; yields ``(index, value)`` as tasks finish.

    Args:
        fn: a module-level function (pickled by reference; workers import its module).
        items: picklable arguments, one task each (submitted in this order).
        engine: ``"local"`` (ProcessPoolExecutor on this machine) or ``"ray"``.
        address: Ray cluster address (``"auto"``, ``"HEAD_IP:6379"``, ``"ray://..."``);
            ``None``: an initialised Ray or a new local instance.
        workers: local processes / CPUs of a new local Ray instance (default: all CPUs).
        max_retries: runs of a task again after its worker died.
        idle: called (in this process) after every ``idle_s`` seconds in which no task finished,
            e.g. a progress line of a long plan.
        idle_s: the seconds of ``idle``.

    Yields:
        ``(i, fn(items[i]))``; a task whose worker died on every attempt yields a
        :class:`WorkerDiedError` as its value. An exception ``fn`` raises is
        raised here (the remaining tasks are cancelled).

    Raises:
        ExtraMissingError: ``engine="ray"`` without the ``ray`` extra.
    """
    _check_engine(engine)
    if address is not None and engine != "ray":
        raise ValueError("address: only with engine='ray'")
    items = list(items)
    if not items:
        return iter(())
    if engine == "ray":
        require_extra("ray", "ray", "the Ray engine (--engine ray)")  # fail before the first next()
        return _run_ray(fn, items, address, workers if workers is None else _default_workers(workers), max_retries,
                        idle, idle_s)
    return _run_local(fn, items, _default_workers(workers), max_retries, idle, idle_s)


# ---------------------------------------------------------------------------
# Cells, results file, resume
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class CellRecord:
    """One line of ``results.jsonl``.

    Attributes:
        cell: the cell.
        line: the JSON object (``cell_id``, ``cell``, ``status``, ``error`` and,
            for ``status == "ok"``, the :class:`EvaluationResult` fields).
    """

    cell: Cell
    line: Mapping[str, Any]

    @property
    def ok(self) -> bool:
        return self.line.get("status") == "ok"

    def result(self) -> Any:
        """The :class:`EvaluationResult` (raises ``ValueError`` for an error line)."""
        from .evaluation import EvaluationResult

        if not self.ok:
            err = self.line.get("error") or {}
            raise ValueError(f"cell {self.cell.label}: no result ({err.get('type')}: {err.get('message')})")
        return EvaluationResult.from_dict({k: v for k, v in self.line.items() if k not in LINE_KEYS})


def read_results(path: str | os.PathLike) -> tuple[list[dict[str, Any]], int]:
    """The complete lines of a ``results.jsonl`` (first occurrence of each cell id) and
    the number of lines dropped (a half-written last line, duplicates, garbage)."""
    lines: list[dict[str, Any]] = []
    dropped = 0
    seen = set()
    if not os.path.exists(path):
        return lines, 0
    with open(path, encoding="utf-8") as fh:
        for text in fh:
            if not text.endswith("\n"):
                dropped += 1  # cut mid-write
                continue
            try:
                d = json.loads(text)
            except ValueError:
                dropped += 1
                continue
            if not isinstance(d, dict) or "cell_id" not in d or d.get("status") not in ("ok", "error") \
                    or d["cell_id"] in seen:
                dropped += 1
                continue
            seen.add(d["cell_id"])
            lines.append(d)
    return lines, dropped


def _rewrite(path: str, lines: Sequence[Mapping[str, Any]]) -> None:
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as fh:
        for d in lines:
            fh.write(json.dumps(d, allow_nan=False) + "\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def run_cells(cells: Sequence[Cell], *, engine: str = "local", address: str | None = None,
              workers: int | None = None, out: str | os.PathLike | None = None, retry_errors: bool = False,
              fn: Callable[[Cell], Mapping[str, Any]] = evaluate_cell, max_retries: int = 1,
              progress: Callable[[str], None] | None = None) -> list[CellRecord]:
    """Run cells on an engine, streaming their lines into ``out`` and resuming from it.

    Args:
        cells: the cells (distinct ids).
        engine, address, workers, max_retries: as for :func:`run_tasks`.
        out: the ``results.jsonl`` path (``None``: nothing written, nothing resumed).
            Lines already there are kept and their cells not run again; a
            half-written line is dropped (the file is rewritten without it).
        retry_errors: also run again the cells recorded with ``status: "error"``.
        fn: ``cell -> EvaluationResult.to_dict()``-like mapping (default
            :func:`evaluate_cell`); a module-level function.
        progress: line printer (one line per finished cell).

    Returns:
        One :class:`CellRecord` per cell, in the order of ``cells``.
    """
    cells = list(cells)
    ids = [c.id for c in cells]
    if len(set(ids)) != len(ids):
        raise ValueError("cells: duplicate cells (same keys)")
    by_id = dict(zip(ids, cells))
    have: dict[str, dict[str, Any]] = {}
    fh = None
    if out is not None:
        out = os.fspath(out)
        os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
        lines, dropped = read_results(out)
        if retry_errors:
            dropped += sum(1 for d in lines if d["status"] == "error")
            lines = [d for d in lines if d["status"] == "ok"]
        if dropped:
            _rewrite(out, lines)
        have = {d["cell_id"]: d for d in lines}
        if progress is not None and lines:
            n_here = sum(1 for i in ids if i in have)
            progress(f"resuming {out}: {n_here}/{len(cells)} cells already done"
                     + (f", {dropped} incomplete line(s) dropped" if dropped else "")
                     + (f", {len(lines) - n_here} line(s) of other cells kept" if len(lines) > n_here else ""))
        fh = open(out, "a", encoding="utf-8")
    todo = [c for c in cells if c.id not in have]
    t0 = time.perf_counter()
    try:
        from functools import partial

        for k, (i, line) in enumerate(run_tasks(partial(guarded, fn), todo, engine=engine, address=address,
                                                workers=workers, max_retries=max_retries), 1):
            c = todo[i]
            if isinstance(line, WorkerDiedError):
                line = {"cell_id": c.id, "cell": c.keys(), "status": "error",
                        "error": {"type": "WorkerDiedError", "message": str(line), "traceback": ""}}
            have[c.id] = line
            if fh is not None:
                fh.write(json.dumps(line, allow_nan=False) + "\n")
                fh.flush()
            if progress is not None:
                what = (f"{line.get('wall_time_s', 0.0):6.1f} s" if line["status"] == "ok"
                        else f"ERROR {line['error']['type']}: {line['error']['message'][:80]}")
                progress(f"[{len(cells) - len(todo) + k:3d}/{len(cells)}] {time.perf_counter() - t0:7.1f} s  "
                         f"{c.id}  {c.label:<50s} {what}")
    finally:
        if fh is not None:
            fh.close()
    return [CellRecord(by_id[i], have[i]) for i in ids]


# ---------------------------------------------------------------------------
# Summary
# ---------------------------------------------------------------------------


def _short_labels(cells: Sequence[Cell]) -> dict[str, str]:
    """``cell id -> controller[variant] scenario`` plus the overrides/params that differ between cells."""
    def varying(name):
        keys = sorted({k for c in cells for k in getattr(c, name)})
        return [k for k in keys if len({json.dumps(getattr(c, name).get(k), sort_keys=True) for c in cells}) > 1]

    ov, pa = varying("overrides"), varying("params")
    seeds_vary = len({c.seeds for c in cells}) > 1
    out = {}
    for c in cells:
        parts = [f"{c.controller}[{c.variant}]", os.path.basename(c.scenario)]
        parts += [f"{k}={c.overrides[k]}" for k in ov if k in c.overrides]
        parts += [f"{k}={c.params[k]}" for k in pa if k in c.params]
        if seeds_vary:
            parts.append(f"seeds={','.join(map(str, c.seeds))}")
        out[c.id] = " ".join(parts)
    return out


def summary_table(records: Sequence[CellRecord]) -> str:
    """Text tables of the sweep: per cell and follower, the separation and bearing
    errors (mean ± sample std over the cell's completed seeds), diverged seeds,
    collisions; error cells with their message."""
    ok = [r for r in records if r.ok]
    followers: list[str] = []
    for r in ok:
        for f in r.line["per_follower"]:
            if f not in followers:
                followers.append(f)
    labels = _short_labels([r.cell for r in records])
    lab_w = max([len(v) for v in labels.values()] + [4])
    out = []
    for key, title in (("separation_error_m", "separation error (m), mean ± std over seeds"),
                       ("bearing_error_rad", "bearing error (rad), mean ± std over seeds")):
        out.append(title)
        head = f"  {'cell':<{lab_w}}  " + "".join(f"{f:>18}" for f in followers) + "  diverged  collisions"
        out.append(head)
        out.append("  " + "-" * (len(head) - 2))
        for r in ok:
            pf = r.line["per_follower"]
            cols = "".join(f"{mean_std_text(pf[f][key], pf[f][key + '_std']) if f in pf else '':>18}"
                           for f in followers)
            out.append(f"  {labels[r.cell.id]:<{lab_w}}  {cols}  {r.line['diverged']['count']:>4d}/{len(r.cell.seeds):<3d}"
                       f"  {r.line['collisions']['total']:>10d}")
        out.append("")
    bad = [r for r in records if not r.ok]
    if bad:
        out.append(f"errors ({len(bad)} cell(s)):")
        for r in bad:
            e = r.line.get("error") or {}
            out.append(f"  {r.cell.id}  {r.cell.label}: {e.get('type')}: {e.get('message')}")
    out.append(f"{len(ok)}/{len(records)} cells ok")
    return "\n".join(out)


def run_sweep(spec: str | os.PathLike | Mapping[str, Any] | SweepSpec, out_dir: str | os.PathLike | None = None, *,
              engine: str = "local", address: str | None = None, workers: int | None = None,
              retry_errors: bool = False, progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Load a sweep, run it with :func:`run_cells`, write ``results.jsonl`` and ``summary.txt``.

    Args:
        spec: sweep file, mapping or :class:`SweepSpec`.
        out_dir: output folder (default ``sweep_out/<name>``); running again with
            the same folder resumes.

    Returns:
        ``{"records": [CellRecord], "results": path, "summary": path, "table": text, "wall_time_s": s}``
    """
    spec = load_sweep(spec)
    cells = spec.expand()
    out_dir = os.fspath(out_dir) if out_dir is not None else os.path.join("sweep_out", spec.name)
    os.makedirs(out_dir, exist_ok=True)
    results = os.path.join(out_dir, "results.jsonl")
    if progress is not None:
        progress(f"rise-formation sweep {spec.name}: {len(cells)} cells on engine {engine!r}"
                 + (f" at {address}" if address else "") + f" -> {results}")
    t0 = time.perf_counter()
    records = run_cells(cells, engine=engine, address=address, workers=workers, out=results,
                        retry_errors=retry_errors, progress=progress)
    table = summary_table(records)
    summary = os.path.join(out_dir, "summary.txt")
    with open(summary, "w", encoding="utf-8") as fh:
        fh.write(f"sweep {spec.name}: {len(cells)} cells\n\n{table}\n")
    return {"records": records, "results": results, "summary": summary, "table": table,
            "wall_time_s": time.perf_counter() - t0}


def strip_timing(line: Mapping[str, Any]) -> dict[str, Any]:
    """A results line without its wall-clock field (what two engines' runs share bit for bit)."""
    return {k: v for k, v in line.items() if k != "wall_time_s"}

