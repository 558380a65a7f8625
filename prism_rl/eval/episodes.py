"""Batched evaluation episodes on a fixed scenario list -> per-episode records -> Table 2 summary.

Protocol (paired across policies):

1. :func:`make_eval_scenarios` draws ``N`` scenarios from ``np.random.default_rng(eval_seed)`` for
   the setting's :class:`~prism_rl.sim.SimConfig`.
2. The env replays that list (``CrowdNavEnv(scenarios=...)``); its global cursor hands scenario
   ``k`` to the ``k``-th reset, whatever the policy, and ``env.scenario_index[i]`` says which one
   env ``i`` plays.
3. :func:`run_episodes` steps all envs together with batched auto-reset
   (``env.step_and_maybe_reset``), records each episode whose index is ``< N`` when it ends and
   stops once all ``N`` are recorded (episodes started on replayed indices ``>= N`` are dropped).
   So every policy plays exactly the same ``N`` episodes, and records can be paired by ``episode``.

Record fields: :data:`RECORD_FIELDS`. Table 2 columns and their definitions: :data:`TABLE2_METRICS`
and :func:`metric_terms`.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from prism_rl import keys
from prism_rl.io import atomic_write_text

__all__ = [
    "RECORD_FIELDS",
    "TABLE2_METRICS",
    "EXTRA_METRICS",
    "METRICS",
    "make_eval_scenarios",
    "run_episodes",
    "check_records",
    "metric_terms",
    "summarize",
    "write_records_csv",
    "read_records_csv",
]

#: Columns of ``records.csv``, in order. ``policy`` is the method label (``prism`` or
#: ``prism:z_zeroed``), ``seed`` the training seed, ``episode`` the index in the evaluation list.
RECORD_FIELDS = (
    "setting", "policy", "seed", "eval_seed", "episode", "scenario_seed", "num_humans", "num_boxes",
    "outcome", "success", "collision_human", "collision_obstacle", "timeout",
    "nav_time", "path_length", "min_human_distance", "intrusion_ratio", "return",
)
_INT_FIELDS = ("seed", "eval_seed", "episode", "scenario_seed", "num_humans", "num_boxes",
               "success", "collision_human", "collision_obstacle", "timeout")
_FLOAT_FIELDS = ("nav_time", "path_length", "min_human_distance", "intrusion_ratio", "return")

#: The paper's Table 2 columns, in its order.
TABLE2_METRICS = ("success", "collision", "collision_human", "collision_obstacle", "timeout",
                  "nav_time", "path_length")
#: Also summarised (not in the paper's table).
EXTRA_METRICS = ("min_human_distance", "intrusion_ratio", "return")
METRICS = TABLE2_METRICS + EXTRA_METRICS


# ================================================================================ file writes



# ================================================================================== scenarios
def make_eval_scenarios(sim_config, num_episodes: int, eval_seed: int) -> list:
    """``num_episodes`` scenarios drawn in order from ``np.random.default_rng(eval_seed)``.

    ``sim_config`` is the setting's :class:`~prism_rl.sim.SimConfig` (``env.config``). The same
    arguments give the same list; a longer list starts with the shorter one.
    """
    from prism_rl.sim import sample_scenario

    if not isinstance(num_episodes, int) or num_episodes < 1:
        raise ValueError(f"episodes={num_episodes!r} must be an int >= 1")
    rng = np.random.default_rng(eval_seed)
    return [sample_scenario(rng, sim_config) for _ in range(num_episodes)]


# =================================================================================== episodes
def _base_env(env):
    base = env
    while hasattr(base, "base_env"):
        base = base.base_env
    return base


@torch.no_grad()
def run_episodes(
    env,
    policy: Callable,
    num_episodes: int,
    *,
    deterministic: bool = True,
    max_batched_steps: int = 0,
    metadata: Mapping[str, Any] | None = None,
    progress: str | None = None,
) -> list[dict[str, Any]]:
    """Play scenarios ``0 .. num_episodes - 1`` of ``env``'s replay list once each; one record each.

    Args:
        env: a :class:`~prism_rl.envs.CrowdNavEnv` built with ``scenarios`` (at least
            ``num_episodes`` of them), or a ``TransformedEnv`` over one. Batch ``[E]``; it is reset here.
        policy: reads the env's tensordict ``[E]`` and writes ``"action"`` (a TensorDictModule, e.g.
            the trained actor; recurrent state through the env's primer).
        num_episodes: ``N``; episodes whose scenario index is ``>= N`` are not recorded.
        deterministic: run under ``ExplorationType.DETERMINISTIC`` (argmax / mean actions), else RANDOM.
        max_batched_steps: safety cap on batched steps (0: ``(ceil(N / E) + 1) * (time limit + 1)``,
            more than the env's time limit can ever need).
        metadata: fields copied into every record (e.g. ``setting``, ``policy``, ``seed``, ``eval_seed``).
        progress: a label: show a tqdm bar on stderr (episodes done, rate, ETA, success so far);
            None: silent.

    Returns:
        ``N`` records ordered by ``episode``: :data:`RECORD_FIELDS` (those ``metadata`` gives, and
        ``episode``, ``scenario_seed``, ``num_humans``, ``num_boxes``, the outcome flags as 0/1,
        ``outcome``, the env's final episode statistics and the undiscounted ``return``).

    Raises:
        ValueError: the env replays no scenario list, or a shorter one than ``num_episodes``.
        RuntimeError: not every episode ended within ``max_batched_steps``.
    """
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    base = _base_env(env)
    scenarios = getattr(base, "scenarios", None)
    if scenarios is None:
        raise ValueError("run_episodes needs an env replaying a scenario list: CrowdNavEnv(scenarios=[...])")
    if not isinstance(num_episodes, int) or num_episodes < 1:
        raise ValueError(f"num_episodes={num_episodes!r} must be an int >= 1")
    if len(scenarios) < num_episodes:
        raise ValueError(f"the env replays {len(scenarios)} scenarios, fewer than num_episodes={num_episodes}")
    n = int(env.batch_size[0])
    if max_batched_steps <= 0:
        max_batched_steps = (math.ceil(num_episodes / n) + 1) * (base.config.max_steps + 1)
    meta = dict(metadata or {})
    records: list[dict[str, Any] | None] = [None] * num_episodes
    remaining = num_episodes
    returns = torch.zeros(n, dtype=torch.float64)
    mode = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
    from tqdm import tqdm

    successes = 0
    td = env.reset()
    playing = base.scenario_index.copy()  # scenario index of each env's current episode
    with set_exploration_type(mode), tqdm(total=num_episodes, desc=progress, unit="episode", file=sys.stderr,
                                          disable=progress is None, dynamic_ncols=True) as bar:
        for _ in range(max_batched_steps):
            td = policy(td)
            out, td = env.step_and_maybe_reset(td)
            nxt = out.get("next")
            returns += nxt.get(keys.REWARD).reshape(n).to(torch.float64).cpu()
            done = nxt.get(keys.DONE).reshape(n).cpu().numpy()
            if done.any():
                ended = np.flatnonzero(done)
                stats = {name: nxt.get((keys.EPISODE, name)).reshape(n).cpu().numpy() for name in keys.EPISODE_STATS}
                for i in ended:
                    k = int(playing[i])
                    if 0 <= k < num_episodes and records[k] is None:
                        records[k] = _record(k, scenarios[k], {name: v[i] for name, v in stats.items()},
                                             float(returns[i]), meta)
                        remaining -= 1
                        successes += records[k]["success"]
                        bar.set_postfix(success=f"{successes / (num_episodes - remaining):.2f}", refresh=False)
                        bar.update(1)
                returns[torch.from_numpy(done)] = 0.0
                playing = base.scenario_index.copy()  # the auto-reset has moved the ended envs on
                if remaining == 0:
                    break
    if remaining:
        missing = [k for k, r in enumerate(records) if r is None]
        raise RuntimeError(f"{remaining} of {num_episodes} episodes did not end within max_batched_steps="
                           f"{max_batched_steps} (first missing: {missing[:5]})")
    return records  # type: ignore[return-value]


def _record(k: int, scenario, stats: Mapping[str, Any], ret: float, meta: Mapping[str, Any]) -> dict[str, Any]:
    rec = {name: meta.get(name) for name in RECORD_FIELDS if name in meta}
    rec.update(episode=k, scenario_seed=int(scenario.seed), num_humans=int(scenario.num_humans),
               num_boxes=int(scenario.num_boxes))
    flags = {name: int(bool(stats[name])) for name in keys.EPISODE_OUTCOMES}
    rec.update(flags)
    ended = [name for name, f in flags.items() if f]
    rec["outcome"] = ended[0] if len(ended) == 1 else "+".join(ended) or "none"
    for name in keys.EPISODE_METRICS:
        rec[name] = float(stats[name])
    rec["return"] = ret
    return rec


# ==================================================================================== metrics
def check_records(records: Sequence[Mapping[str, Any]]) -> None:
    """Raise ``ValueError`` unless every record has exactly one outcome flag set.

    The message names the record (``episode``) and its flags.
    """
    if len(records) == 0:
        raise ValueError("no episode records")
    for rec in records:
        missing = [name for name in keys.EPISODE_OUTCOMES + ("nav_time", "path_length") if name not in rec]
        if missing:
            raise ValueError(f"episode record {rec.get('episode', '?')} lacks field(s) {missing}")
        flags = {name: int(rec[name]) for name in keys.EPISODE_OUTCOMES}
        if sum(flags.values()) != 1:
            raise ValueError(f"episode {rec.get('episode', '?')}: exactly one of {', '.join(keys.EPISODE_OUTCOMES)} "
                             f"must be set, got {flags}")


def metric_terms(records: Sequence[Mapping[str, Any]], metric: str) -> tuple[np.ndarray, np.ndarray]:
    """Per-episode numerator and denominator of ``metric``: ``value = sum(x) / sum(w)``.

    Definitions (the paper, section 4.2, and HEIGHT's evaluation):

    - ``success``: reached the goal without collision (x = success flag, w = 1);
    - ``collision``: ended in a collision with a human or with an obstacle (walls included);
      ``collision_human`` / ``collision_obstacle`` split it (they add up to ``collision``);
    - ``timeout``: neither reached the goal nor collided within the time limit;
      the four outcome rates add up to 1;
    - ``nav_time`` (s) and ``path_length`` (summed robot displacement, m): means over the
      *successful* episodes only (x = value * success, w = success);
    - ``min_human_distance`` (m): mean over episodes that had humans (its value is NaN without);
    - ``intrusion_ratio`` (fraction of steps closer than 0.25 m to a human) and ``return``: means
      over all episodes.

    Returns:
        ``x`` and ``w``, both ``[len(records)]`` float64.
    """
    if metric not in METRICS:
        raise ValueError(f"metric={metric!r} unknown; allowed: {', '.join(METRICS)}")

    def col(name):
        return np.asarray([float(r[name]) for r in records], dtype=np.float64)

    ones = np.ones(len(records))
    if metric in keys.EPISODE_OUTCOMES:
        return col(metric), ones
    if metric == "collision":
        return np.clip(col("collision_human") + col("collision_obstacle"), 0.0, 1.0), ones
    if metric in ("nav_time", "path_length"):
        success = col("success")
        return col(metric) * success, success
    if metric == "min_human_distance":
        v = col(metric)
        finite = np.isfinite(v)
        return np.where(finite, v, 0.0), finite.astype(np.float64)
    return col(metric), ones


def summarize(records: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    """Table 2 (and extra) metrics of ``records`` (see :func:`metric_terms`), plus ``episodes``.

    A mean over an empty set (``nav_time`` without a success) is NaN.
    """
    check_records(records)
    out: dict[str, float] = {"episodes": float(len(records))}
    for metric in METRICS:
        if metric == "return" and any("return" not in r for r in records):
            continue
        x, w = metric_terms(records, metric)
        out[metric] = float(x.sum() / w.sum()) if w.sum() > 0 else float("nan")
    return out


# ================================================================================== CSV files
def write_records_csv(path: str | os.PathLike, records: Iterable[Mapping[str, Any]]) -> Path:
    """Atomically write records as CSV with the :data:`RECORD_FIELDS` header (missing fields empty)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(RECORD_FIELDS), extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for rec in records:
        writer.writerow({k: ("" if rec.get(k) is None else rec.get(k)) for k in RECORD_FIELDS})
    return atomic_write_text(path, buf.getvalue())


#: per-episode flags: exactly 0 or 1
_FLAG_FIELDS = keys.EPISODE_OUTCOMES
#: float fields that may hold NaN (no human in the episode)
_NAN_FIELDS = ("min_human_distance",)
#: columns every row must fill
_REQUIRED_FIELDS = ("policy", "setting", "episode") + keys.EPISODE_OUTCOMES


def read_records_csv(path: str | os.PathLike) -> list[dict[str, Any]]:
    """Records from a CSV written by :func:`write_records_csv` (typed: ints, floats, strings).

    Every row is checked: as many cells as the header, the required columns filled, integers and
    0/1 outcome flags where expected, finite floats (NaN only in ``min_human_distance``).

    Raises:
        ValueError: naming the file, the row (line number) and the bad cell: a cut or otherwise
            malformed file.
    """
    path = Path(path)
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        header = reader.fieldnames or []
        missing = [name for name in _REQUIRED_FIELDS if name not in header]
        if missing:
            raise ValueError(f"{path}: not a records file, column(s) {missing} missing")
        rows = []
        try:
            for row in reader:
                rows.append(_parse_record(row, len(header), f"{path}, line {reader.line_num}"))
        except csv.Error as err:
            raise ValueError(f"{path}, line {reader.line_num}: malformed CSV ({err})") from None
    return rows


def _parse_record(row: Mapping[str | None, Any], width: int, where: str) -> dict[str, Any]:
    if None in row or any(v is None for v in row.values()):
        cells = width + len(row.get(None) or []) - sum(v is None for v in row.values())
        raise ValueError(f"{where}: {cells} cells, the header has {width} (a cut or malformed file)")
    rec: dict[str, Any] = {}
    for k, v in row.items():
        if v == "" and k in _REQUIRED_FIELDS:
            raise ValueError(f"{where}: {k} is empty")
        if k in _INT_FIELDS:
            if v == "":
                rec[k] = None
                continue
            try:
                number = float(v)
            except ValueError:
                raise ValueError(f"{where}: {k}={v!r} is not an integer") from None
            if not (math.isfinite(number) and number.is_integer()):
                raise ValueError(f"{where}: {k}={v!r} is not an integer")
            rec[k] = int(number)
            if k in _FLAG_FIELDS and rec[k] not in (0, 1):
                raise ValueError(f"{where}: {k}={v!r} must be 0 or 1")
        elif k in _FLOAT_FIELDS:
            if v == "":
                rec[k] = float("nan")
                continue
            try:
                rec[k] = float(v)
            except ValueError:
                raise ValueError(f"{where}: {k}={v!r} is not a number") from None
            if not math.isfinite(rec[k]) and not (k in _NAN_FIELDS and math.isnan(rec[k])):
                raise ValueError(f"{where}: {k}={v!r} must be finite")
        else:
            rec[k] = v
    return rec


def write_json(path: str | os.PathLike, payload: Mapping[str, Any]) -> Path:
    """Atomic JSON (NaN written as ``NaN``, as Python's json reads it back)."""
    return atomic_write_text(path, json.dumps(payload, indent=2, default=str) + "\n")
