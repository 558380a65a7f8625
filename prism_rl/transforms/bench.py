"""Benchmark of the PRISM transforms: ``python -m prism_rl.bench transforms [args]``.

Prints

(a) env steps/s (env-steps summed over the batch) of ``CrowdNavEnv(num_envs=N)`` with the three
    transforms and an untrained :class:`~prism_rl.models.PrismEncoder`, next to the bare env in the
    same run. The two envs are stepped in alternating blocks (random actions, auto-reset as a
    collector does) so that load from other processes hits both alike; the timed steps start
    after ``warmup`` steps (the encoder first runs once ``T`` frames exist);
(b) encoder inference throughput in targets/s (eval mode, ``torch.no_grad``, one batched call over
    all envs) on the histories the env produced (targets = agents present in the window; padding
    slots are skipped by the encoder) and on a full crowd (every slot present).
"""

from __future__ import annotations

import argparse
import copy
import os
import time

import torch

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m prism_rl.bench transforms", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--setting", default="train")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--warmup", type=int, default=30, help="untimed steps before timing (default 30)")
    p.add_argument("--steps", type=int, default=200, help="timed steps per env (default 200)")
    p.add_argument("--block", type=int, default=20, help="steps per alternating block (default 20)")
    p.add_argument("--encoder-repeats", type=int, default=20)
    p.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (default: leave)")
    p.add_argument("--d-model", type=int, default=None)
    p.add_argument("--heads", type=int, default=None)
    p.add_argument("--layers", type=int, default=None)
    p.add_argument("--encoder-dtype", choices=("float32", "bfloat16"), default="float32",
                   help="StyleEncoder's encoder_dtype in part (a) (default float32)")
    p.add_argument("--skip-env", action="store_true", help="only the encoder part, synthetic input")
    return p


def _encoder(args):
    from prism_rl.models import PrismEncoder

    overrides = {k: v for k, v in (("d_model", args.d_model), ("heads", args.heads),
                                   ("layers", args.layers)) if v is not None}
    return PrismEncoder(**overrides).eval()


def _time_env_steps(bare, transformed, warmup: int, steps: int, block: int):
    """Seconds spent stepping each env for ``steps`` timed steps (alternating blocks), and the
    transformed env's last tensordict."""
    tds = [env.reset() for env in (bare, transformed)]
    spent = [0.0, 0.0]

    def advance(i, n, timed):
        env, td = (bare, transformed)[i], tds[i]
        start = time.perf_counter()
        for _ in range(n):
            td = td.set("action", env.action_spec.rand())
            _, td = env.step_and_maybe_reset(td)
        if timed:
            spent[i] += time.perf_counter() - start
        tds[i] = td

    for i in (0, 1):
        advance(i, warmup, timed=False)
    done = 0
    while done < steps:
        n = min(block, steps - done)
        for i in (0, 1):
            advance(i, n, timed=True)
        done += n
    return spent[0], spent[1], tds[1]


def _time_encoder(encoder, history, mask, repeats: int, targets) -> float:
    with torch.no_grad():
        encoder(history, mask, targets)  # warm-up
        best = float("inf")
        for _ in range(repeats):
            start = time.perf_counter()
            encoder(history, mask, targets)
            best = min(best, time.perf_counter() - start)
    return best


def main(argv: list[str] | None = None) -> None:
    args = _parser().parse_args(argv)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    encoder = _encoder(args)
    cfg = encoder.config
    dtype = getattr(torch, args.encoder_dtype)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, load average "
          f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs; encoder d_model={cfg.d_model} "
          f"heads={cfg.heads} layers={cfg.layers} D={cfg.D} T={cfg.T} (untrained, eval)")
    n = args.num_envs
    history = mask = None
    if not args.skip_env:
        from torchrl.envs import TransformedEnv

        from prism_rl.envs import CrowdNavEnv
        from prism_rl.transforms import prism_transforms

        bare = CrowdNavEnv(num_envs=n, setting=args.setting, seed=args.seed)
        transformed = TransformedEnv(CrowdNavEnv(num_envs=n, setting=args.setting, seed=args.seed),
                                     prism_transforms(encoder, encoder_dtype=dtype))
        try:
            t_bare, t_prism, last = _time_env_steps(bare, transformed, args.warmup, args.steps, args.block)
        finally:
            bare.close()
            transformed.close()
        from prism_rl.keys import PRISM_HISTORY, PRISM_HISTORY_MASK

        history, mask = last[PRISM_HISTORY], last[PRISM_HISTORY_MASK]
        sps_bare, sps_prism = n * args.steps / t_bare, n * args.steps / t_prism
        print(f"(a) CrowdNavEnv(num_envs={n}, setting={args.setting!r}), {args.steps} timed steps "
              f"after {args.warmup} warm-up steps, encoder in {args.encoder_dtype}")
        print(f"    bare env:                 {sps_bare:10.0f} env steps/s ({1e3 * t_bare / args.steps:.1f} ms/step)")
        print(f"    + PRISM transforms:       {sps_prism:10.0f} env steps/s ({1e3 * t_prism / args.steps:.1f} ms/step)")
        print(f"    ratio transformed / bare: {sps_prism / sps_bare:10.1%}  (bar: >= 70%)")
    if history is None:
        a = 15
        history = torch.randn(n, a, cfg.T, 4)
        mask = torch.ones(n, a, cfg.T, dtype=torch.bool)
        mask[:, 10:] = False
    a = history.shape[-3]
    present = int(mask.any(-1).sum())
    robot_free = mask.any(-1).clone()
    robot_free[..., 0] = False  # what StyleEncoder asks for: every present human
    targets = int(robot_free.sum())
    source = "the env's histories" if not args.skip_env else "synthetic, 10 of 15 slots present"
    print(f"(b) encoder, one call over {n} envs x {a} slots (best of {args.encoder_repeats}); "
          f"{source}: {present} agents present, {targets} targets (the humans)")
    full_mask = torch.ones_like(mask)
    noise = torch.randn_like(history)
    for name, enc in (("float32", encoder), ("bfloat16", copy.deepcopy(encoder).to(torch.bfloat16))):
        t_env = _time_encoder(enc, history, mask, args.encoder_repeats, robot_free)
        t_full = _time_encoder(enc, noise, full_mask, args.encoder_repeats, None)
        print(f"    {name:8s}: {1e3 * t_env:6.1f} ms = {targets / t_env:7.0f} targets/s (bar: >= 10,000); "
              f"full crowd ({n * a} slots present, all targets): {1e3 * t_full:6.1f} ms = "
              f"{n * a / t_full:7.0f} targets/s")
