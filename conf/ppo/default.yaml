# CPU-tuned PPO (2 cores): learn in as few wall-clock minutes as possible.
num_envs: 32            # one natively batched env: more envs amortise the per-step Python cost of
                        # simulator and network (more than 28 gains little on 2 cores)
rollout_steps: 64       # 2048 frames per update: longer windows give the GRU and GAE more context
                        # than HEIGHT's 30 and halve the number of (costly) optimisation phases
epochs: 2               # two passes (HEIGHT: 5): the optimisation phase is most of an update's CPU time, and
                        # its cost is per pass, nearly whatever the minibatch size
minibatches: 8          # 4 env sequences x 64 steps = 256 samples per gradient step: 16 gradient steps per
                        # update, as 4 epochs x 4 minibatches had, for half the FLOPs. 2e6 frames of `height`
                        # reach 0.835 held-out success (4 x 4: 0.750; 2 x 4 learned far slower), docs/learning.
                        # ppo=epochs4 is the earlier preset (docs/results, docs/results_paper were made with it)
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
