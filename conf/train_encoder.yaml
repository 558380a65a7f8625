# prism-train-encoder: phase 1 of PRISM (paper sections 3.2 and 4.3, Table 1).
# Schema: prism_rl.train.encoder_config.EncoderTrainConfig (every field documented there).
# One row:       prism-train-encoder objective=rnc_reg seed=1
# Table 1:       prism-train-encoder -m objective=full,recon_only,reg_only,rnc_only,recon_reg,rnc_reg,recon_rnc seed=0,1,2
# T4P baseline:  prism-train-encoder -m model=t4p seed=0,1,2   (conf/model/t4p.yaml)
# Dataset only:  prism-build-interactions            (reads the data: section below)
defaults:
  - objective: full
  - regime@data.env: default   # conf/regime/*.yaml into data.env: default | paper
  - model: prism          # prism | t4p (conf/model/)
  - _self_

# weights shared by every Table 1 row (prism_rl.objectives.PrismLossConfig); a row (conf/objective/)
# only switches terms on or off. Override as objective.recon_weight=...
objective:
  recon_weight: 5.0       # on the Recon MSE in metres / m/s (mean over T x 4); the paper's 1.0 is on a scale it does not state (docs/table1)
  rnc_weight: 1.0
  reg_weight: 0.1
  temperature: 2.0        # RnC tau
  probe_disabled_heads: true
  probe_weight: 1.0

seed: 0
device: cpu
num_threads: null
epochs: 10
batch_frames: 32          # frames per minibatch (~256 targets in the train setting)
progress: true
retest_checkpoint: null   # a checkpoint_best.pt of this config whose run dir was lost: test it again, train nothing

# prism_rl.data.InteractionDataConfig (+ build_if_missing / overwrite)
data:
  path: outputs/datasets/${regime_tag:interactions,${data.env.regime}}   # interactions_<regime> outside the default regime
  build_if_missing: false # build the dataset when data.path has none (single runs; build once before a multirun)
  overwrite: false        # rebuild even if it exists
  num_samples: 100000     # targets (one human with its context), paper: 1e5 interaction frames
  seed: 0
  num_envs: 32
  setting: train
  env: {}                 # extra CrowdNavEnv / SimConfig overrides
  history: 30             # T frames (3 s at 10 Hz)
  stride: 10              # env steps between recorded windows of one env
  interaction_radius: 2.5 # another agent within this distance at the last frame (StyleEncoder gate)
  split: [0.8, 0.1, 0.1]  # train / val / test, by episode
  max_env_steps: 200000
  progress: ${progress}
  behaviour:
    cruise_speed: 0.9
    heading_gain: 2.0
    avoid_range: 1.0
    avoid_gain: 1.5
    slide_gain: 1.0
    stop_range: 0.35
    heading_noise_std: 0.5
    heading_noise_corr: 0.97
    epsilon: 0.1

# standardise [px, py, vx, vy] with the train split's mean / std inside the saved encoder
# (StandardizedEncoder); raw metres vs m/s made stiffness several times slower to learn
standardize_inputs: true
# Recon MSE in raw units (metres, m/s: the paper's ||X - X_hat||^2, dominated by positions, which the
# ADE measures) or standardized (velocities weigh as much as positions)
recon_units: raw

# prism_rl.models.PrismEncoderConfig fields (T is data.history)
encoder:
  d_model: 64
  heads: 2               # 2 heads: 1.3-2x faster than 4 on a CPU (online inference cost, issue 3 benchmark)
  layers: 1
  D: 128
  dropout: 0.0           # 0.1 makes a CPU step ~20x slower (attention-dropout masks); the encoder is small and the data plentiful
  ffn_dim: 128
  head_hidden: 128
  decoder_hidden: 128
  regressor_hidden: 64

optim:
  lr: 3.0e-3              # 1e-3: slower (smoke, 1e4 samples, 6 epochs: ADE 0.17 vs 0.12 m)
  weight_decay: 1.0e-4
  betas: [0.9, 0.999]
  eps: 1.0e-8
  grad_clip: 1.0

schedule:
  name: cosine            # cosine | linear | constant (after a linear warm-up)
  warmup_steps: 100
  min_lr_ratio: 0.05

eval:
  rank_subset: 2000       # fixed test subset for manifold rank and t-SNE
  subset_seed: 0
  probe_ridge: 1.0e-3
  probe_train_max: 50000
  batch_frames: 256

log:
  tensorboard: true
  every_steps: 20
  projector_samples: 1000

hydra:
  run:
    dir: outputs/encoder/${regime_tag:${model.row},${data.env.regime}}/seed${seed}_${now:%Y%m%d-%H%M%S}
  sweep:
    dir: outputs/encoder/${regime_tag:sweep,${data.env.regime}}_${now:%Y%m%d-%H%M%S}
    subdir: ${model.row}_seed${seed}
  job:
    chdir: false
