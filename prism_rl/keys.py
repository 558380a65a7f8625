"""The TensorDict keys of prism-rl: the public contract, defined in one place.

Every module (env, transforms, models, trainer, evaluation) imports its keys from here.
Shapes use ``N`` for the env batch, ``K`` for the human slots (14: the largest crowd any setting
uses), ``A = K + 1`` for agent slots (robot in slot 0), ``R`` for LiDAR rays, ``T`` for history frames
and ``D`` for the style-vector size.

Observation (what a policy may read):

- ``OBS_ROBOT`` ``[N, 5]``: HEIGHT's robot node ``[px, py, gx, gy, theta]`` in the arena frame
  (origin at the arena centre, metres / radians).
- ``OBS_ROBOT_VELOCITY`` ``[N, 2]``: the robot's unicycle state ``[v, omega]`` (m/s, rad/s).
- ``OBS_HUMANS`` ``[N, K, 4]``: per visible human ``[rel px, rel py, vx, vy]`` in the robot frame
  (x forward, y left), rows sorted by distance, zero padded.
- ``OBS_HUMAN_MASK`` ``[N, K]`` bool: the row holds a present and visible human.
- ``OBS_HUMAN_SLOT`` ``[N, K]`` int64: the ``agents`` slot (1..K) of each row, -1 for padding rows.
- ``OBS_LIDAR`` ``[N, R]``: ranges in metres (walls and furniture only).
- ``OBS_TIME_LEFT`` ``[N, 1]``: the share of the episode's time limit still left (1 at reset, 0 at
  the timeout).

Ground truth for PRISM (per agent slot, robot in slot 0):

- ``AGENTS_POSITION`` ``[N, A, 2]`` arena frame; ``AGENTS_VELOCITY`` ``[N, A, 2]`` finite differences
  of consecutive positions (zero at reset); ``AGENTS_VALID`` ``[N, A]`` bool;
  ``AGENTS_ID`` ``[N, A]`` int64, stable within an episode, new for every episode, -1 for padding
  (episodes are counted from the last seeding, so a re-seeded env replays the same ids).
  ``AGENTS_VALID`` covers every present human, occluded ones included (what the paper's PRISM
  histories are built from).
- ``AGENTS_OBSERVED`` ``[N, A]`` bool: the robot (slot 0) and every present human in the robot's
  line of sight now (the agent-slot view of ``OBS_HUMAN_MASK``); the perception-faithful validity
  for the PRISM transforms (``prism_transforms(valid_key=AGENTS_OBSERVED)``).

Privileged ground truth, only with ``CrowdNavEnv(privileged=True)`` (absent from the specs and the
tensordicts otherwise; the oracle / vis policy variants, the dataset builder and the headroom probe
ask for it):

- ``AGENTS_STIFFNESS`` ``[N, A]`` float: the true mu (NaN for the robot and padding).
- ``AGENTS_SEES_ROBOT`` ``[N, A]`` bool: the human reacts to the robot
  (``Scenario.human_sees_robot``; False for the robot and padding).

Episode statistics ``("episode", name)`` ``[N, 1]`` (running values; final when ``done``):
see :data:`EPISODE_STATS`.

PRISM transform outputs: ``PRISM_HISTORY`` ``[*, A, T, 4]``, ``PRISM_HISTORY_MASK`` ``[*, A, T]``,
``PRISM_Z_RAW`` ``[*, A, D]``, ``PRISM_FRESH`` ``[*, A]``, ``PRISM_Z`` ``[*, A, D]``,
``PRISM_ALPHA`` ``[*, A]``; with ``history_output="when_encoding"`` also ``PRISM_HISTORY_WRITTEN``
``[*]`` (the envs whose history rows were written this step).
"""

from __future__ import annotations

OBSERVATION = "observation"
OBS_ROBOT = (OBSERVATION, "robot")
OBS_ROBOT_VELOCITY = (OBSERVATION, "robot_velocity")
OBS_HUMANS = (OBSERVATION, "humans")
OBS_HUMAN_MASK = (OBSERVATION, "human_mask")
OBS_HUMAN_SLOT = (OBSERVATION, "human_slot")
OBS_LIDAR = (OBSERVATION, "lidar")
OBS_TIME_LEFT = (OBSERVATION, "time_left")

AGENTS = "agents"
AGENTS_POSITION = (AGENTS, "position")
AGENTS_VELOCITY = (AGENTS, "velocity")
AGENTS_VALID = (AGENTS, "valid")
AGENTS_ID = (AGENTS, "id")
AGENTS_OBSERVED = (AGENTS, "observed")
AGENTS_STIFFNESS = (AGENTS, "stiffness")
AGENTS_SEES_ROBOT = (AGENTS, "sees_robot")
#: the ground-truth keys ``CrowdNavEnv(privileged=True)`` adds
PRIVILEGED_KEYS = (AGENTS_STIFFNESS, AGENTS_SEES_ROBOT)

ACTION = "action"
REWARD = "reward"
DONE = "done"
TERMINATED = "terminated"
TRUNCATED = "truncated"

EPISODE = "episode"
#: Boolean outcome flags, exactly one is True when an episode ends.
EPISODE_OUTCOMES = ("success", "collision_human", "collision_obstacle", "timeout")
#: Float statistics: seconds, metres, metres (robot-to-human surface distance), fraction of steps.
EPISODE_METRICS = ("nav_time", "path_length", "min_human_distance", "intrusion_ratio")
EPISODE_STATS = EPISODE_OUTCOMES + EPISODE_METRICS


def episode_key(name: str) -> tuple[str, str]:
    """``("episode", name)`` for a name in :data:`EPISODE_STATS`."""
    if name not in EPISODE_STATS:
        raise KeyError(f"episode stat {name!r} unknown; valid names: {', '.join(EPISODE_STATS)}")
    return (EPISODE, name)


PRISM = "prism"
PRISM_HISTORY = (PRISM, "history")
PRISM_HISTORY_MASK = (PRISM, "history_mask")
PRISM_HISTORY_WRITTEN = (PRISM, "history_written")
PRISM_Z_RAW = (PRISM, "z_raw")
PRISM_FRESH = (PRISM, "fresh")
PRISM_Z = (PRISM, "z")
PRISM_ALPHA = (PRISM, "alpha")
