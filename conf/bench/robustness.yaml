# python -m prism_rl.bench robustness: the learner protocol (prism_rl.eval.protocol).
# Trains every (config, arm, seed) for a short fixed budget (the LR schedule of that budget), then
# reads each run the same way: held-out success at the end and the training-window success late in
# the run, which sorts runs into fast and slow ("stalled") ones.
frames: 1500000           # total_frames of every run (the linear LR schedule decays over this budget)
window: [1250000, 1500000]  # frames over which the training-window rates of metrics.jsonl are averaged
slow_threshold: 0.20      # a seed is slow when its training-window success is <= this
takeoff_success: 0.10     # a run's take-off: the first frame at which its training success reaches this
final_episodes: 200       # held-out episodes of the final evaluation (the fixed list: eval.seed + 1 + i)
regime: paper             # conf/regime/*.yaml of every run
seeds: [0, 1, 2, 3]
arms: [height, oracle]    # policy variants (conf/policy/)
# overrides of every run (periodic evaluations give the held-out curves)
common: [eval.every=50, progress=false]
# candidate learners: name -> prism-train overrides on top of conf/train.yaml
configs:
  baseline: []                                            # ppo=default as it is
  epochs4: [ppo=epochs4]                                  # the earlier 4 epochs x 4 minibatches preset
  vnorm: [ppo.reward_scaling=true, ppo.clip_value=false]  # value targets of order 1, no value clipping
  timeaware: [ppo.time_limit=terminal, policy.time_input=true]  # a timeout ends the task; the robot knows the time left
  lr1e-4: [ppo.lr=1.0e-4, ppo.max_grad_norm=1.0]          # a smaller step, a looser gradient clip
  scaled: [policy.input_scaling=standard]                 # every input column on one scale
  lrconst: [ppo.lr_schedule=constant]                     # no decay: lr 3e-4 to the end of the short budget
  # vnorm with a tenth of the entropy bonus: the policy may leave the near-uniform start sooner
  vnorm_ent: [ppo.reward_scaling=true, ppo.clip_value=false, ppo.entropy_coeff=0.001]
  # a control, not a candidate: vnorm with each human's extra inputs attached to another human of the same
  # env (one permutation per episode); for `oracle`, the column and its values without who they belong to
  vnorm_shuffled: [ppo.reward_scaling=true, ppo.clip_value=false, policy.input_control=shuffled]
  # the default regime's task (goals 5-6 m, every human reacts to the robot) moving to the paper regime's
  # over the first half of the budget; the training window (1.25-1.5e6) is at the paper regime's task
  curriculum: [curriculum.frames=750000, "curriculum.goal_distance=[5.0,6.0]", curriculum.robot_visible_fraction=1.0]
  combined: [ppo.reward_scaling=true, ppo.clip_value=false, ppo.time_limit=terminal, policy.time_input=true,
             policy.input_scaling=standard]
# control config -> the config it is read against: the report compares each control arm with the same arm
# and with `height` of that config (the control's own `height` would train the same network on the same inputs)
controls: {vnorm_shuffled: vnorm}
