# CPU-tuned PPO (2 cores): learn in as few wall-clock minutes as possible. The values are
# prism_rl.train.config.PPOConfig's defaults (each explained in its docstring); in short:
# - num_envs 32 in one natively batched env: more envs amortise the per-step Python cost of simulator
#   and network (more than 28 gains little on 2 cores);
# - rollout_steps 64 (2048 frames per update): longer windows give the GRU and GAE more context than
#   HEIGHT's 30 and halve the number of (costly) optimisation phases;
# - epochs 2 x minibatches 8 (4 env sequences x 64 steps = 256 samples per gradient step): 16 gradient
#   steps per update, as 4 x 4 had, for half the FLOPs; 2e6 frames of `height` reach 0.835 held-out
#   success (4 x 4: 0.750; 2 x 4 learned far slower), docs/learning;
# - lr 3e-4 (6x HEIGHT's 5e-5: HEIGHT can afford 2e8 frames, this preset targets a few 1e6), decayed
#   linearly to 10 % (lr_final_fraction) rather than to zero;
# - critic_coeff 0.25: the same effective value weight as HEIGHT (0.5 x 0.5 MSE).
# ppo=epochs4 is the 4 x 4 preset docs/results and docs/results_paper were trained with.
defaults:
  - optional /schema@_here_: ppo   # prism_rl.train.config.PPOConfig
  - _self_
