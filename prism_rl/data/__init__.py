"""Phase-1 interaction dataset (:mod:`prism_rl.data.interactions`)."""

from prism_rl.data.interactions import (
    SPLITS,
    BehaviourConfig,
    DatasetError,
    InteractionDataConfig,
    InteractionFrames,
    NoisyGoalSeeker,
    build_dataset,
    check_dataset,
    config_from_dict,
    generate_frames,
    load_dataset,
    save_dataset,
    select_targets,
    split_by_episode,
)

__all__ = [
    "SPLITS",
    "BehaviourConfig",
    "DatasetError",
    "InteractionDataConfig",
    "InteractionFrames",
    "NoisyGoalSeeker",
    "build_dataset",
    "check_dataset",
    "config_from_dict",
    "generate_frames",
    "load_dataset",
    "save_dataset",
    "select_targets",
    "split_by_episode",
]
