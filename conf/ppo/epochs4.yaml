# The CPU-tuned PPO preset before issue 14 (ppo=default until then): 4 epochs x 4 minibatches, otherwise as
# conf/ppo/default.yaml. docs/results, docs/results_paper and docs/learning's 4-epoch run were trained with it:
# pass ppo=epochs4 to reproduce them or to continue their runs (resume refuses another ppo config). A frozen
# copy, not a reference to default.yaml: later changes of the default must not reach it.
num_envs: 32            # one natively batched env: more envs amortise the per-step Python cost of
                        # simulator and network (more than 28 gains little on 2 cores)
rollout_steps: 64       # 2048 frames per update: longer windows give the GRU and GAE more context
                        # than HEIGHT's 30 and halve the number of (costly) optimisation phases
epochs: 4
minibatches: 4          # 8 env sequences x 64 steps = 512 samples per gradient step
lr: 3.0e-4              # 6x HEIGHT's 5e-5: HEIGHT can afford 2e8 frames, this preset targets a few 1e6
lr_schedule: linear
lr_final_fraction: 0.1  # keep 10 % at the end rather than stalling at zero
adam_eps: 1.0e-5
clip_epsilon: 0.2
clip_value: true
critic_coeff: 0.25      # same effective value weight as HEIGHT (0.5 x 0.5 MSE)
loss_critic_type: l2
entropy_coeff: 0.01
max_grad_norm: 0.5
gamma: 0.99
lmbda: 0.95
normalize_advantage: true
value_estimate: collected  # collected: values from the collection pass (exact, cheap) | recompute: GAE.for_recurrent re-runs the critic
time_limit: bootstrap      # bootstrap: a timeout is cut off and bootstrapped | terminal: a timeout ends the task (HEIGHT)
reward_scaling: false      # true: rewards divided by a running std of the discounted return
