"""One headroom cell: the model-predictive planner under one crowd model on a fixed scenario list.

A cell is a crowd model x an env configuration (setting, ``robot_visible_fraction``, goal distance,
...). Its scenarios are :func:`prism_rl.eval.episodes.make_eval_scenarios` of that env config and
``eval_seed``, replayed by :func:`prism_rl.eval.episodes.run_episodes` exactly as ``prism-eval`` does,
so every crowd model plays the same episodes and records pair episode by episode.

``crowd_model=estimated`` runs the env inside the deployed PRISM transforms
(:func:`prism_rl.transforms.prism_transforms` around the frozen encoder of ``encoder_checkpoint``)
and reads mu from the encoder's regression head on ``("prism", "z_raw")``; a human gets
``planner.nominal_mu`` until its first estimate (``alpha > 0``).

Outputs (``out_dir``): ``records.csv`` (:data:`~prism_rl.eval.episodes.RECORD_FIELDS`, ``policy`` =
``mpc:<crowd model>``), ``summary.json`` (metrics, the resolved config, wall time, mu error of the
estimates for ``estimated``).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict.nn import TensorDictModuleBase

from prism_rl import keys
from prism_rl.headroom.planner import CROWD_MODELS, MPCPlanner, PlannerConfig
from prism_rl.validation import Checker, ConfigError, from_mapping, unknown_fields

__all__ = ["HeadroomConfig", "PlannerPolicy", "run_cell", "check_cell_dir", "sim_config"]

log = logging.getLogger(__name__)


def sim_config(env: Mapping[str, Any]):
    """The validated :class:`~prism_rl.sim.SimConfig` of an env mapping (``setting`` + overrides)."""
    from prism_rl.sim import config_from_mapping

    return config_from_mapping(dict(env), prefix="env.")


@dataclass
class HeadroomConfig:
    """One headroom cell (``conf/headroom.yaml``).

    Attributes:
        crowd_model: one of :data:`~prism_rl.headroom.planner.CROWD_MODELS`.
        env: the env mapping (``conf/env/<setting>.yaml`` plus SimConfig overrides, e.g.
            ``robot_visible_fraction``, ``goal_distance``, ``time_limit``).
        episodes: scenarios played (the first ``episodes`` of the list drawn from ``eval_seed``).
        eval_seed: scenario list seed (the same as ``prism-eval``'s, so the lists match).
        num_envs: envs stepped together.
        encoder_checkpoint: the PRISM encoder for ``crowd_model=estimated``.
        prism: keyword arguments of :func:`prism_rl.transforms.prism_transforms` (``estimated`` only).
        planner: :class:`~prism_rl.headroom.planner.PlannerConfig`.
        num_threads: torch threads (``estimated``'s encoder).
    """

    crowd_model: str = "true"
    env: dict = field(default_factory=lambda: {"setting": "train"})
    episodes: int = 300
    eval_seed: int = 20240601
    num_envs: int = 16
    encoder_checkpoint: str = "docs/results/checkpoints/encoder.pt"
    prism: dict = field(default_factory=dict)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    num_threads: int = 1

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> "HeadroomConfig":
        """From the composed Hydra config: unknown fields refused (top level and ``planner``), then
        :meth:`validate`."""
        values = dict(values)
        if values.get("crowd_model") is True:  # Hydra's parser reads the bare word `true` as a boolean
            values["crowd_model"] = "true"
        unknown_fields(cls, values, "headroom")
        planner = from_mapping(PlannerConfig, values.pop("planner", None), "planner.")
        return cls(planner=planner, **values).validate()

    def validate(self) -> "HeadroomConfig":
        """Check every field before any work; one :class:`~prism_rl.validation.ConfigError` names each
        bad field and what is allowed."""
        c = Checker(self).types(skip=("planner",))
        c.one_of("crowd_model", CROWD_MODELS)
        c.at_least("episodes", 1)
        c.at_least("num_envs", 1)
        c.at_least("num_threads", 1)
        c.nonnegative("eval_seed")
        c.require("setting" in self.env, "env", "must be a mapping with a 'setting' (conf/env/*.yaml)")
        if c.ok("env"):
            try:
                sim_config(self.env)  # SimConfig validation: names the field and the allowed values
            except ConfigError as err:
                c.add(err)
        c.nested("planner")
        if self.crowd_model == "estimated":
            c.require(bool(self.encoder_checkpoint) and Path(self.encoder_checkpoint).is_file(), "encoder_checkpoint",
                      ": crowd_model=estimated needs an existing PRISM encoder checkpoint file")
        c.done()
        return self


class PlannerPolicy(TensorDictModuleBase):
    """Writes ``"action"`` ``[N]`` from :class:`MPCPlanner` for the env's world under one crowd model.

    Reads the simulator through ``base_env.world`` (privileged), and for ``estimated`` the
    transforms' ``("prism", "z_raw")`` ``[N, A, D]`` and ``("prism", "alpha")`` ``[N, A]``.
    """

    in_keys: list = []
    out_keys = [keys.ACTION]

    def __init__(self, base_env, crowd_model: str, planner: PlannerConfig, regress=None):
        super().__init__()
        if crowd_model not in CROWD_MODELS:
            raise ConfigError(f"crowd_model={crowd_model!r} unknown; allowed: {', '.join(CROWD_MODELS)}")
        self.base, self.crowd_model, self.regress = base_env, crowd_model, regress
        self.planner = MPCPlanner(base_env.config, planner)
        self.nominal = planner.nominal_mu
        self.mu_errors: list[np.ndarray] = []  # |mu_hat - mu| of estimated humans at every step

    def _mu(self, td) -> np.ndarray | None:
        crowd = self.base.world.crowd
        if self.crowd_model == "constant_velocity":
            return None
        if self.crowd_model == "true":
            return np.nan_to_num(crowd.stiffness, nan=self.nominal)
        mu = np.full(crowd.stiffness.shape, self.nominal)
        if self.crowd_model == "estimated":
            z = td.get(keys.PRISM_Z_RAW)[:, 1:]  # agents slot j + 1 is human j
            est = (td.get(keys.PRISM_ALPHA)[:, 1:] > 0).cpu().numpy() & crowd.present
            with torch.no_grad():
                mu_hat = self.regress(z).cpu().numpy().astype(float)
            mu = np.where(est, mu_hat, mu)
            if est.any():
                self.mu_errors.append(np.abs(mu_hat - crowd.stiffness)[est])
        return mu

    def forward(self, td):
        actions = self.planner.act(self.base.world, self._mu(td))
        td.set(keys.ACTION, torch.as_tensor(actions, dtype=torch.int64, device=td.device))
        return td


def _make_env(cfg: HeadroomConfig, scenarios, num_envs: int):
    """The replaying env (+ PRISM transforms for ``estimated``) and the regression head."""
    from prism_rl.envs import make_env

    # privileged: the planner is handed the ground truth (true mu, who sees the robot)
    base = make_env(dict(cfg.env), num_envs=num_envs, seed=cfg.eval_seed, scenarios=scenarios, privileged=True)
    if cfg.crowd_model != "estimated":
        return base, base, None
    from torchrl.envs import TransformedEnv

    from prism_rl.train.checkpoint import load_encoder
    from prism_rl.transforms import prism_transforms

    encoder = load_encoder(cfg.encoder_checkpoint)
    inner = getattr(encoder, "encoder", encoder)
    if not hasattr(inner, "regress"):
        raise ConfigError(f"encoder_checkpoint={cfg.encoder_checkpoint!r}: the encoder has no regression head "
                          "(crowd_model=estimated reads mu from it; a PRISM encoder trained with the Reg term has one)")
    return TransformedEnv(base, prism_transforms(encoder, **dict(cfg.prism))), base, inner.regress


def check_cell_dir(cfg: HeadroomConfig, out_dir) -> None:
    """``FileExistsError`` when ``out_dir`` holds a headroom cell of another config (never overwritten)."""
    _finished(cfg, out_dir)


def _finished(cfg: HeadroomConfig, out_dir) -> dict[str, Any] | None:
    """The summary of ``out_dir`` when it holds this very cell (same config) with its records, else None
    (``FileExistsError`` when it holds another cell)."""
    import json

    if out_dir is None:
        return None
    summary_path, records_path = Path(out_dir) / "summary.json", Path(out_dir) / "records.csv"
    if not (summary_path.is_file() and records_path.is_file()):
        return None
    summary = json.loads(summary_path.read_text())

    def plain(x):
        return json.dumps(x, sort_keys=True, default=str)

    # the env compared as the SimConfig it resolves to (a regime name or an explicit value: the same cell)
    ours = {k: v for k, v in dataclasses.asdict(cfg).items() if k != "env"}
    theirs = {k: v for k, v in (summary.get("config") or {}).items() if k != "env"}
    same = plain(json.loads(plain(ours))) == plain(theirs) and plain(summary.get("sim_config")) == plain(
        json.loads(plain(dataclasses.asdict(sim_config(cfg.env)))))
    if not same:
        raise FileExistsError(f"{out_dir} holds a headroom cell of another config; choose another sweep_name "
                              "or remove it")
    return summary


def run_cell(cfg: HeadroomConfig | Mapping[str, Any], out_dir: str | Path | None = None, *,
             progress: bool = False) -> dict[str, Any]:
    """Play ``cfg.episodes`` paired episodes with the planner; write ``records.csv`` and ``summary.json``.

    Returns:
        the summary (metrics of :func:`prism_rl.eval.episodes.summarize`, config, timings).
    """
    from prism_rl.eval.episodes import make_eval_scenarios, run_episodes, summarize, write_json, write_records_csv
    cfg = cfg if isinstance(cfg, HeadroomConfig) else HeadroomConfig.from_dict(cfg)
    cfg.validate()
    done = _finished(cfg, out_dir)
    if done is not None:  # a sweep re-run continues where it stopped: finished cells are kept
        if progress:
            log.info("headroom %s: %s already holds this cell, kept", cfg.crowd_model, out_dir)
        return done
    torch.set_num_threads(cfg.num_threads)
    t0 = time.perf_counter()
    sim_cfg = sim_config(cfg.env)
    scenarios = make_eval_scenarios(sim_cfg, cfg.episodes, cfg.eval_seed)
    num_envs = min(cfg.num_envs, cfg.episodes)
    env, base, regress = _make_env(cfg, scenarios, num_envs)
    policy = PlannerPolicy(base, cfg.crowd_model, cfg.planner, regress)
    meta = {"setting": sim_cfg.setting, "policy": f"mpc:{cfg.crowd_model}", "seed": 0, "eval_seed": cfg.eval_seed}
    try:
        records = run_episodes(env, policy, cfg.episodes, metadata=meta)
    finally:
        env.close()
    seconds = time.perf_counter() - t0
    summary: dict[str, Any] = {
        "crowd_model": cfg.crowd_model,
        "metrics": summarize(records),
        "seconds": seconds,
        "config": dataclasses.asdict(cfg),
        "sim_config": dataclasses.asdict(sim_cfg),
    }
    if policy.mu_errors:
        err = np.concatenate(policy.mu_errors)
        summary["estimated_mu_mae"] = float(err.mean())
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        write_records_csv(out / "records.csv", records)
        write_json(out / "summary.json", summary)
    if progress:
        m = summary["metrics"]
        log.info(f"headroom {cfg.crowd_model} {sim_cfg.setting} vis={sim_cfg.robot_visible_fraction} "
                 f"goal={tuple(sim_cfg.goal_distance)}: success {m['success']:.3f}, collision human "
                 f"{m['collision_human']:.3f} obstacle {m['collision_obstacle']:.3f}, timeout {m['timeout']:.3f} "
                 f"({len(records)} episodes, {seconds:.0f} s)")
    return summary


def register_schemas() -> None:
    """Store ``schema/headroom`` in Hydra's ``ConfigStore``: :class:`HeadroomConfig` (``planner`` is
    :class:`~prism_rl.headroom.planner.PlannerConfig`) plus the two naming keys of ``conf/headroom.yaml``
    (``sweep_name``, ``cell``), whose values that file gives. The first entry of its defaults list; done
    when this module is imported (Hydra installed)."""
    from prism_rl.validation import register_schema

    register_schema("headroom", HeadroomConfig, group="schema", extra={"sweep_name": "???", "cell": "???"})


try:
    register_schemas()
except ImportError:  # no Hydra (the core install): nothing composes conf/ then
    pass
