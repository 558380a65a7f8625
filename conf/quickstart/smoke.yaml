# prism-rl quickstart --smoke: tiny budgets over conf/quickstart/default.yaml; checks that every stage
# connects (a few minutes), says nothing about any policy.
shipped:
  seeds: [0, 1]
  episodes: 2
  num_envs: 2
  bootstrap: 100
demo:
  dataset_samples: 300
  encoder_epochs: 1
  encoder_d_model: 16
  policy_frames: 256
  policy_envs: 4
  policy_rollout: 32
  policy_minibatches: 2
  train_eval_episodes: 2
  eval_episodes: 2
  eval_envs: 2
  render: false             # the shipped part already renders (videos of untrained policies run to the 50 s timeout)
  bootstrap: 100
