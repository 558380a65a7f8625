"""Env throughput benchmark: ``python -m prism_rl.bench env [--num-envs 1 16 64] [--steps 300]``.

Random actions, setting ``train``, auto-reset of finished envs through TorchRL's
``step_and_maybe_reset`` (the path collectors use). Prints env steps/s (one step of one arena) by
the wall clock, and per second of this process's CPU time: on a machine other processes load, the
second figure moves much less (it still rises somewhat with the load: shared caches and cores).
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import time

import torch

from prism_rl.invocation import bench_prog


def measure(num_envs: int, steps: int, setting: str = "train", seed: int = 0, warmup: int = 20,
            clock=time.perf_counter) -> float:
    """Env steps/s of ``CrowdNavEnv(num_envs)`` under random actions (after ``warmup`` steps), by
    ``clock`` (``time.perf_counter``: wall; ``time.process_time``: this process's CPU time)."""
    from prism_rl.envs import CrowdNavEnv

    env = CrowdNavEnv(num_envs=num_envs, setting=setting, seed=seed)
    gen = torch.Generator().manual_seed(seed)
    td = env.reset()
    for k in range(warmup + steps):
        if k == warmup:
            start = clock()
        td["action"] = torch.randint(0, 9, (num_envs,), generator=gen)
        _, td = env.step_and_maybe_reset(td)
    elapsed = clock() - start
    env.close()
    return num_envs * steps / elapsed


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog=bench_prog("env"), description=__doc__)
    parser.add_argument("--num-envs", type=int, nargs="+", default=[1, 16, 64])
    parser.add_argument("--steps", type=int, default=300, help="batched steps per measurement")
    parser.add_argument("--setting", default="train")
    parser.add_argument("--profile", action="store_true", help="cProfile the largest batch; print the top items")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    print(f"CrowdNavEnv, setting={args.setting}, random actions, {args.steps} batched steps; load average "
          f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    for n in args.num_envs:
        wall = measure(n, args.steps, args.setting)
        cpu = measure(n, args.steps, args.setting, clock=time.process_time)
        print(f"  num_envs={n:4d}: {wall:8.0f} env steps/s ({cpu:8.0f} per CPU-second, a second run)")
    if args.profile:
        n = max(args.num_envs)
        prof = cProfile.Profile()
        prof.enable()
        measure(n, args.steps, args.setting)
        prof.disable()
        print(f"\nprofile (num_envs={n}), top 15 by own time:")
        pstats.Stats(prof).sort_stats("tottime").print_stats(15)


if __name__ == "__main__":
    main()
