# prism-rl quickstart (schema: prism_rl.eval.quickstart.QuickstartConfig; every field documented there).
#   prism-rl quickstart                              # part 1 (shipped checkpoints) + part 2 (wiring demo)
#   prism-rl quickstart --smoke                      # conf/quickstart/smoke.yaml over this file
#   prism-rl quickstart shipped.episodes=100 demo.enabled=false
#   prism-rl quickstart --regime paper shipped.enabled=false   # every stage in the paper regime (regime=paper)
# Budgets chosen so the whole run takes <= 10 min on the 2-core development machine (README, "Measured figures").
regime: default             # prism_rl.sim.REGIMES (default | paper), passed to every stage as regime=<name>
out: outputs/quickstart
progress_seconds: 5.0       # a terminal line at least this often while a stage runs
workers: 2                  # part 1's evaluation stages side by side (one process each)

shipped:                    # part 1: Table 2 from the trained checkpoints in docs/results/checkpoints/
  enabled: true
  checkpoints: auto         # <variant>_seed<seed>.pt (relative: to the source checkout, else the current directory);
                            # auto: docs/results[_<regime>]/checkpoints (an installed package ships none: part 1 is
                            # skipped with a line saying where to get them)
  encoder: encoder.pt       # read by the prism checkpoints (relative: to `checkpoints`)
  variants: [height, prism]
  seeds: [0, 1, 2]          # training seeds: the intervals are across them
  episodes: 16              # fixed scenarios per setting, the same for every policy and seed (docs/results: 500)
  num_envs: 8               # envs per evaluation job
  render_seed: 0            # this seed's jobs also write a video per policy and setting
  ci_method: t              # t: Student-t across the seeds | hierarchical: bootstrap
  bootstrap: 2000
  reference: auto           # printed beside this run's success rates (null or missing: not); auto: docs/results[_<regime>]/t_interval/table2.csv

demo:                       # part 2: the pipeline from scratch; budgets check the wiring, nothing is learned
  enabled: true
  seed: 0
  dataset_samples: 1000     # phase-1 targets (paper: 1e5)
  encoder_epochs: 1
  encoder_d_model: 32
  policy_frames: 4096       # PPO frames per policy: 4 updates (docs/results: 2e6; paper: 2e8)
  policy_envs: 16
  policy_rollout: 64
  policy_minibatches: 8     # ppo.minibatches (must divide policy_envs)
  train_eval_episodes: 4    # the trainer's held-out evaluation at the end (default config: 32)
  eval_settings: [train]    # part 1 covers all five settings
  eval_episodes: 2          # per setting (untrained policies mostly run to the 50 s timeout)
  eval_envs: 2
  render: false             # the videos come from part 1
  bootstrap: 200
