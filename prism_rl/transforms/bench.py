"""Benchmark of the PRISM transforms: ``python -m prism_rl.bench transforms [args]``.

Prints

(a) env steps/s (env-steps summed over the batch) of ``CrowdNavEnv(num_envs=N)`` with the three
    transforms (``--history-output``, default ``when_encoding`` as in training) and an untrained
    :class:`~prism_rl.models.PrismEncoder`, next to the bare env in the same run, and the same
    transforms around a zero-cost encoder (it returns ``z = 0`` at once: what the transforms' own
    bookkeeping costs; bar: >= 92 % of the bare env). The envs are stepped in alternating blocks
    (random actions, auto-reset as a collector does) so that load from other processes hits all
    alike; the timed steps start after ``warmup`` steps (the encoder first runs once ``T`` frames
    exist). It also reports the encoder's calls inside the transformed env (targets/s there), how
    the per-step time splits between the encoder and the rest, and the encoder's rate in one call
    on the very inputs it got inside the env (bar: the in-env rate >= 90 % of that);
(b) encoder inference throughput in targets/s (eval mode, ``torch.no_grad``, one batched call) on
    those histories with every present human as a target (padding slots are skipped by the
    encoder), and on a full crowd (every slot present).
"""

from __future__ import annotations

import argparse
import copy
import os
import statistics
import time

import torch
from torch import nn

from prism_rl.invocation import bench_prog
from prism_rl.transforms._common import BACKENDS

__all__ = ["main"]

#: the bars on the 2-core development machine
BOOKKEEPING_BAR = 0.92  # env steps/s with the transforms around a zero-cost encoder over the bare env's
IN_ENV_BAR = 0.90  # the encoder's targets/s inside the env over one call on the same inputs
ENCODER_BAR = 10_000  # targets/s in one batched call


class _ZeroCostEncoder(nn.Module):
    """Returns ``z = 0`` ``[*, A, out_dim]`` without computing anything (the PrismEncoder call
    signature, ``targets`` included, so :class:`StyleEncoder` does the same bookkeeping)."""

    def __init__(self, out_dim: int):
        super().__init__()
        self.out_dim = out_dim

    def forward(self, history, mask, targets=None):
        return history.new_zeros(*history.shape[:-2], self.out_dim)


class _TimedEncoder(nn.Module):
    """Runs ``encoder`` and adds up its calls, targets and seconds while ``timing`` is True."""

    def __init__(self, encoder: nn.Module, keep: int = 0):
        super().__init__()
        self.encoder = encoder
        self.out_dim = encoder.out_dim
        self.timing = False
        self.calls = self.targets = 0
        self.seconds = 0.0
        self.keep = keep  # keep the inputs of timed calls until they hold this many env rows
        self.inputs: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []

    def forward(self, history, mask, targets=None):
        start = time.perf_counter()
        z = self.encoder(history, mask, targets=targets)
        if self.timing:
            self.calls += 1
            self.targets += int(targets.sum())  # StyleEncoder passes targets to this signature
            self.seconds += time.perf_counter() - start
            if sum(len(h) for h, _, _ in self.inputs) < self.keep:
                self.inputs.append((history, mask, targets))
        return z

    def kept_inputs(self):
        """The kept calls' inputs concatenated: ``history [M, A, T, 4], mask, targets`` (or Nones)."""
        if not self.inputs:
            return None, None, None
        return tuple(torch.cat(parts) for parts in zip(*self.inputs))


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=bench_prog("transforms"), description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--setting", default="train")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--warmup", type=int, default=30, help="untimed steps before timing (default 30)")
    p.add_argument("--steps", type=int, default=200, help="timed steps per env (default 200)")
    p.add_argument("--block", type=int, default=5,
                   help="steps per alternating block (default 5: short blocks spread this host's speed drifts evenly)")
    p.add_argument("--encoder-repeats", type=int, default=20)
    p.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (default: leave)")
    p.add_argument("--d-model", type=int, default=None)
    p.add_argument("--heads", type=int, default=None)
    p.add_argument("--layers", type=int, default=None)
    p.add_argument("--encoder-dtype", choices=("float32", "bfloat16"), default="float32",
                   help="StyleEncoder's encoder_dtype in part (a) (default float32)")
    p.add_argument("--history-output", choices=("when_encoding", "every_step"), default="when_encoding",
                   help="prism_transforms(history_output=...) in part (a) (default when_encoding, as training)")
    p.add_argument("--backend", choices=BACKENDS, default="auto",
                   help="prism_transforms(backend=...) in part (a) (default auto: the compiled CPU kernels)")
    p.add_argument("--skip-env", action="store_true", help="only the encoder part, synthetic input")
    return p


def _encoder(args):
    from prism_rl.models import PrismEncoder

    overrides = {k: v for k, v in (("d_model", args.d_model), ("heads", args.heads),
                                   ("layers", args.layers)) if v is not None}
    return PrismEncoder(**overrides).eval()


def _time_env_steps(envs, warmup: int, steps: int, block: int, on_timing=None):
    """Seconds spent stepping each of ``envs`` for ``steps`` timed steps (alternating blocks),
    and each env's last tensordict. ``on_timing()`` is called when the timed steps start."""
    tds = [env.reset() for env in envs]
    spent = [0.0] * len(envs)

    def advance(i, n, timed):
        env, td = envs[i], tds[i]
        start = time.perf_counter()
        for _ in range(n):
            td = td.set("action", env.action_spec.rand())
            _, td = env.step_and_maybe_reset(td)
        if timed:
            spent[i] += time.perf_counter() - start
        tds[i] = td

    for i in range(len(envs)):
        advance(i, warmup, timed=False)
    if on_timing is not None:
        on_timing()
    done = 0
    while done < steps:
        n = min(block, steps - done)
        for i in range(len(envs)):
            advance(i, n, timed=True)
        done += n
    return spent, tds


def _time_encoder(encoder, history, mask, repeats: int, targets, statistic=min) -> float:
    """Seconds of one ``encoder(history, mask, targets)`` call: ``statistic`` (``min`` or
    ``statistics.median``) over ``repeats`` calls after a warm-up call."""
    with torch.no_grad():
        encoder(history, mask, targets)  # warm-up
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            encoder(history, mask, targets)
            times.append(time.perf_counter() - start)
    return statistic(times)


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

        def make(encoder_module=None):
            env = CrowdNavEnv(num_envs=n, setting=args.setting, seed=args.seed)
            if encoder_module is None:
                return env
            return TransformedEnv(env, prism_transforms(encoder_module, encoder_dtype=dtype,
                                                        history_output=args.history_output,
                                                        backend=args.backend))

        envs = [make(), make(_TimedEncoder(encoder, keep=n)), make(_ZeroCostEncoder(encoder.out_dim))]
        timed = envs[1].transform[1].encoder  # StyleEncoder's private copy, cast to dtype, runs
        try:
            spent, _ = _time_env_steps(envs, args.warmup, args.steps, args.block,
                                       on_timing=lambda: setattr(timed, "timing", True))
        finally:
            for env in envs:
                env.close()
        ms = [1e3 * t / args.steps for t in spent]
        sps = [n * args.steps / t for t in spent]
        print(f"(a) CrowdNavEnv(num_envs={n}, setting={args.setting!r}), {args.steps} timed steps "
              f"after {args.warmup} warm-up steps, encoder in {args.encoder_dtype}, "
              f"history_output={args.history_output}, backend={args.backend}")
        print(f"    bare env:                          {sps[0]:7.0f} env steps/s ({ms[0]:.1f} ms/step)")
        print(f"    + PRISM transforms:                {sps[1]:7.0f} env steps/s ({ms[1]:.1f} ms/step)"
              f"  ratio {sps[1] / sps[0]:6.1%}")
        print(f"    + transforms, zero-cost encoder:   {sps[2]:7.0f} env steps/s ({ms[2]:.1f} ms/step)"
              f"  ratio {sps[2] / sps[0]:6.1%}  (the transforms' bookkeeping alone; bar: >= {BOOKKEEPING_BAR:.0%})")
        enc_ms = 1e3 * timed.seconds / args.steps
        rate = timed.targets / timed.seconds if timed.seconds else float("nan")
        print(f"    encoder inside the env: {timed.calls} calls, {timed.targets} targets "
              f"({timed.targets / args.steps:.1f} per step): {rate:.0f} targets/s, {enc_ms:.2f} ms/step")
        budget = ms[0] / BOOKKEEPING_BAR - ms[0]
        print(f"    per step: bookkeeping {ms[2] - ms[0]:.2f} ms (the bar allows {budget:.2f} ms); with the "
              f"encoder {ms[1] - ms[0]:.2f} ms = encoder {enc_ms:.2f} + the rest {ms[1] - ms[0] - enc_ms:.2f}")
        history, mask, kept_targets = timed.kept_inputs()
        if history is not None:
            kept = int(kept_targets.sum())
            # the median, not the best: the in-env rate is a mean over every call
            t_one = _time_encoder(timed.encoder, history, mask, args.encoder_repeats, kept_targets,
                                  statistic=statistics.median)
            print(f"    one call on the inputs of {len(timed.inputs)} of those calls ({len(history)} env rows, "
                  f"{kept} targets, median of {args.encoder_repeats}): {kept / t_one:.0f} targets/s; inside the "
                  f"env: {rate / (kept / t_one):6.1%} of it (bar: >= {IN_ENV_BAR:.0%})")
    if history is None:
        a = 15
        history = torch.randn(n, a, cfg.T, 4)
        mask = torch.ones(n, a, cfg.T, dtype=torch.bool)
        mask[:, 10:] = False
    a = history.shape[-3]
    present = int(mask.any(-1).sum())
    robot_free = mask.any(-1).clone()
    robot_free[..., 0] = False  # every present human
    targets = int(robot_free.sum())
    source = "histories the encoder got inside the env" if not args.skip_env else "synthetic, 10 of 15 slots present"
    print(f"(b) encoder, one call over {len(history)} env rows x {a} slots (best of {args.encoder_repeats}); "
          f"{source}: {present} agents present, {targets} targets (every present human)")
    full_mask = torch.ones_like(mask)
    noise = torch.randn_like(history)
    for name, enc in (("float32", encoder), ("bfloat16", copy.deepcopy(encoder).to(torch.bfloat16))):
        t_env = _time_encoder(enc, history, mask, args.encoder_repeats, robot_free)
        t_full = _time_encoder(enc, noise, full_mask, args.encoder_repeats, None)
        print(f"    {name:8s}: {1e3 * t_env:6.1f} ms = {targets / t_env:7.0f} targets/s (bar: >= {ENCODER_BAR:,}); "
              f"full crowd ({n * a} slots present, all targets): {1e3 * t_full:6.1f} ms = "
              f"{n * a / t_full:7.0f} targets/s")
