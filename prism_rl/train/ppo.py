"""``prism-train``: PPO training of the HEIGHT / PRISM / oracle navigation policy (paper phase 2).

Reads top to bottom like a CleanRL script, but built from TorchRL parts::

    CrowdNavEnv [N]  (+ PRISM transforms for policy=prism)  + InitTracker + GRU primer + RewardSum
        -> collector (frames_per_batch = N x rollout_steps, data [N, T], time last; the policy
           writes action, its log-prob and the value V(s_t) in one pass of the shared trunk;
           ``collector=sync | async | multi | ray``: in this process or in worker processes / Ray actors)
        -> GAE with values correct for the recurrent critic (collected V(s_t); the critic runs one
           step on the next observation and GRU state only where a bootstrap value is missing;
           ``ppo.value_estimate=recompute`` uses GAE.for_recurrent instead, same numbers)
        -> epochs x minibatches of whole env rows [N / minibatches, T]
        -> ClipPPOLoss (recurrent mode; one trunk pass feeds both heads) -> Adam -> grad-norm
           clipping -> linear LR schedule
        -> TensorboardLogger, progress bar, atomic checkpoints, periodic evaluation

Entry point (Hydra, ``conf/train.yaml``, groups ``env``, ``policy``, ``ppo``)::

    prism-train policy=height ppo=default seed=0
    prism-train policy=prism encoder.checkpoint=outputs/encoder/full/encoder.pt
    prism-train policy=oracle ppo=height_paper total_frames=2e8
    prism-train run_name=my_run resume=true          # continue a killed run (its checkpoint must exist)
    prism-train -m seed=0,1,2 resume=auto            # continue what exists, start the rest

Programmatic use: :func:`train` (a config mapping and a run directory), :class:`PolicyTrainer`.
Configs: :mod:`prism_rl.train.config` (the trainer reads :func:`~prism_rl.train.config.resolve`'s
sizes, never changes the config); env and episodes: :mod:`prism_rl.train.rollout`; collectors:
:mod:`prism_rl.train.collectors`; the run directory's bookkeeping (resume, RNG states, log trimming,
clean-up): :mod:`prism_rl.train.rundir`; checkpoint I/O: :mod:`prism_rl.train.checkpoint`;
benchmarks: :mod:`prism_rl.train.bench`. What the run prints goes through :mod:`logging`
(``prism_rl.train.ppo``, ``prism_rl.train.rundir``), so Hydra's job log (``<run_dir>/policy.log``)
holds it; the progress bar is tqdm's, on stdout.

Run directory ``<run_dir>``: ``config.json`` (resolved), ``checkpoints/last.pt`` (every
``checkpoint_every`` updates and at the end, written atomically) and ``checkpoints/final.pt``,
``metrics.jsonl`` (one line per update), ``eval.jsonl`` (periodic evaluation), and the ``logger``'s
folder: ``tb/<run_name>`` (TensorBoard) or ``csv/<run_name>`` (:mod:`prism_rl.loggers`). The logger
gets the hyperparameters with the final held-out success, collision and timeout rates
(``hparams/*``, TensorBoard's HParams tab) in the same run, and each held-out evaluation as
``eval/<setting>/<metric>``, the names ``prism-eval`` logs.

Resume restores model, optimiser, scheduler, counters, RNG states and the recent-episode window; the
environments start fresh episodes from a seed derived from ``(seed, updates)`` (in-flight episodes
of the killed run are lost, their frames are not counted twice), and the logger's points written
after the checkpoint are replaced (TensorBoard events purged, CSV rows dropped; the checkpoint's own
step is kept) so the curves continue in the same run. :func:`~prism_rl.train.rundir.resume_point` says
what ``resume`` finds (and refuses another config); nothing is written to the run directory before the
checkpoint, the encoder, the envs and the network are all built.
A resume is therefore exact in counters, schedules and logs, not in weights (the frames after it differ).

One process per run directory: the trainer holds ``<run_dir>/.lock`` (:mod:`prism_rl.runlock`) from
its construction to :meth:`PolicyTrainer.close`; a second one is refused, a killed one's lock is taken
over. At start it removes the temporary files of interrupted atomic writes, and ``resume=auto`` on a run
without checkpoint (killed before its first one) starts it afresh, removing its logs.
"""

from __future__ import annotations

import copy
import json
import logging
import math
import os
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from prism_rl import keys
from prism_rl.hparams import flatten_hparams
from prism_rl.loggers import close_logger, eval_scalars, log_hparam_metrics, log_hparams, make_logger
from prism_rl.models.height import HeightActorCritic
from prism_rl.train.checkpoint import (
    POLICY_FORMAT,
    POLICY_VERSION,
    CheckpointError,
    check_signature,
    encoder_signature,
    load_policy_checkpoint,
    save_checkpoint,
)
from prism_rl.train.collectors import as_env_rows, check_collector, make_collector, push_weights, shutdown
from prism_rl.train.config import TrainConfig, resolve
from prism_rl.train.rollout import (
    EpisodeWindow,
    build_env,
    default_env_factory,
    evaluate_policy,
    load_frozen_encoder,
)
from prism_rl.train.rundir import (
    LOCKED_HINT,
    RESUME_KEPT,
    RUN_LOGS,
    RunDir,
    check_resume_config,
    check_run_dir,
    restore_rng,
    resume_point,
    rng_state,
)
from prism_rl.validation import check_device

__all__ = ["PolicyTrainer", "ReturnScaler", "train", "main", "check_run_dir", "resume_point", "check_resume_config",
           "RUN_LOGS", "RESUME_KEPT"]

log = logging.getLogger(__name__)

_LOCKED_HINT = LOCKED_HINT


# ============================================================================ reward scaling
class ReturnScaler:
    """Rewards divided by a running standard deviation of the discounted return ("reward scaling",
    Engstrom et al., "Implementation Matters in Deep Policy Gradients", ICLR 2020).

    Each env row keeps its running discounted return ``R_t = gamma R_{t-1} + r_t`` (reset after a
    done step); every ``R_t`` of a batch joins running moments (Chan et al.'s parallel update, in
    float64), and the batch's rewards are divided by their standard deviation, this batch included.

    Args:
        num_envs: ``N`` env rows of a batch.
        gamma: the discount of the return.
        eps: floor of the standard deviation.
    """

    def __init__(self, num_envs: int, gamma: float, eps: float = 1e-8):
        self.gamma, self.eps = float(gamma), float(eps)
        self.ret = torch.zeros(num_envs, dtype=torch.float64)
        self.count, self.mean, self.m2 = 0, 0.0, 0.0

    @property
    def std(self) -> float:
        return math.sqrt(self.m2 / self.count) if self.count else 1.0

    def __call__(self, reward: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
        """``reward``, ``done`` ``[N, T]`` (or ``[N, T, 1]``) -> the scaled rewards, same shape and dtype."""
        r = reward.reshape(reward.shape[0], -1).to(torch.float64)
        d = done.reshape(r.shape).bool()
        if r.shape[0] != self.ret.shape[0]:
            raise ValueError(f"reward has {r.shape[0]} env rows, the scaler {self.ret.shape[0]}")
        returns = torch.empty_like(r)
        ret = self.ret
        for t in range(r.shape[1]):
            ret = ret * self.gamma + r[:, t]
            returns[:, t] = ret
            ret = torch.where(d[:, t], 0.0, ret)
        self.ret = ret
        n, mean = returns.numel(), float(returns.mean())
        m2 = float(((returns - mean) ** 2).sum())
        total = self.count + n
        delta = mean - self.mean
        self.mean += delta * n / total
        self.m2 += m2 + delta * delta * self.count * n / total
        self.count = total
        return reward / max(self.std, self.eps)

    def state_dict(self) -> dict[str, Any]:
        return {"ret": self.ret.clone(), "count": self.count, "mean": self.mean, "m2": self.m2}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        ret = torch.as_tensor(state["ret"], dtype=torch.float64)
        if ret.shape != self.ret.shape:
            raise ValueError(f"reward scaler state holds {ret.shape[0]} env rows, this run has {self.ret.shape[0]}")
        self.ret = ret.clone()
        self.count, self.mean, self.m2 = int(state["count"]), float(state["mean"]), float(state["m2"])


# =================================================================================== trainer
class PolicyTrainer:
    """Owns setup, the collect / optimise loop, logging and checkpoints; the run directory's
    bookkeeping (resume, RNG states, log trimming, clean-up) is :mod:`prism_rl.train.rundir`'s.

    Args:
        cfg: a validated :class:`TrainConfig` (:meth:`TrainConfig.from_dict`; it is not checked again
            and never changed: the derived sizes are in :attr:`resolved`).
        run_dir: where checkpoints, logs and metrics go.
        env_factory: ``(num_envs, seed, device, env_cfg) -> EnvBase`` (default: :class:`CrowdNavEnv`);
            tests pass a small fake env with the same keys.
    """

    def __init__(self, cfg: TrainConfig, run_dir: str | os.PathLike, env_factory: Callable | None = None):
        self.cfg = cfg
        self.rundir = RunDir(run_dir)
        self.run_dir, self.ckpt_dir = self.rundir.path, self.rundir.ckpt_dir
        self.env_factory = env_factory
        #: callables ``(trainer) -> None`` run after each minibatch backward (tests use it to kill a run).
        self.minibatch_hooks: list[Callable[["PolicyTrainer"], None]] = []
        self.frames = 0
        self.updates = 0
        self.window = EpisodeWindow(cfg.episode_window)
        self._closed = False
        self._failed = False
        # one process per run directory: a second one is refused here, a killed one's lock is taken over
        self.rundir.acquire()
        self.lock = self.rundir.lock
        try:
            self._setup()
        except BaseException:
            self.rundir.release(failed=True)
            raise

    # ------------------------------------------------------------------ setup
    def _seed_everything(self, seed: int) -> None:
        import random

        random.seed(seed)
        np.random.seed(seed % 2**32)
        torch.manual_seed(seed)

    def _setup(self) -> None:
        from torchrl.objectives import ClipPPOLoss
        from torchrl.objectives.value import GAE

        cfg, ppo = self.cfg, self.cfg.ppo
        check_device(cfg.device)  # the machine running the job (MachineError: one line, no traceback)
        check_collector(cfg)  # before anything is built: ray installed, enough CPU cores
        last, payload = resume_point(cfg, self.run_dir, cfg.device)  # loaded once, checked before any work
        if cfg.torch_threads:
            torch.set_num_threads(cfg.torch_threads)
        self._seed_everything(cfg.seed)
        self.device = torch.device(cfg.device)

        self.encoder = load_frozen_encoder(cfg.encoder, cfg.device) if cfg.policy.variant == "prism" else None
        # the network's input sizes and action spec come from the env's specs: probe a one-env copy
        probe = (self.env_factory or default_env_factory)(1, cfg.seed, cfg.device, cfg.env)
        action_spec = probe.action_spec_unbatched
        shapes = {name: probe.observation_spec[keys.OBSERVATION, name].shape[-1] for name in ("lidar", "humans")}
        probe.close()
        if shapes["humans"] != cfg.policy.human_geometry_dim:
            raise ValueError(f"policy.human_geometry_dim={cfg.policy.human_geometry_dim} but the env's "
                             f"('observation', 'humans') rows have {shapes['humans']} values")
        #: what the config implies (the LiDAR size of the env, the encoder's D), read by the trainer
        self.resolved = resolve(cfg, lidar_rays=int(shapes["lidar"]),
                                style_dim=None if self.encoder is None else int(self.encoder.out_dim))
        self.net = HeightActorCritic(self.resolved.policy, action_spec).to(self.device)
        if cfg.policy.variant == "prism" and cfg.policy.input_scaling == "standard" and cfg.encoder.checkpoint:
            from prism_rl.train.style_stats import checkpoint_style_statistics

            # z standardised with the encoder's statistics (an untrained encoder keeps mean 0, std 1)
            self.net.embedding.set_style_statistics(*checkpoint_style_statistics(cfg.encoder.checkpoint))
        self.signature = {**self.net.signature(), "encoder": encoder_signature(self.encoder)}

        # fused: one kernel for every parameter (the per-tensor loop was ~2 % of an update on the CPU)
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=ppo.lr, eps=ppo.adam_eps, fused=True)
        self.total_updates = max(1, math.ceil(cfg.total_frames / ppo.frames_per_batch))
        end = ppo.lr_final_fraction if ppo.lr_schedule == "linear" else 1.0
        self.scheduler = torch.optim.lr_scheduler.LinearLR(
            self.optimizer, start_factor=1.0, end_factor=end, total_iters=max(1, self.total_updates - 1))

        #: ppo.reward_scaling: the running return statistics (checkpointed with the run)
        self.reward_scaler = ReturnScaler(ppo.num_envs, ppo.gamma) if ppo.reward_scaling else None
        if payload is not None:
            self._restore(payload, last)
        self.env_seed = cfg.seed if self.updates == 0 else int(
            np.random.SeedSequence([cfg.seed, self.updates]).generate_state(1)[0])
        # async / multi / ray: the training envs live in the collector's workers
        self.env = None if cfg.collector != "sync" else build_env(
            cfg, ppo.num_envs, self.env_seed, self.net, self.encoder, self.env_factory)
        self._curriculum_env = self._curriculum_target = None
        if cfg.curriculum.enabled:
            base = getattr(self.env, "base_env", self.env)
            if not hasattr(base, "set_scenario_fields"):
                raise ValueError(f"curriculum.frames={cfg.curriculum.frames} needs a training env with "
                                 f"set_scenario_fields (CrowdNavEnv); the env factory built {type(base).__name__}")
            self._curriculum_env, self._curriculum_target = base, base.config
            self._apply_curriculum()
        self.eval_env = None
        if cfg.eval.every > 0:
            self.eval_env = build_env(cfg, cfg.eval.episodes, cfg.eval.seed, self.net, self.encoder,
                                      self.env_factory)

        # the loss's critic is the value head alone: it reads the trunk features the actor has just
        # written into the same minibatch, so the trunk (attention, LiDAR, GRU) runs once per
        # minibatch and both loss terms still train it
        self.loss = ClipPPOLoss(
            actor_network=self.net.actor, critic_network=self.net.value_head,
            clip_epsilon=ppo.clip_epsilon, entropy_coeff=ppo.entropy_coeff, critic_coeff=ppo.critic_coeff,
            loss_critic_type=ppo.loss_critic_type, clip_value=ppo.clip_value, normalize_advantage=False)
        if ppo.value_estimate == "recompute":
            self.gae = GAE.for_recurrent(gamma=ppo.gamma, lmbda=ppo.lmbda, value_network=self.net.critic,
                                         average_gae=False)
        else:
            self.gae = GAE(gamma=ppo.gamma, lmbda=ppo.lmbda, value_network=None, average_gae=False)
        self.rundir.clean(fresh=payload is None, resume=cfg.resume)
        self.rundir.write_config(self.resolved.to_dict())
        self._setup_logger()

    def _apply_curriculum(self) -> dict[str, float]:
        """Set the training envs' scenario fields for ``self.frames`` (:class:`CurriculumConfig`): the
        episodes drawn from now on use them. Returns them as metrics (``{}`` without a curriculum)."""
        if self._curriculum_env is None:
            return {}
        values = self.cfg.curriculum.values(self.frames, self._curriculum_target)
        self._curriculum_env.set_scenario_fields(**values)
        out = {}
        if "goal_distance" in values:
            out["curriculum/goal_distance_lo"], out["curriculum/goal_distance_hi"] = values["goal_distance"]
        if "robot_visible_fraction" in values:
            out["curriculum/robot_visible_fraction"] = values["robot_visible_fraction"]
        return out

    def _restore(self, payload: Mapping[str, Any], path: Path) -> None:
        check_signature(payload["signature"], self.signature, path)
        try:
            self.net.load_state_dict(payload["model"])
            self.optimizer.load_state_dict(payload["optimizer"])
            self.scheduler.load_state_dict(payload["scheduler"])
            counters = payload["counters"]
            self.frames, self.updates = int(counters["frames"]), int(counters["updates"])
            self.window.load_state_dict(payload["episode_window"])
            if self.reward_scaler is not None:
                self.reward_scaler.load_state_dict(payload["reward_scaler"])
            restore_rng(payload["rng"], self.device)
        except (KeyError, RuntimeError, ValueError, TypeError) as err:
            raise CheckpointError(f"refusing to load {path}: malformed entry ({err})") from err
        if self.frames >= self.cfg.total_frames:
            log.info("%s already holds %d >= total_frames=%d", path, self.frames, self.cfg.total_frames)

    def evaluation_record(self) -> dict[str, Any]:
        """What evaluation needs to rebuild this policy's env wrapper (the checkpoint's ``evaluation``
        entry, :func:`prism_rl.eval.policies.load_checkpoint_policy`): the variant, the training seed and
        held-out seed, the env mapping, the PRISM transforms' options, the network's input scaling and input control, and
        the encoder (its path and signature; an untrained one's weights, so it is rebuilt exactly)."""
        cfg = self.cfg
        record = {
            "variant": cfg.policy.variant, "seed": cfg.seed, "eval_seed": cfg.eval.seed, "env": dict(cfg.env),
            "prism": dict(cfg.prism), "input_scaling": cfg.policy.input_scaling,
            "input_control": cfg.policy.input_control,
            "encoder": None if self.encoder is None else {
                "checkpoint": cfg.encoder.checkpoint, "untrained": cfg.encoder.untrained,
                "config": dict(cfg.encoder.config), "signature": self.signature["encoder"]},
        }
        if self.encoder is not None and cfg.encoder.checkpoint is None:
            record["encoder"]["state_dict"] = {k: v.detach().cpu().clone() for k, v in self.encoder.state_dict().items()}
        return record

    def _payload(self) -> dict[str, Any]:
        return {
            "format": POLICY_FORMAT,
            "version": POLICY_VERSION,
            "signature": self.signature,
            "model": self.net.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "counters": {"frames": self.frames, "updates": self.updates, "episodes": self.window.total},
            "episode_window": self.window.state_dict(),
            "rng": rng_state(self.device),
            "config": self.resolved.to_dict(),
            "evaluation": self.evaluation_record(),
            **({"reward_scaler": self.reward_scaler.state_dict()} if self.reward_scaler is not None else {}),
        }

    def save(self, final: bool = False) -> Path:
        """Atomic checkpoint to ``checkpoints/last.pt`` (and ``final.pt`` at the end)."""
        payload = self._payload()
        path = self.ckpt_dir / "last.pt"
        save_checkpoint(path, payload)
        if final:
            save_checkpoint(self.ckpt_dir / "final.pt", payload)
        return path

    def _setup_logger(self) -> None:
        self.logger = None
        self.rundir.trim_logs(self.frames)  # metrics.jsonl / eval.jsonl: drop lines after the checkpoint
        # what the killed run logged after its checkpoint is replaced; the checkpoint's own step is kept
        self.logger = make_logger(self.cfg.logger, self.run_dir, self.cfg.run_name,
                                  resume_step=self.frames if self.updates > 0 else None)
        if self.updates == 0:
            log_hparams(self.logger, flatten_hparams(self.resolved.to_dict()))

    def _log(self, metrics: Mapping[str, float], prefix: str = "") -> None:
        if self.logger is not None:
            for name, value in metrics.items():
                if value is not None and math.isfinite(value):
                    self.logger.log_scalar(f"{prefix}{name}", float(value), step=self.frames)

    def _append(self, name: str, record: Mapping[str, Any]) -> None:
        self.rundir.append(name, record)

    # ---------------------------------------------------------------- optimise
    @torch.no_grad()
    def compute_advantage(self, data) -> None:
        """Write ``state_value``, ``("next", "state_value")``, ``advantage`` and ``value_target`` into
        ``data`` ``[N, T]`` (time last).

        ``value_estimate=collected``: ``V(s_t)`` is the value head's output during collection (same
        parameters, same recurrent state as a recurrent re-run would use), ``V(s_{t+1})`` is
        ``V(s_{t+1})`` of the next row inside an episode, and the critic runs one step on the
        ``next`` observation and recurrent state only where that row does not exist: the last step
        of the rollout and truncated episode ends (terminated ends are not bootstrapped).
        ``value_estimate=recompute``: :meth:`torchrl.objectives.value.GAE.for_recurrent` re-runs the
        recurrent critic over both sequences (twice the cost, the reference path).

        Before either: ``ppo.reward_scaling`` divides ``("next", "reward")`` by the running return
        std (:class:`ReturnScaler`, whose statistics this call advances: once per batch), and
        ``ppo.time_limit="terminal"`` writes ``("next", "terminated") = ("next", "done")``, so a
        timeout's last step gets ``r`` as its one-step target instead of ``r + gamma V(s_{t+1})``.
        """
        from torchrl.modules import set_recurrent_mode

        ppo = self.cfg.ppo
        if self.reward_scaler is not None:
            data.set(("next", keys.REWARD), self.reward_scaler(data.get(("next", keys.REWARD)),
                                                               data.get(("next", keys.DONE))))
        if ppo.time_limit == "terminal":
            data.set(("next", keys.TERMINATED), data.get(("next", keys.DONE)).clone())
        if ppo.value_estimate == "recompute":
            data.exclude("state_value", ("next", "state_value"), inplace=True)
            with set_recurrent_mode(True):
                self.gae(data)
            # GAE writes its value estimate to a shallow copy when an input holds NaN (the NaN
            # stiffness of the robot slot does so for policy=oracle): recover V from
            # value_target = advantage + V, which it writes in place
            if "state_value" not in data.keys():
                data.set("state_value", data.get("value_target") - data.get("advantage"))
        else:
            value = data.get("state_value")  # [N, T, 1]
            next_value = torch.zeros_like(value)
            next_value[:, :-1] = value[:, 1:]
            done = data.get(("next", keys.DONE)).reshape(value.shape)
            terminated = data.get(("next", keys.TERMINATED)).reshape(value.shape)
            bootstrap = done & ~terminated
            bootstrap[:, -1] = ~terminated[:, -1]
            bootstrap = bootstrap.squeeze(-1)
            if bootstrap.any():
                nxt = data.get("next")[bootstrap].select(*self.net.critic.in_keys, strict=True)
                next_value[bootstrap] = self.net.critic(nxt).get("state_value")
            data.set(("next", "state_value"), next_value)
            self.gae(data)
        if ppo.normalize_advantage:
            adv = data.get("advantage")
            data.set("advantage", (adv - adv.mean()) / adv.std().clamp_min(1e-8))

    def _optimise(self, data) -> dict[str, float]:
        """Advantages, then ``epochs x minibatches`` PPO steps on whole env rows (with
        ``learner_threads`` torch threads when set); returns mean loss terms."""
        threads = torch.get_num_threads()
        if self.cfg.learner_threads and self.cfg.learner_threads != threads:
            torch.set_num_threads(self.cfg.learner_threads)
            try:
                return self._optimise_steps(data)
            finally:
                torch.set_num_threads(threads)
        return self._optimise_steps(data)

    def _optimise_steps(self, data) -> dict[str, float]:
        from torchrl.modules import set_recurrent_mode

        ppo = self.cfg.ppo
        self.compute_advantage(data)
        # only what the loss reads (drops "next", the PRISM history, ...): cheaper minibatch indexing
        # (the stale trunk features are dropped too: the actor recomputes them for the value head)
        data = data.select(*self.net.actor.in_keys, keys.ACTION, "action_log_prob", "advantage", "value_target",
                           "state_value")
        n = data.shape[0]
        per = n // ppo.minibatches
        sums: dict[str, float] = {}
        count = 0
        params = list(self.net.parameters())
        for _ in range(ppo.epochs):
            perm = torch.randperm(n)
            for i in range(ppo.minibatches):
                batch = data[perm[i * per:(i + 1) * per].to(data.device)]
                with set_recurrent_mode(True):
                    out = self.loss(batch)
                total = out["loss_objective"] + out["loss_critic"] + out.get("loss_entropy", 0.0)
                self.optimizer.zero_grad(set_to_none=True)
                total.backward()
                for hook in self.minibatch_hooks:
                    hook(self)
                grad_norm = torch.nn.utils.clip_grad_norm_(params, ppo.max_grad_norm)
                self.optimizer.step()
                row = {k: float(v.detach()) for k, v in out.items() if v.numel() == 1}
                row["loss_total"] = float(total.detach())
                row["grad_norm"] = float(grad_norm)
                for k, v in row.items():
                    sums[k] = sums.get(k, 0.0) + v
                count += 1
        return {k: v / count for k, v in sums.items()}

    # -------------------------------------------------------------------- loop
    def train(self) -> dict[str, Any]:
        """Collect and optimise until ``total_frames``; returns the last metrics."""
        from tqdm import tqdm

        cfg, ppo = self.cfg, self.cfg.ppo
        remaining = cfg.total_frames - self.frames
        last_metrics: dict[str, Any] = {"frames": self.frames, "updates": self.updates}
        if remaining <= 0:
            return last_metrics
        batches = math.ceil(remaining / ppo.frames_per_batch)
        try:
            collector = make_collector(cfg, self.net.operator, self.env, self.env_seed, self.encoder,
                                       self.env_factory, batches * ppo.frames_per_batch, self.device)
        except BaseException:
            self._failed = True  # close() removes what a fresh run wrote (no checkpoint to resume from)
            raise
        bar = tqdm(total=cfg.total_frames, initial=self.frames, disable=not cfg.progress, unit="frames",
                   dynamic_ncols=True, file=sys.stdout)
        start_updates = self.updates
        try:
            t0 = time.perf_counter()
            for data in collector:
                t_collect = time.perf_counter() - t0
                data = as_env_rows(data, cfg)
                self.net.train()
                self.window.add(data)
                metrics = self._optimise(data)
                push_weights(collector, cfg, self.net.operator)  # the workers' next rollouts use the new weights
                self.scheduler_step()
                t_total = time.perf_counter() - t0
                frames = data.numel()
                self.frames += frames
                self.updates += 1
                metrics.update(self._apply_curriculum())  # the scenario fields of the episodes drawn next
                metrics.update({"lr": self._lr_used, "fps": frames / t_total, "fps_collect": frames / max(t_collect, 1e-9),
                                "episodes": float(self.window.total)})
                if "policy_version" in data.keys():
                    # updates between the weights that collected the batch and the ones it trained
                    version = data.get("policy_version").float().mean().item()
                    metrics["policy_lag"] = (self.updates - 1 - start_updates) - version
                summary = self.window.summary()
                metrics.update({f"episode/{k}": v for k, v in summary.items()})
                if self.updates % cfg.log_every == 0:
                    self._log({f"train/{k}": v for k, v in metrics.items()})
                self._append("metrics.jsonl", {"frames": self.frames, "updates": self.updates, **metrics})
                bar.update(frames)
                bar.set_postfix(fps=f"{metrics['fps']:.0f}", success=f"{summary.get('success_rate', float('nan')):.2f}",
                                refresh=False)
                last_metrics = {"frames": self.frames, "updates": self.updates, **metrics}
                done = self.frames >= cfg.total_frames
                if cfg.eval.every and (self.updates % cfg.eval.every == 0 or done):
                    ev = self.evaluate()
                    last_metrics.update({f"eval/{k}": v for k, v in ev.items()})
                    if done:  # the HParams tab's columns: the final held-out evaluation
                        log_hparam_metrics(self.logger, ev, self.frames)
                if self.updates % cfg.checkpoint_every == 0 and not done:
                    self.save()
                if done:
                    break
                t0 = time.perf_counter()
            self.save(final=True)
        except BaseException:
            self._failed = True
            raise
        finally:
            bar.close()
            shutdown(collector, cfg)
        return last_metrics

    def scheduler_step(self) -> None:
        """Advance the LR schedule after an update (remembering the rate that update used)."""
        self._lr_used = self.optimizer.param_groups[0]["lr"]
        if self.updates + 1 < self.total_updates:
            self.scheduler.step()

    def evaluate(self) -> dict[str, float]:
        """Deterministic episodes on the held-out eval seeds; logged as ``eval/<setting>/<metric>``
        (:func:`prism_rl.loggers.eval_tag`, the names ``prism-eval`` logs)."""
        if self.eval_env is None:
            self.eval_env = build_env(self.cfg, self.cfg.eval.episodes, self.cfg.eval.seed, self.net,
                                      self.encoder, self.env_factory)
        self.net.eval()
        out = evaluate_policy(self.eval_env, self.net.actor, self.cfg.eval.episodes, self.cfg.eval.max_steps,
                              seed=self.cfg.eval.seed)
        ev = self.cfg.eval
        if (ev.video_every and self.logger is not None and self.updates % ev.every == 0
                and (self.updates // ev.every) % ev.video_every == 0):
            self.record_video()
        self.net.train()
        self._log(eval_scalars(str(self.cfg.env.get("setting", "train")), out))
        self._append("eval.jsonl", {"frames": self.frames, "updates": self.updates, **out})
        return out

    def record_video(self) -> bool:
        """Record the first held-out episode (env 0 of the eval seed, deterministic actions) into the
        run's logger as ``video/eval`` at the current frame count; False when the env cannot render."""
        from prism_rl.loggers import log_video
        from prism_rl.train.rollout import record_episode

        ev = self.cfg.eval
        env = build_env(self.cfg, 1, ev.seed, self.net, self.encoder, self.env_factory)
        try:
            was_training = self.net.training
            self.net.eval()
            frames = record_episode(env, self.net.actor, ev.max_steps, ev.video_size, ev.video_size)
            self.net.train(was_training)
        finally:
            env.close()
        if frames is None:
            log.warning("eval.video_every: the env has no render(env_index, width, height); no video")
            return False
        dt = float(getattr(getattr(env.base_env, "config", None), "dt", 0.1))
        log_video(self.logger, "video/eval", frames, self.frames, fps=1.0 / dt)
        return True

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for env in (self.env, self.eval_env):
            if env is not None and not env.is_closed:
                env.close()
        close_logger(self.logger)
        self.rundir.close(self._failed)  # a fresh run that failed before its first checkpoint: its files go

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def train(config: Mapping[str, Any] | TrainConfig, run_dir: str | os.PathLike,
          env_factory: Callable | None = None) -> dict[str, Any]:
    """Train ``config`` (a mapping is validated here: :meth:`TrainConfig.from_dict`; a
    :class:`TrainConfig` is taken as validated), close everything; returns the last metrics."""
    cfg = config if isinstance(config, TrainConfig) else TrainConfig.from_dict(config)
    with PolicyTrainer(copy.deepcopy(cfg), run_dir, env_factory) as trainer:
        return trainer.train()


# ======================================================================================= Hydra
def _validate(values: Mapping[str, Any], run_dir: Path | None) -> TrainConfig:
    """The whole ``prism-train`` config, what ``resume`` finds in the run directory (the checkpoint
    loads and fits), and the encoder ``policy=prism`` reads (it loads into a frozen encoder): every
    file the run reads is checked before any work. The machine is :func:`_check_machine`'s."""
    cfg = TrainConfig.from_dict(values)
    if run_dir is not None:
        check_run_dir(cfg, run_dir)
    if cfg.policy.variant == "prism" and cfg.encoder.checkpoint:
        from prism_rl.train.checkpoint import load_encoder

        load_encoder(cfg.encoder.checkpoint)  # CheckpointError: a refusal of the pre-flight
    return cfg


def _check_machine(cfg: TrainConfig) -> None:
    """In the job, on the machine that runs it: CUDA for ``device=cuda``, CPU cores and Ray for the collector."""
    from prism_rl.validation import check_device

    check_device(cfg.device)
    check_collector(cfg)


def _job(cfg: TrainConfig, run_dir: Path) -> None:
    metrics = train(cfg, run_dir)
    log.info("%s", json.dumps({k: v for k, v in metrics.items() if isinstance(v, (int, float))}, indent=1))


def main(argv: list[str] | None = None) -> None:
    """``prism-train`` console script (Hydra): every job's config and run directory are checked
    before Hydra writes anything (:func:`prism_rl.launch.hydra_app`)."""
    from prism_rl.invocation import invoked_as
    from prism_rl.launch import hydra_app

    hydra_app(invoked_as("train", "prism-train"), "train", _validate, _job, argv, job_name="policy",
              check_machine=_check_machine)


if __name__ == "__main__":
    main()
