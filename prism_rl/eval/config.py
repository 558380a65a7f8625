"""Typed configs of evaluation, statistics and reporting.

Every number the evaluation code reads lives here, with its default and its meaning;
:class:`EvaluateConfig` is the schema ``schema/evaluate`` in Hydra's ``ConfigStore``, which
``conf/evaluate.yaml`` names first in its defaults list (``schema/evaluate@_here_``) (the file holds only what differs).
:meth:`EvaluateConfig.from_dict` validates a (Hydra) mapping before any work and names the offending
field and the allowed values; validation changes nothing.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from prism_rl.loggers import LOGGERS
from prism_rl.validation import Checker, ConfigError, UnknownFieldError, check_name, from_mapping, normalize
from prism_rl.models.height import VARIANTS

__all__ = [
    "POLICY_SOURCES",
    "CHECKPOINT_VARIANTS",
    "BASELINE_POLICIES",
    "ABLATIONS",
    "CI_METHODS",
    "HELPER_KEYS",
    "TRAIN_DIRS",
    "AblationConfig",
    "GoalPolicyConfig",
    "RenderConfig",
    "CIConfig",
    "ReportConfig",
    "EvaluateConfig",
    "check",
    "from_mapping",
    "register_schemas",
]

#: Policies restored from a ``prism-train`` checkpoint (``variant`` in ``conf/evaluate.yaml``).
CHECKPOINT_VARIANTS = VARIANTS  # every policy variant of prism_rl.models.height
#: Checkpoint-free reference policies: uniform random actions, and a scripted goal seeker that
#: ignores humans and furniture (a sanity floor, and the benchmark's policy).
BASELINE_POLICIES = ("random", "goal")
POLICY_SOURCES = CHECKPOINT_VARIANTS + BASELINE_POLICIES
#: Closed-loop ablations of PRISM's inputs, applied after the PRISM transforms (policy=prism only).
ABLATIONS = ("none", "alpha_removed", "z_shuffled", "z_zeroed")
#: Keys of a composed ``conf/evaluate.yaml`` that are no :class:`EvaluateConfig` field (Hydra's own node).
HELPER_KEYS = ("hydra",)
#: where ``prism-train`` writes a run (``conf/train.yaml``'s ``hydra.run.dir`` and ``hydra.sweep.dir``): a
#: single run under the first, a multirun under the second; ``train_dir: null`` looks in both
TRAIN_DIRS = ("outputs/policy", "outputs/policy_multirun")
#: Confidence-interval methods across training seeds (see :mod:`prism_rl.eval.stats`).
CI_METHODS = ("hierarchical", "t")


def check(cond: bool, message: str) -> None:
    """:class:`~prism_rl.validation.ConfigError` (a ``ValueError``) with ``message`` unless ``cond``."""
    if not cond:
        raise ConfigError(message)


@dataclass
class AblationConfig:
    """Settings of the closed-loop ablations (:mod:`prism_rl.eval.ablations`).

    Attributes:
        alpha_value: the constant that replaces alpha for ``alpha_removed``. 0 (default) is exactly
            "input removed": a zero input contributes nothing through the first linear layer, as if
            its weight column were deleted.
        z_value: the constant that replaces every entry of z for ``z_zeroed`` (0: removed, as above).
        shuffle_seed: seed of the per-episode permutations of ``z_shuffled``.
    """

    alpha_value: float = 0.0
    z_value: float = 0.0
    shuffle_seed: int = 0

    _PREFIX = "ablation."

    def __post_init__(self) -> None:
        normalize(self, self._PREFIX)
        self.validate()

    def validate(self, prefix: str = "ablation.") -> None:
        c = Checker(self, prefix).types(write=False)
        c.nonnegative("shuffle_seed")
        c.done()


@dataclass
class GoalPolicyConfig:
    """The scripted goal seeker (``variant=goal``): steer toward the goal, slow down to turn.

    Attributes:
        heading_gain: desired omega = heading_gain * heading error (rad/s per rad), clipped to w_max.
        speed_cos_power: desired v = v_max * max(cos(error), 0) ** speed_cos_power.
        tolerance_fraction: no velocity change while |desired - current| < this fraction of one
            action increment (avoids dithering between increments).
    """

    heading_gain: float = 2.0
    speed_cos_power: float = 2.0
    tolerance_fraction: float = 0.5

    _PREFIX = "goal_policy."

    def __post_init__(self) -> None:
        normalize(self, self._PREFIX)
        self.validate()

    def validate(self, prefix: str = "goal_policy.") -> None:
        c = Checker(self, prefix).types(write=False)
        c.positive("heading_gain", "speed_cos_power", "tolerance_fraction")
        c.done()


@dataclass
class RenderConfig:
    """Top-down videos of evaluation episodes (:mod:`prism_rl.eval.render`).

    Attributes:
        episodes: how many evaluation scenarios to render (the first ones of the list; each is
            replayed alone, deterministically, so it is the episode the records hold).
        every: keep one frame every this many control steps.
        width, height: PyBullet camera image size in pixels (the arena view).
        legend_height: pixels of the strip below the arena holding the mu colour bar; a frame is
            ``[height + legend_height, width, 3]``.
        dpi: matplotlib figure resolution (sets the size of text and lines in points).
        heading_length: length (m) of the arrow drawn along the robot's heading.
        velocity_seconds: each human's velocity arrow shows this many seconds of motion
            (0.5 m/s -> 0.75 m at 1.5 s).
        final_frame_seconds: how long the GIF shows the final frame (the outcome written over it).
        playback_speed: GIF playback speed relative to real time (1: real time).
        gif: write ``videos/episode_<k>.gif``.
        tensorboard: add each video to the job's TensorBoard run (an animated image summary).
    """

    episodes: int = 1
    every: int = 2
    width: int = 320
    height: int = 320
    legend_height: int = 40
    dpi: int = 100
    heading_length: float = 0.6
    velocity_seconds: float = 1.5
    final_frame_seconds: float = 2.0
    playback_speed: float = 2.0
    gif: bool = True
    tensorboard: bool = True

    _PREFIX = "render."

    def __post_init__(self) -> None:
        normalize(self, self._PREFIX)
        self.validate()

    def validate(self, prefix: str = "render.") -> None:
        c = Checker(self, prefix).types(write=False)
        for name in ("episodes", "every", "width", "height", "dpi"):
            c.at_least(name, 1)
        c.nonnegative("legend_height")
        c.positive("heading_length", "velocity_seconds", "final_frame_seconds", "playback_speed")
        c.done()


@dataclass
class CIConfig:
    """Confidence intervals (:mod:`prism_rl.eval.stats`).

    Attributes:
        level: coverage of the intervals, in (0, 1).
        method: ``hierarchical`` (two-stage percentile bootstrap: training seeds with replacement,
            then episodes with replacement within each drawn seed) or ``t`` (Student-t interval
            across the per-seed means; needs >= 2 seeds, else the episode bootstrap is used).
        bootstrap: bootstrap replicates.
        seed: seed of the bootstrap generator (reports are reproducible).
    """

    level: float = 0.95
    method: str = "hierarchical"
    bootstrap: int = 2000
    seed: int = 0

    _PREFIX = "ci."

    def __post_init__(self) -> None:
        normalize(self, self._PREFIX)
        self.validate()

    def validate(self, prefix: str = "ci.") -> None:
        c = Checker(self, prefix).types(write=False)
        c.in_range("level", 0.0, 1.0, lo_open=True, hi_open=True)
        c.one_of("method", CI_METHODS)
        c.at_least("bootstrap", 2)
        c.nonnegative("seed")
        c.done()


@dataclass
class ReportConfig:
    """``prism-report``: Table 2 and learning curves from a sweep directory.

    Attributes:
        ci: interval settings.
        decimals: digits after the point in the tables.
        differences: paired differences ``(a, b)`` reported as ``a - b`` rows, by method label
            (``height``, ``prism``, ``oracle``, ``prism:<ablation>``); a pair with a missing side is skipped.
        curve_tags: the logged series drawn as learning curves (one panel each): ``train/<key>`` reads
            ``<key>`` of the runs' ``metrics.jsonl``, ``eval/<key>`` of their ``eval.jsonl``
            (:func:`prism_rl.eval.report.curve_source`; the names the trainer logs).
        curve_points: points of the common frame grid the seeds are interpolated onto.
        curve_band: ``minmax`` (band from the lowest to the highest seed) or ``std`` (mean +- 1 sd).
        figure_width, figure_height: inches per panel.
        dpi: PNG resolution.
    """

    ci: CIConfig = field(default_factory=CIConfig)
    decimals: int = 2
    differences: list = field(default_factory=lambda: [
        ["prism", "height"], ["oracle", "height"], ["oracle_vis", "height"], ["vis", "height"],
        ["prism:alpha_removed", "prism"], ["prism:z_shuffled", "prism"], ["prism:z_zeroed", "prism"]])
    curve_tags: list = field(default_factory=lambda: [
        "train/episode/success_rate", "train/episode/collision_rate"])
    curve_points: int = 200
    curve_band: str = "minmax"
    figure_width: float = 5.0
    figure_height: float = 3.5
    dpi: int = 120

    def __post_init__(self) -> None:
        if isinstance(self.ci, Mapping):
            self.ci = from_mapping(CIConfig, self.ci, "ci")
        normalize(self, skip=("ci",))
        self.validate()

    def validate(self, prefix: str = "") -> None:
        c = Checker(self, prefix).types(skip=("ci",), write=False)
        c.in_range("decimals", 0, 6)
        c.require(all(isinstance(pair, (list, tuple)) and len(pair) == 2 and all(isinstance(p, str) for p in pair)
                      for pair in self.differences), "differences", "must be a list of method-label pairs [a, b]")
        c.require(all(isinstance(t, str) and t.split("/", 1)[0] in ("train", "eval") and "/" in t
                      for t in self.curve_tags), "curve_tags",
                  "must be a list of train/<metrics.jsonl key> or eval/<eval.jsonl key> names")
        c.at_least("curve_points", 2)
        c.one_of("curve_band", ("minmax", "std"))
        c.positive("figure_width", "figure_height")
        c.at_least("dpi", 10)
        c.done()


@dataclass
class EvaluateConfig:
    """Everything ``prism-eval`` reads (``conf/evaluate.yaml`` plus the ``env`` group).

    Attributes:
        variant: a policy variant (``height``, ``prism``, ``oracle``, ``oracle_vis``, ``vis``; from ``checkpoint``) or ``random`` | ``goal``
            (reference policies, no checkpoint).
        seed: the training seed of the checkpoint (a label of the records, checked against the
            checkpoint's own config); ignored by the reference policies except as a label.
        checkpoint: path of a ``prism-train`` checkpoint (``checkpoints/final.pt``) for the checkpoint
            variants; null: ``checkpoint_template`` when set, else ``prism-train``'s
            ``<train_dir>/<train_run>/checkpoints/final.pt`` (:meth:`checkpoint_candidates`).
        encoder_checkpoint: replaces the encoder path recorded in a ``prism`` checkpoint (moved files);
            the encoder's weight digest must still match the one the policy was trained with.
        ablation: ``none`` | ``alpha_removed`` | ``z_shuffled`` | ``z_zeroed`` (``prism`` only).
        episodes: evaluation episodes (the paper: 500 per setting).
        eval_seed: seed of the evaluation scenario list; must differ from the training seed and the
            trainer's periodic-evaluation seed. Same ``eval_seed`` and ``episodes``: same episodes.
        num_envs: envs simulated together (capped at ``episodes``).
        deterministic: argmax / mean actions (the paper's protocol); false samples.
        device: torch device of the policy and the env outputs.
        max_batched_steps: safety cap on batched env steps (0: derived from the time limit).
        env: the ``env`` group: ``setting`` plus :class:`prism_rl.sim.SimConfig` overrides; for a
            checkpoint, the training env's other overrides are kept (the eval file's keys win).
        checkpoint_template: the checkpoint path used when ``checkpoint`` is null for a checkpoint
            variant, usually an interpolation (``${train_dir}/${variant}_seed${seed}/checkpoints/final.pt``);
            null: ``<train_dir>/<train_run>/checkpoints/final.pt``.
        train_dir: the folder holding ``prism-train``'s run directories; null (default): both of
            :data:`TRAIN_DIRS`, ``outputs/policy`` (a single run) and ``outputs/policy_multirun`` (a
            multirun), whichever holds the run (both holding different checkpoints is refused, naming
            ``checkpoint=``).
        train_setting: the setting the policies were trained in (part of ``prism-train``'s run name).
        train_run: the run directory's name; null: ``prism-train``'s default run name,
            ``<variant>_<train_setting>[_<regime>]_seed<seed>`` (the regime of ``env``).
        outputs, sweep_name, job_name: the job directory is ``<outputs>/<sweep_name>/<job_name>``
            (``conf/evaluate.yaml`` builds the two names; both must be plain names).
        render: write videos of the first ``render_options.episodes`` evaluation episodes.
        goal_policy, ablation_options, render_options: see their classes.
        tensorboard: write the summary (and videos) to ``<job dir>/tb`` (what ``logger: null`` reads).
        logger: ``tensorboard`` (``<job dir>/tb``), ``csv`` (``<job dir>/csv``) or ``none``, through
            TorchRL's ``get_logger`` (:mod:`prism_rl.loggers`); null (default): ``tensorboard`` when
            ``tensorboard`` is true, else ``none``. It gets the summary as ``eval/<setting>/<metric>``
            (the names ``prism-train``'s held-out evaluations use), the job's config as hyperparameters
            with ``hparams/success``, ``hparams/collision``, ``hparams/timeout`` in the same run, and
            the videos.
        num_threads: ``torch.set_num_threads`` for the job (null: torch's default). Default 1: the
            policy is small, and on a busy machine OpenMP threads waiting for each other cost far
            more than they save (measured on the 2-core dev machine at load ~6.7: HEIGHT forward
            for 100 envs 8 ms with 1 thread, 464 ms with 2).
    """

    variant: str = "height"
    seed: int = 0
    checkpoint: str | None = None
    encoder_checkpoint: str | None = None
    ablation: str = "none"
    episodes: int = 500
    eval_seed: int = 20_240_601
    num_envs: int = 100
    deterministic: bool = True
    device: str = "cpu"
    max_batched_steps: int = 0
    env: dict = field(default_factory=lambda: {"setting": "train"})
    checkpoint_template: str | None = None
    render: bool = False
    goal_policy: GoalPolicyConfig = field(default_factory=GoalPolicyConfig)
    ablation_options: AblationConfig = field(default_factory=AblationConfig)
    render_options: RenderConfig = field(default_factory=RenderConfig)
    tensorboard: bool = True
    logger: str | None = None
    num_threads: int | None = 1
    overwrite: bool = False
    train_dir: str | None = None
    train_setting: str = "train"
    train_run: str | None = None
    outputs: str = "outputs/eval"
    sweep_name: str = "table2"
    job_name: str = "job"

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> "EvaluateConfig":
        """Build and validate a mapping (e.g. the resolved Hydra config, whose ``hydra`` node is
        ignored); the returned config's ``checkpoint`` is the file found (:meth:`checkpoint_path`)."""
        values = {k: v for k, v in dict(values).items() if k not in HELPER_KEYS}
        nested = {"goal_policy": GoalPolicyConfig, "ablation_options": AblationConfig, "render_options": RenderConfig}
        for name, klass in nested.items():
            if name in values and not isinstance(values[name], klass):
                if not isinstance(values[name], Mapping):
                    raise ConfigError(f"{name}={values[name]!r} must be a mapping of {klass.__name__} fields")
                values[name] = from_mapping(klass, values[name], name)
        cfg = normalize(from_mapping(cls, values, "evaluate"), skip=tuple(nested))
        cfg.validate()
        if cfg.variant in CHECKPOINT_VARIANTS and cfg.checkpoint is None:
            import dataclasses

            cfg = dataclasses.replace(cfg, checkpoint=cfg.checkpoint_path())
        return cfg

    def checkpoint_candidates(self) -> list[tuple[str, str]]:
        """``(path, what)`` of every file the checkpoint may be, in order: ``checkpoint``, else
        ``checkpoint_template``, else ``<train_dir>/<train_run>/checkpoints/final.pt`` for ``train_dir``
        or, when it is null, for each of :data:`TRAIN_DIRS` (a single run first, then a multirun)."""
        from prism_rl import regime_tag

        if self.checkpoint is not None:
            return [(str(self.checkpoint), "checkpoint")]
        if self.checkpoint_template:
            return [(str(self.checkpoint_template), "checkpoint_template")]
        run = self.train_run or (f"{self.variant}_{regime_tag(self.train_setting, dict(self.env).get('regime'))}"
                                 f"_seed{self.seed}")
        if self.train_dir:
            return [(str(Path(self.train_dir) / run / "checkpoints" / "final.pt"), "train_dir")]
        return [(str(Path(d) / run / "checkpoints" / "final.pt"), what)
                for d, what in zip(TRAIN_DIRS, ("a single run", "a multirun"))]

    def checkpoint_problem(self) -> str | None:
        """Why no checkpoint can be chosen (``checkpoint=...`` message tail), or None."""
        from prism_rl.io import file_sha256

        candidates = self.checkpoint_candidates()
        found = [(p, what) for p, what in candidates if Path(p).is_file()]
        if len(candidates) == 1:
            return None if found else f"{candidates[0][0]!r}: no such file"
        if not found:
            return (f"None but variant={self.variant} needs checkpoint=<path of a prism-train checkpoint>: "
                    f"prism-train's run is neither at {candidates[0][0]} ({candidates[0][1]}) nor at "
                    f"{candidates[1][0]} ({candidates[1][1]}); pass checkpoint=<path> or train_dir=<folder of the run> "
                    f"(reference policies without one: {', '.join(BASELINE_POLICIES)})")
        if len(found) > 1 and len({file_sha256(p) for p, _ in found}) > 1:
            return (f"None is ambiguous: both {found[0][0]} ({found[0][1]}) and {found[1][0]} ({found[1][1]}) hold a "
                    f"checkpoint of this run, and they differ; pass checkpoint=<one of them>")
        return None

    def checkpoint_path(self) -> str | None:
        """The checkpoint this config evaluates (None for the reference policies); ``ConfigError`` when
        there is none or the choice is ambiguous (:meth:`checkpoint_problem`)."""
        if self.variant not in CHECKPOINT_VARIANTS:
            return None
        problem = self.checkpoint_problem()
        if problem is not None:
            raise ConfigError(f"checkpoint={problem}")
        return next(p for p, _ in self.checkpoint_candidates() if Path(p).is_file())

    def validate(self) -> "EvaluateConfig":
        """Every field, the env (as :class:`~prism_rl.sim.SimConfig`) and the files it names; one
        :class:`~prism_rl.validation.ConfigError` lists every problem."""
        from prism_rl.sim import env_config

        c = Checker(self).types(skip=("goal_policy", "ablation_options", "render_options"), write=False)
        for name in ("sweep_name", "job_name"):  # they become directory names
            c.name(name)
        c.one_of("variant", POLICY_SOURCES)
        c.one_of("ablation", ABLATIONS)
        if c.ok("variant", "ablation") and self.ablation != "none" and self.variant != "prism":
            c.fail("ablation", f"needs variant=prism (it edits PRISM's z / alpha), got variant={self.variant!r}")
        c.nonnegative("seed", "eval_seed", "max_batched_steps")
        c.at_least("episodes", 1)
        c.at_least("num_envs", 1)
        c.require(self.device == "cpu" or re.fullmatch(r"cuda(:\d+)?", self.device) is not None, "device",
                  "unknown; allowed: cpu, cuda, cuda:<index>")
        c.require(self.num_threads is None or self.num_threads >= 1, "num_threads", "must be null or an integer >= 1")
        c.require(self.logger is None or self.logger in LOGGERS, "logger",
                  f"unknown; allowed: null, {', '.join(LOGGERS)}")
        if c.require("setting" in self.env, "env", "must be a mapping with a 'setting' entry"):
            try:
                env_config(self.env, "env.")
            except UnknownFieldError:
                raise
            except ConfigError as err:
                c.add(err)
        if self.variant in CHECKPOINT_VARIANTS:
            problem = self.checkpoint_problem()
            if problem is not None:  # a missing file unless two runs were found
                missing = not any(Path(path).is_file() for path, _ in self.checkpoint_candidates())
                c.note(f"checkpoint={problem}", missing_file=missing)
        elif c.ok("variant"):
            c.require(self.checkpoint is None, "checkpoint",
                      f"given, but variant={self.variant} is a reference policy and takes no checkpoint")
        if self.encoder_checkpoint is not None:
            c.require(self.variant == "prism", "encoder_checkpoint", "is only read for variant=prism")
            if not Path(self.encoder_checkpoint).is_file():
                c.missing_file("encoder_checkpoint")
        c.done()
        return self

    @property
    def logger_kind(self) -> str:
        """The logger the job writes: ``logger``, or from ``tensorboard`` when it is null."""
        if self.logger is not None:
            return self.logger
        return "tensorboard" if self.tensorboard else "none"

    @property
    def method(self) -> str:
        """The method label of the records: ``variant`` or ``variant:ablation``."""
        return self.variant if self.ablation == "none" else f"{self.variant}:{self.ablation}"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def register_schemas() -> None:
    """Store ``schema/evaluate`` (:class:`EvaluateConfig`) in Hydra's ``ConfigStore``: the first entry of
    ``conf/evaluate.yaml``'s defaults list. Done when this module is imported (Hydra installed)."""
    from prism_rl.validation import register_schema

    register_schema("evaluate", EvaluateConfig, group="schema")


try:
    register_schemas()
except ImportError:  # no Hydra (the core install): nothing composes conf/ then
    pass
