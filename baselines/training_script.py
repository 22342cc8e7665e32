"""What the training scripts of ``baselines/`` share: the seeds, the config file, the recorded command,
the machine note and the final evaluation of the written model folder.

Each ``train_*.py`` trains with its own library and writes a model folder
(:mod:`rise_formation_env.learning.model_folders`); around that:

* :func:`load_config`: a frozen dataclass of training keys from a YAML file (``yaml.safe_load``),
  command-line flags on top, unknown keys and bad values as a ``SystemExit`` naming the file;
* :func:`command_line`: the command as typed, recorded in ``meta.json`` (``command``);
* :func:`machine_text`: the CPUs and the load average at the end (``meta.json`` ``extra.machine``);
* :func:`evaluate_folder`: the folder scored through ``load_policy`` by
  :func:`rise_formation_env.evaluate` on the evaluation seeds, the table printed and the metrics file
  written (the schema of ``rise-formation evaluate --json``).

Training reset seeds are ``TRAIN_SEED_BASE + SEED_STRIDE * seed + n`` (:func:`train_seed_range`), far
from the evaluation seeds (:data:`DEFAULT_EVAL_SEEDS`, those of the leaderboard).
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shlex
import sys
from typing import Any, Mapping, Sequence

__all__ = ["TRAIN_SEED_BASE", "SEED_STRIDE", "DEFAULT_EVAL_SEEDS", "train_seed_range", "check_run_counts",
           "replicate_fields", "load_config",
           "command_line", "machine_text", "evaluate_folder"]

#: first training reset seed; evaluation seeds (leaderboard: 100-104) stay far below it.
TRAIN_SEED_BASE = 1_000_000
#: reset seeds of one training run: ``TRAIN_SEED_BASE + SEED_STRIDE * seed + n``, ``n < SEED_STRIDE``.
SEED_STRIDE = 1000
#: the evaluation seeds of the leaderboard.
DEFAULT_EVAL_SEEDS = "100-104"


def train_seed_range(seed: int, n: int) -> range:
    """The ``n`` training reset seeds of run seed ``seed``."""
    start = TRAIN_SEED_BASE + SEED_STRIDE * seed
    return range(start, start + n)


def replicate_fields(name: str, seed: int) -> dict:
    """``meta.json``'s ``train_seed`` and ``replicate_of`` for the model folder ``name`` trained with run
    seed ``seed``: a folder named ``<model>-seed<k>`` trained with ``--seed k`` is a replicate of
    ``<model>`` (the shipped run, seed 0), which the leaderboard aggregates into one row; any other
    name is a run of its own (``replicate_of`` ``None``)."""
    m = re.fullmatch(r"(.+)-seed(\d+)", name)
    of = m.group(1) if m is not None and int(m.group(2)) == seed and seed != 0 else None
    return {"train_seed": int(seed), "replicate_of": of}


def check_run_counts(config: Any, minimums: Mapping[str, int], runs: str) -> None:
    """The common checks of a training config: each field of ``minimums`` an integer >= its minimum,
    ``seed`` an integer in ``[0, SEED_STRIDE)`` and the field ``runs`` (reset seeds per run) at most
    ``SEED_STRIDE``, so that two runs' training seeds never overlap; a ``ValueError`` naming the field."""
    for name, lo in minimums.items():
        v = getattr(config, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise ValueError(f"{name}: an integer >= {lo}, got {v!r}")
    seed = config.seed
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < SEED_STRIDE:
        raise ValueError(f"seed: an integer in [0, {SEED_STRIDE - 1}], got {seed!r}")
    if getattr(config, runs) > SEED_STRIDE:
        raise ValueError(f"{runs}: at most {SEED_STRIDE}, got {getattr(config, runs)}")


def load_config(cls: type, path: str | None, overrides: Mapping[str, Any], *, script: str) -> Any:
    """``cls(**keys)`` from the YAML file ``path`` (or the defaults) with the ``overrides`` that are not
    ``None`` on top.

    Raises:
        SystemExit: ``script: ...`` naming the file for a missing file, a file that is not a mapping,
            unknown keys (with the allowed ones) or a value ``cls`` refuses (its ``ValueError``).
    """
    import yaml

    data: dict = {}
    if path is not None:
        if not os.path.isfile(path):
            raise SystemExit(f"{script}: --config: no such file {path!r}")
        with open(path, encoding="utf-8") as fh:
            data = yaml.safe_load(fh) or {}
        if not isinstance(data, dict):
            raise SystemExit(f"{script}: {path}: a mapping of training keys expected")
    data.update({k: v for k, v in overrides.items() if v is not None})
    where = path or "config"
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise SystemExit(f"{script}: {where}: unknown keys {unknown}; allowed: {names}")
    try:
        return cls(**data)
    except ValueError as exc:
        raise SystemExit(f"{script}: {where}: {exc}") from None


def command_line(script: str, argv: Sequence[str] | None) -> str:
    """``python baselines/SCRIPT ARGS`` (shell-quoted; ``argv`` ``None``: this process's arguments)."""
    args = argv if argv is not None else sys.argv[1:]
    return " ".join([f"python baselines/{script}"] + [shlex.quote(a) for a in args])


def machine_text() -> str:
    """The machine a training ran on, for ``meta.json``: CPUs and the load average at the end."""
    try:
        load = os.getloadavg()
    except OSError:  # pragma: no cover
        load = (float("nan"),) * 3
    return (f"{os.cpu_count()} CPUs, load average at the end {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} "
            "(shared machine: other jobs ran during training, so the wall time is an upper bound)")


def evaluate_folder(folder: str, scenario: Any, seeds: Any, *, max_cycles: int | None = None,
                    metrics_file: str = "metrics.json", extra: Mapping[str, Any] | None = None,
                    title: str | None = None, show: bool = True, keep_histories: bool = True
                    ) -> tuple[Any, dict]:
    """Score the model folder ``folder`` on ``scenario`` and ``seeds`` and write ``folder/metrics_file``.

    Args:
        folder: the model folder just written (loaded with ``load_policy``).
        scenario, seeds: of :func:`rise_formation_env.evaluate`; ``max_cycles``: shorter episodes.
        metrics_file: the file name in ``folder``.
        extra: keys written over the result's (e.g. ``controller``, ``variant``); ``None``: the file is
            :meth:`EvaluationResult.to_json`'s.
        title: of the printed table; ``show``: print it.
        keep_histories: as for ``evaluate``.

    Returns:
        ``(result, metrics)``: the :class:`~rise_formation_env.bench.evaluation.EvaluationResult` and the
        JSON object written.
    """
    import rise_formation_env as rfe
    from rise_formation_env.learning.model_folders import load_policy

    over = {} if max_cycles is None else {"max_cycles": int(max_cycles)}
    kw = {} if keep_histories else {"keep_histories": False}
    result = rfe.evaluate(load_policy(folder), scenario, seeds, **kw, **over)
    if show:
        print(result.table(title=title))
    path = os.path.join(folder, metrics_file)
    if extra is None:
        metrics = json.loads(result.to_json(path))
    else:
        metrics = json.loads(result.to_json())
        metrics.update(extra)
        with open(path, "w", encoding="utf-8") as fh:
            json.dump(metrics, fh, indent=2)
    return result, metrics
