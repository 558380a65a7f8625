"""Evaluation throughput: ``python -m prism_rl.eval.bench [--policy goal random untrained] [--episodes 500]``.

Times :func:`prism_rl.eval.episodes.run_episodes` for ``--episodes`` evaluation episodes of one setting
(the paper's protocol: 500), batched over ``--num-envs`` envs, deterministic actions, for

- ``goal``: the scripted goal seeker (episodes end in ~10-20 s of simulated time, like a trained policy's);
- ``random``: uniform random actions (the robot dithers in place: nearly every episode runs to the
  50 s time limit, the slowest case);
- ``untrained``: a freshly initialised HEIGHT actor-critic (``policy=height`` defaults, seed 0) with
  its GRU primer: the full network cost per step.

Prints episodes, batched steps, env steps, wall seconds and env steps/s per policy.
"""

from __future__ import annotations

import argparse
import time

import torch

from prism_rl.eval.episodes import make_eval_scenarios, run_episodes, summarize
from prism_rl.invocation import bench_prog

POLICIES = ("goal", "random", "untrained")


def _bundle(name: str, env_cfg: dict, eval_seed: int):
    from prism_rl.eval.policies import PolicyBundle, reference_policy

    if name in ("goal", "random"):
        return reference_policy(name, env_cfg, eval_seed=eval_seed)
    from torchrl.envs import Compose, InitTracker, TransformedEnv

    from prism_rl.envs import make_env
    from prism_rl.models.height import HeightActorCritic, HeightConfig

    torch.manual_seed(0)
    net = HeightActorCritic(HeightConfig(variant="height")).eval()

    def make(num_envs, scenarios):
        env = make_env(env_cfg, num_envs=num_envs, seed=eval_seed, scenarios=scenarios)
        return TransformedEnv(env, Compose(InitTracker(), net.make_primer()))

    return PolicyBundle(net.actor, make, "height")


def measure(name: str, episodes: int, num_envs: int, setting: str, eval_seed: int) -> dict:
    """Wall time of ``episodes`` evaluation episodes (env construction and scenario sampling excluded)."""
    from prism_rl.sim import make_config

    env_cfg = {"setting": setting}
    scenarios = make_eval_scenarios(make_config(setting), episodes, eval_seed)
    bundle = _bundle(name, env_cfg, eval_seed)
    env = bundle.make_env(min(num_envs, episodes), scenarios)
    steps = {"n": 0}
    policy = bundle.policy

    def counted(td):
        steps["n"] += 1
        return policy(td)

    try:
        t0 = time.perf_counter()
        records = run_episodes(env, counted, episodes)
        seconds = time.perf_counter() - t0
    finally:
        env.close()
    summary = summarize(records)
    return {"policy": name, "episodes": episodes, "batched_steps": steps["n"],
            "env_steps": steps["n"] * min(num_envs, episodes), "seconds": seconds,
            "mean_episode_s": float(sum(r["nav_time"] for r in records) / len(records)),
            "success": summary["success"], "timeout": summary["timeout"]}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog=bench_prog("eval"), description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", nargs="+", default=list(POLICIES), choices=POLICIES)
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--num-envs", type=int, default=100)
    parser.add_argument("--setting", default="train")
    parser.add_argument("--eval-seed", type=int, default=20_240_601)
    parser.add_argument("--threads", type=int, default=1,
                        help="torch.set_num_threads (default 1: see EvaluateConfig.num_threads; 0 keeps torch's)")
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"evaluation: {args.episodes} episodes, setting={args.setting}, {args.num_envs} envs, "
          f"torch threads {torch.get_num_threads()}")
    for name in args.policy:
        r = measure(name, args.episodes, args.num_envs, args.setting, args.eval_seed)
        print(f"  {name:9s}: {r['seconds']:6.1f} s, {r['batched_steps']} batched steps, {r['env_steps']} env steps "
              f"({r['env_steps'] / r['seconds']:.0f}/s), mean episode {r['mean_episode_s']:.1f} s simulated, "
              f"success {r['success']:.2f}, timeout {r['timeout']:.2f}")


if __name__ == "__main__":
    main()
