"""``prism-rl rollout`` (the verbs of ``prism-rl`` are :data:`prism_rl.commands.COMMANDS`).

- ``prism-rl rollout [--setting train] [--num-envs 4] [--steps 500] [--seed 0]``: drives
  ``CrowdNavEnv`` with a uniformly random policy and prints every finished episode's outcome and
  statistics, then the outcome rates.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter

import torch

from prism_rl import keys


def rollout(setting: str, num_envs: int, steps: int, seed: int) -> list[dict]:
    """Random-policy episodes: one dict of ``("episode", name)`` values per finished episode.

    Raises:
        ConfigError: ``num_envs`` or ``steps`` not an integer >= 1, or ``seed`` not one >= 0 (an
            unknown ``setting`` is refused by the env).
    """
    from prism_rl.envs import CrowdNavEnv
    from prism_rl.validation import ConfigError

    bad = [f"{name}={value!r} must be an integer >= {low}" for name, value, low in
           (("num_envs", num_envs, 1), ("steps", steps, 1), ("seed", seed, 0))
           if isinstance(value, bool) or not isinstance(value, int) or value < low]
    if bad:
        raise ConfigError("rollout: " + "; ".join(bad))

    env = CrowdNavEnv(num_envs=num_envs, setting=setting, seed=seed)
    gen = torch.Generator().manual_seed(seed)
    td = env.reset()
    episodes = []
    for _ in range(steps):
        td["action"] = torch.randint(0, 9, (num_envs,), generator=gen)
        out, td = env.step_and_maybe_reset(td)
        done = out["next", keys.DONE].squeeze(-1)
        for i in torch.nonzero(done).flatten().tolist():
            stats = {name: out["next", keys.EPISODE, name][i].item() for name in keys.EPISODE_STATS}
            stats["env"] = i
            episodes.append(stats)
    env.close()
    return episodes


def _count(minimum: int):
    """argparse type: an integer >= ``minimum`` (the error names the value and the bound)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{value} must be an integer >= {minimum}")
        return value

    return parse


def _rollout_main(args) -> None:
    episodes = rollout(args.setting, args.num_envs, args.steps, args.seed)
    print(f"random policy, setting={args.setting}, {args.num_envs} envs x {args.steps} steps: "
          f"{len(episodes)} finished episodes")
    print(f"{'env':>4} {'outcome':<19} {'nav_time':>8} {'path':>6} {'min_d':>6} {'intrus':>6}")
    for ep in episodes:
        outcome = next(name for name in keys.EPISODE_OUTCOMES if ep[name])
        print(f"{ep['env']:>4} {outcome:<19} {ep['nav_time']:8.1f} {ep['path_length']:6.2f} "
              f"{ep['min_human_distance']:6.2f} {ep['intrusion_ratio']:6.2f}")
    counts = Counter(next(n for n in keys.EPISODE_OUTCOMES if ep[n]) for ep in episodes)
    total = max(len(episodes), 1)
    print("rates: " + ", ".join(f"{name} {counts[name] / total:.2f}" for name in keys.EPISODE_OUTCOMES))


def rollout_main(argv: list[str] | None = None) -> None:
    """``prism-rl rollout [--setting train] [--num-envs 4] [--steps 500] [--seed 0]``."""
    from prism_rl.sim import SETTINGS

    parser = argparse.ArgumentParser(prog="prism-rl rollout", description="random-policy episodes in CrowdNavEnv: "
                                     "every finished episode's outcome and statistics, then the outcome rates")
    parser.add_argument("--setting", default="train", choices=list(SETTINGS))
    parser.add_argument("--num-envs", type=_count(1), default=4)
    parser.add_argument("--steps", type=_count(1), default=500)
    parser.add_argument("--seed", type=_count(0), default=0)
    _rollout_main(parser.parse_args(list(sys.argv[1:] if argv is None else argv)))


def main(argv: list[str] | None = None) -> None:
    """``prism-rl <verb> [args]`` (:func:`prism_rl.commands.main`, the table of verbs)."""
    from prism_rl.commands import main as commands_main

    commands_main(argv)


if __name__ == "__main__":
    main()
