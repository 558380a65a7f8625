# PPO exactly as HEIGHT's released training runs it (the rest as conf/ppo/default.yaml). Pair with
# total_frames=200000000 for the paper's budget (about 50 h on HEIGHT's 24-core + RTX 4090 machine; far out
# of reach on 2 CPU cores).
defaults:
  - optional /schema@_here_: ppo   # prism_rl.train.config.PPOConfig
  - _self_

num_envs: 28            # HEIGHT: 28 parallel envs
rollout_steps: 30       # HEIGHT: 30 steps per rollout -> 840 frames per update
epochs: 5
minibatches: 2          # 14 env sequences of 30 steps each
lr: 5.0e-5
lr_final_fraction: 0.0  # HEIGHT decays the rate linearly to zero at the last update
# as the default: clip_value true (HEIGHT clips the value loss too), critic_coeff 0.25 (HEIGHT: value_coef
# 0.5 times the 0.5 inside its value loss; torchrl's l2 has no 0.5), advantages standardised over the
# whole batch
