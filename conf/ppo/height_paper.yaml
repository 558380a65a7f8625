# PPO exactly as HEIGHT's released training runs it. Pair with total_frames=200000000 for the paper's
# budget (about 50 h on HEIGHT's 24-core + RTX 4090 machine; far out of reach on 2 CPU cores).
num_envs: 28            # HEIGHT: 28 parallel envs
rollout_steps: 30       # HEIGHT: 30 steps per rollout -> 840 frames per update
epochs: 5
minibatches: 2          # 14 env sequences of 30 steps each
lr: 5.0e-5
lr_schedule: linear     # HEIGHT decays linearly ...
lr_final_fraction: 0.0  # ... to zero at the last update
adam_eps: 1.0e-5
clip_epsilon: 0.2
clip_value: true        # HEIGHT clips the value loss too
critic_coeff: 0.25      # HEIGHT: value_coef 0.5 times the 0.5 inside its value loss; torchrl's l2 has no 0.5
loss_critic_type: l2
entropy_coeff: 0.01
max_grad_norm: 0.5
gamma: 0.99
lmbda: 0.95
normalize_advantage: true     # standardised over the whole batch, as HEIGHT does
value_estimate: collected  # collected: values from the collection pass (exact, cheap) | recompute: GAE.for_recurrent re-runs the critic
time_limit: bootstrap      # bootstrap: a timeout is cut off and bootstrapped | terminal: a timeout ends the task (HEIGHT)
reward_scaling: false      # true: rewards divided by a running std of the discounted return
