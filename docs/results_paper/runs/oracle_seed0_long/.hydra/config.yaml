env:
  setting: train
  num_humans:
  - 5
  - 9
  num_boxes:
  - 8
  - 12
  regime: paper
policy:
  variant: oracle
  action_head: discrete
  num_actions: 9
  continuous_low:
  - -0.5
  - -1.0
  continuous_high:
  - 0.5
  - 1.0
  robot_features: goal_frame
  human_geometry_dim: 4
  style_dim: 128
  style_proj_dim: 8
  robot_embed_dim: 64
  robot_out_dim: 32
  human_embed_dim: 128
  human_heads: 8
  human_out_dim: 64
  attn_dim: 64
  crowd_out_dim: 32
  lidar_scale: 5.0
  lidar_channels:
  - 16
  - 32
  - 32
  - 32
  lidar_kernels:
  - 10
  - 5
  - 5
  - 5
  lidar_strides:
  - 2
  - 2
  - 2
  - 2
  lidar_out_dim: 64
  gru_hidden: 128
  gru_layers: 1
  actor_cells:
  - 256
  - 256
  critic_cells:
  - 256
  - 256
  init_gain: 1.4142135623730951
  actor_out_gain: 0.01
  critic_out_gain: 1.0
ppo:
  num_envs: 32
  rollout_steps: 64
  epochs: 4
  minibatches: 4
  lr: 0.0003
  lr_schedule: linear
  lr_final_fraction: 0.1
  adam_eps: 1.0e-05
  clip_epsilon: 0.2
  clip_value: true
  critic_coeff: 0.25
  loss_critic_type: l2
  entropy_coeff: 0.01
  max_grad_norm: 0.5
  gamma: 0.99
  lmbda: 0.95
  normalize_advantage: true
  value_estimate: collected
seed: 0
device: cpu
total_frames: 8000000
run_name: oracle_seed0_long
resume: true
checkpoint_every: 20
log_every: 1
episode_window: 200
progress: false
logger: tensorboard
collector: sync
collector_workers: 1
collector_oversubscribe: false
ray_address: null
ray_worker_cpus: 1
torch_threads: 1
learner_threads: 0
eval:
  every: 50
  episodes: 32
  seed: 1000003
  max_steps: 600
encoder:
  checkpoint: null
  untrained: false
  config: {}
prism: {}
