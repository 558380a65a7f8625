"""``prism-train-encoder``'s configs (mirrors ``conf/train_encoder.yaml`` and ``conf/objective/``).

:class:`EncoderTrainConfig` holds every number phase 1 reads; :func:`config_from_dict` builds it from
the resolved Hydra mapping (unknown keys raise ``TypeError`` naming the valid ones) and validates it.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from prism_rl.data.interactions import DATA_SECTION_OPTIONS, InteractionDataConfig, data_schema
from prism_rl.data.interactions import config_from_dict as data_config_from_dict
from prism_rl.metrics import DEFAULT_PROBE_RIDGE
from prism_rl.models.t4p import T4PConfig
from prism_rl.objectives import PrismLossConfig
from prism_rl.validation import Checker, ConfigError, UnknownFieldError, from_mapping, normalize

__all__ = [
    "EncoderTrainConfig",
    "EncoderEvalConfig",
    "EvalConfig",
    "LogConfig",
    "ObjectiveConfig",
    "OptimConfig",
    "ScheduleConfig",
    "MODELS",
    "OBJECTIVE_ROWS",
    "RECON_UNITS",
    "config_from_dict",
    "register_schemas",
    "t4p_config",
]

#: the seven rows of Table 1 (``conf/objective/<row>.yaml``), in the paper's order
OBJECTIVE_ROWS = ("recon_only", "reg_only", "rnc_only", "recon_reg", "rnc_reg", "recon_rnc", "full")
RECON_UNITS = ("raw", "standardized")
#: the encoders ``prism-train-encoder`` trains (``model=<name>``, ``conf/model/<name>.yaml``): PRISM's
#: (:mod:`prism_rl.train.encoder`) and the T4P baseline (:mod:`prism_rl.train.t4p`)
MODELS = ("prism", "t4p")
#: keys of the ``model:`` group every model has: its name and its Table 1 row name and label
MODEL_KEYS = ("name", "row", "label")
#: learning-rate schedules after the warm-up (:class:`ScheduleConfig`)
SCHEDULES = ("cosine", "linear", "constant")


@dataclass
class ObjectiveConfig(PrismLossConfig):
    """A Table 1 row: :class:`~prism_rl.objectives.PrismLossConfig` plus its name and table label."""

    name: str = "full"
    label: str = "Full Model (PRISM)"

    def __post_init__(self) -> None:
        try:
            super().__post_init__()
        except ValueError as err:  # the Hydra path of these fields is objective.<name>
            raise ConfigError(str(err).replace("PrismLossConfig", "objective")) from None

    def loss_config(self) -> PrismLossConfig:
        names = {f.name for f in dataclasses.fields(PrismLossConfig)}
        return PrismLossConfig(**{k: v for k, v in dataclasses.asdict(self).items() if k in names})


@dataclass
class OptimConfig:
    """AdamW. ``grad_clip``: max global gradient norm (None: no clipping)."""

    lr: float = 3e-3
    weight_decay: float = 1e-4
    betas: tuple[float, float] = (0.9, 0.999)
    eps: float = 1e-8
    grad_clip: float | None = 1.0

    def validate(self, prefix: str = "optim.") -> None:
        c = Checker(self, prefix).types(write=False)
        c.positive("lr", "eps")
        c.nonnegative("weight_decay")
        c.require(all(0.0 <= b < 1.0 for b in self.betas), "betas", "must be two numbers in [0, 1)")
        c.require(self.grad_clip is None or self.grad_clip > 0, "grad_clip", "must be > 0 or null")
        c.done()


@dataclass
class ScheduleConfig:
    """Learning-rate schedule per optimiser step: linear warm-up, then ``name`` down to
    ``min_lr_ratio * lr`` at the last step. ``name``: ``cosine``, ``linear`` or ``constant``."""

    name: str = "cosine"
    warmup_steps: int = 100
    min_lr_ratio: float = 0.05

    def validate(self, prefix: str = "schedule.") -> None:
        c = Checker(self, prefix).types(write=False)
        c.one_of("name", SCHEDULES)
        c.nonnegative("warmup_steps")
        c.in_range("min_lr_ratio", 0.0, 1.0)
        c.done()


@dataclass
class EncoderEvalConfig:
    """``eval``: the encoder's evaluation (test metrics, linear probe, t-SNE).

    Attributes:
        rank_subset: test (and val) targets the manifold rank and the t-SNE use (fixed, seeded).
        subset_seed: seed of that subset (the same for every row and seed of Table 1).
        probe_ridge: ridge strength of the linear probe (relative to N, on standardised z).
        probe_train_max: train targets the probe is fitted on (a fixed subset when there are more).
        batch_frames: frames per inference batch.
    """

    rank_subset: int = 2000
    subset_seed: int = 0
    probe_ridge: float = DEFAULT_PROBE_RIDGE
    probe_train_max: int = 50_000
    batch_frames: int = 256

    def validate(self, prefix: str = "eval.") -> None:
        c = Checker(self, prefix).types(write=False)
        c.at_least("rank_subset", 3)
        c.nonnegative("subset_seed", "probe_ridge")
        c.at_least("probe_train_max", 1)
        c.at_least("batch_frames", 1)
        c.done()


#: the name this class had (``EncoderTrainConfig.eval``); phase 2's is :class:`prism_rl.train.config.PeriodicEvalConfig`
EvalConfig = EncoderEvalConfig


@dataclass
class LogConfig:
    """TensorBoard. ``every_steps``: train-loss logging period; ``projector_samples``: test
    embeddings shown in the projector (0: none)."""

    tensorboard: bool = True
    every_steps: int = 20
    projector_samples: int = 1000

    def validate(self, prefix: str = "log.") -> None:
        c = Checker(self, prefix).types(write=False)
        c.at_least("every_steps", 1)
        c.nonnegative("projector_samples")
        c.done()


@dataclass
class EncoderTrainConfig:
    """Everything ``prism-train-encoder`` reads (mirrors ``conf/train_encoder.yaml``).

    Attributes:
        seed: seeds initialisation, minibatch order and dropout (not the dataset: ``data.seed``).
        device: torch device.
        num_threads: ``torch.set_num_threads`` (None: leave as is).
        epochs: passes over the train split.
        batch_frames: frames per minibatch; every target of a frame is in the batch (RnC reference
            batch: 256 samples, about 32 frames of the train setting).
        progress: tqdm bars.
        out_dir: run directory (Hydra's output dir); checkpoints, metrics and TensorBoard go there.
        retest_checkpoint: a ``checkpoint_best.pt`` this config trained, whose run directory was lost
            (None: train). Set, nothing is trained: the checkpoint is tested as training would have
            tested it (test split, linear probe on the train split) and ``metrics.json`` /
            ``test_embeddings.pt`` are written again, marked ``retested_from`` (no validation history,
            no training time). The checkpoint's recorded training config must match in seed,
            objective, encoder, dataset and model.
        data: :class:`~prism_rl.data.InteractionDataConfig` plus ``build_if_missing`` / ``overwrite``.
        encoder: :class:`~prism_rl.models.PrismEncoderConfig` fields (``T`` comes from ``data.history``).
        standardize_inputs: wrap the encoder in :class:`StandardizedEncoder` with the train split's
            feature mean / std (False: mean 0, std 1).
        recon_units: where the Recon MSE compares histories: ``"raw"`` (metres and m/s, the paper's
            ``||X - X_hat||^2``; positions dominate, which is what the ADE measures) or
            ``"standardized"`` (every feature scaled to unit variance, so velocities weigh as much as
            positions).
        objective: :class:`ObjectiveConfig` (a Table 1 row).
        model: the ``model:`` group: ``name`` (one of :data:`MODELS`), the table's ``row`` and
            ``label``, and for ``t4p`` the :class:`~prism_rl.models.t4p.T4PConfig` fields
            (:func:`t4p_config`). ``t4p`` reads none of ``objective``, ``encoder``,
            ``standardize_inputs``, ``recon_units`` (PRISM's).
    """

    seed: int = 0
    device: str = "cpu"
    num_threads: int | None = None
    epochs: int = 10
    batch_frames: int = 32
    progress: bool = True
    out_dir: str = "outputs/encoder/run"
    retest_checkpoint: str | None = None
    data: InteractionDataConfig = field(default_factory=InteractionDataConfig)
    build_if_missing: bool = DATA_SECTION_OPTIONS["build_if_missing"]
    overwrite_data: bool = DATA_SECTION_OPTIONS["overwrite"]
    encoder: dict[str, Any] = field(default_factory=dict)
    standardize_inputs: bool = True
    recon_units: str = "raw"
    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    eval: EncoderEvalConfig = field(default_factory=EncoderEvalConfig)
    log: LogConfig = field(default_factory=LogConfig)
    model: dict[str, Any] = field(default_factory=lambda: {"name": "prism"})

    def validate(self) -> "EncoderTrainConfig":
        """Every field, the nested configs, the model, the dataset's config and the encoder's sizes, as a
        whole; one :class:`~prism_rl.validation.ConfigError` lists every problem."""
        from prism_rl.models import PrismEncoderConfig

        name = self.model.get("name") if isinstance(self.model, Mapping) else None
        if name == "prism" and set(self.model) - set(MODEL_KEYS):
            raise UnknownFieldError(f"model=prism takes no option(s) {sorted(set(self.model) - set(MODEL_KEYS))}; "
                                    "its sizes are encoder.* fields")
        c = Checker(self).types(skip=("data", "objective", "optim", "schedule", "eval", "log"), write=False)
        for sub in ("data", "optim", "schedule", "eval", "log"):
            c.nested(sub)
        c.nonnegative("seed")
        c.at_least("epochs", 1)
        c.at_least("batch_frames", 1)
        c.require(self.num_threads is None or self.num_threads >= 1, "num_threads", "must be null or an integer >= 1")
        c.require(self.device == "cpu" or re.fullmatch(r"cuda(:\d+)?", self.device) is not None, "device",
                  "unknown; allowed: cpu, cuda, cuda:<index>")
        c.one_of("recon_units", RECON_UNITS)
        if name not in MODELS:
            c.fail("model.name", f"unknown; allowed: {', '.join(MODELS)} (model=<name> picks conf/model/<name>.yaml)",
                   name)
        if "T" in self.encoder and c.ok("data") and self.encoder["T"] != self.data.history:
            c.fail("encoder.T", f"must equal data.history={self.data.history}", self.encoder["T"])
        elif c.ok("data"):
            checks = [(PrismEncoderConfig, lambda: from_mapping(PrismEncoderConfig, {**self.encoder, "T": self.data.history},
                                                                "encoder"), "encoder.")]
            if name == "t4p":
                checks.append((T4PConfig, lambda: t4p_config(self), "model."))
            for klass, build, where in checks:
                try:
                    build()
                except UnknownFieldError:
                    raise
                except (ValueError, TypeError) as err:  # their messages name <Class>.<field>
                    problems = err.problems if isinstance(err, ConfigError) else [str(err)]
                    c.add(ConfigError([p.replace(f"{klass.__name__}.", where) for p in problems]))
        c.done()
        return self


def _build(cls, values: Any, where: str):
    if values is not None and not isinstance(values, Mapping):
        raise ConfigError(f"{where}={values!r} must be a mapping of {cls.__name__} fields")
    built = from_mapping(cls, values, where, what=f"{where} option")
    return built if cls is EncoderTrainConfig else normalize(built, f"{where}.")


def t4p_config(cfg: EncoderTrainConfig) -> T4PConfig:
    """:class:`~prism_rl.models.t4p.T4PConfig` of a ``model=t4p`` config (``T`` is
    ``data.history``); unknown keys raise ``TypeError`` naming the valid ones, bad values
    ``ValueError``."""
    values = {k: v for k, v in cfg.model.items() if k not in MODEL_KEYS}
    names = {f.name for f in dataclasses.fields(T4PConfig)} - {"T"}
    unknown = sorted(set(values) - names)
    if unknown:
        raise UnknownFieldError(f"unknown model=t4p option(s) {unknown}; valid options: {', '.join(sorted(names))}")
    return T4PConfig(**values, T=cfg.data.history)


def config_from_dict(values: dict[str, Any]) -> EncoderTrainConfig:
    """:class:`EncoderTrainConfig` from a plain dict (the resolved Hydra config), validated; unknown
    keys raise :class:`~prism_rl.validation.UnknownFieldError` (a ``TypeError``) naming the valid ones."""
    values = {k: v for k, v in dict(values).items() if k != "hydra"}
    data = dict(values.pop("data", None) or {})
    build_if_missing = data.pop("build_if_missing", DATA_SECTION_OPTIONS["build_if_missing"])
    overwrite = data.pop("overwrite", DATA_SECTION_OPTIONS["overwrite"])
    sub = {"objective": ObjectiveConfig, "optim": OptimConfig, "schedule": ScheduleConfig, "eval": EncoderEvalConfig,
           "log": LogConfig}
    built = {name: _build(cls, values.pop(name, None), name) for name, cls in sub.items()}
    encoder = values.pop("encoder", None) or {}
    model = values.pop("model", None) or {"name": "prism"}
    top = _build(EncoderTrainConfig, values, "train_encoder")
    cfg = dataclasses.replace(
        top, data=data_config_from_dict(data), build_if_missing=build_if_missing, overwrite_data=overwrite,
        encoder=encoder, model=model, **built,
    )
    return normalize(cfg, skip=("data", *sub)).validate()


def register_schemas() -> None:
    """Store ``schema/train_encoder`` in Hydra's ``ConfigStore``: :class:`EncoderTrainConfig` in the layout of
    ``conf/train_encoder.yaml`` (``data:`` is :class:`~prism_rl.data.InteractionDataConfig` with
    ``build_if_missing`` and ``overwrite``, the trainer's ``build_if_missing`` / ``overwrite_data``).
    Done when this module is imported (Hydra installed); the YAML names it ``optional``, so
    ``prism-build-interactions`` (which reads the ``data:`` section only) composes the file without it."""
    from prism_rl.validation import register_schema

    register_schema("train_encoder", EncoderTrainConfig, group="schema", skip=("build_if_missing", "overwrite_data"),
                    nested={"data": data_schema()})


try:
    register_schemas()
except ImportError:  # no Hydra (the core install): nothing composes conf/ then
    pass
