"""Training (Hydra entry points), one concern per module; nothing here imports :mod:`prism_rl.eval`.

- phase 1, ``prism-train-encoder``: :mod:`~prism_rl.train.encoder_config` (configs),
  :mod:`~prism_rl.train.encoder` (PRISM's loop, its metrics pass, the entry point),
  :mod:`~prism_rl.train.t4p` (the T4P baseline's loop, ``model=t4p``), :mod:`~prism_rl.train.phase1`
  (what the two share: run set-up, optimiser step, schedule, run outputs);
- phase 2, ``prism-train``: :mod:`~prism_rl.train.config` (configs), :mod:`~prism_rl.train.rollout`
  (env building, the frozen encoder, episode statistics, deterministic evaluation episodes),
  :mod:`~prism_rl.train.ppo` (:class:`PolicyTrainer`, the entry point), :mod:`~prism_rl.train.bench`
  (throughput and learning benchmarks and their outputs);
- both: :mod:`~prism_rl.train.checkpoint` (every checkpoint saved and loaded, their checks).

Kept free of imports so ``import prism_rl.train.encoder`` does not load the policy stack.
"""
