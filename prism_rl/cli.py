"""``prism-rl`` command line.

- ``prism-rl rollout [--setting train] [--num-envs 4] [--steps 500] [--seed 0]``: drives
  ``CrowdNavEnv`` with a uniformly random policy and prints every finished episode's outcome and
  statistics, then the outcome rates.
- ``prism-rl headroom [hydra overrides]`` / ``prism-rl headroom-report <sweep dir>``: what knowing
  each pedestrian's stiffness is worth to a model-predictive planner (:mod:`prism_rl.headroom`).
- ``prism-rl encoder-stats CHECKPOINT [--dataset DIR]``: the statistics of ``z`` that
  ``policy.input_scaling=standard`` reads, added to an encoder checkpoint (:mod:`prism_rl.train.style_stats`).
- ``prism-rl quickstart [--out outputs/quickstart] [--smoke] [key=value ...]``: Table 2 from the
  shipped trained checkpoints, then the whole pipeline from scratch as a wiring demo
  (:mod:`prism_rl.eval.quickstart`, budgets in ``conf/quickstart/``).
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


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["headroom"]:
        from prism_rl.headroom.cli import headroom_main

        return headroom_main(argv[1:])
    if argv[:1] == ["headroom-report"]:
        from prism_rl.headroom.cli import report_main

        return report_main(argv[1:])
    if argv[:1] == ["encoder-stats"]:
        from prism_rl.train.style_stats import main as stats_main

        raise SystemExit(stats_main(argv[1:]))
    if argv[:1] == ["quickstart"]:
        from prism_rl.eval.quickstart import main as quickstart_main

        return quickstart_main(argv[1:])
    parser = argparse.ArgumentParser(prog="prism-rl")
    sub = parser.add_subparsers(dest="command", required=True)
    ro = sub.add_parser("rollout", help="random-policy rollout printing episode outcomes")
    from prism_rl.sim import SETTINGS

    ro.add_argument("--setting", default="train", choices=list(SETTINGS))
    ro.add_argument("--num-envs", type=_count(1), default=4)
    ro.add_argument("--steps", type=_count(1), default=500)
    ro.add_argument("--seed", type=_count(0), default=0)
    sub.add_parser("headroom", help="model-predictive headroom probe, one cell per Hydra job (conf/headroom.yaml)")
    sub.add_parser("headroom-report", help="headroom table and figure from probe cells")
    sub.add_parser("encoder-stats", help="add the statistics of z over its training split to an encoder checkpoint "
                                         "(policy.input_scaling=standard reads them)")
    sub.add_parser("quickstart", help="Table 2 from the shipped checkpoints, then a from-scratch wiring demo "
                                      "(see prism-rl quickstart --help)")
    args = parser.parse_args(argv)
    if args.command == "rollout":
        _rollout_main(args)


if __name__ == "__main__":
    main()
