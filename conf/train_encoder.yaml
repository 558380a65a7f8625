# prism-train-encoder: phase 1 of PRISM (paper sections 3.2 and 4.3, Table 1).
# Schema: prism_rl.train.encoder_config.EncoderTrainConfig (schema/train_encoder; data: is
# prism_rl.data.InteractionDataConfig plus build_if_missing / overwrite, schema/interaction_data): every
# field, its default and its meaning are there; this file holds only what differs from it (and seed /
# progress, which the run directory and data.progress read when prism-build-interactions composes the
# file without the trainer's schema). `prism-train-encoder --cfg job` prints every field.
# One row:       prism-train-encoder objective=rnc_reg seed=1
# Table 1:       prism-train-encoder -m objective=full,recon_only,reg_only,rnc_only,recon_reg,rnc_reg,recon_rnc seed=0,1,2
# T4P baseline:  prism-train-encoder -m model=t4p seed=0,1,2   (conf/model/t4p.yaml)
# Dataset only:  prism-build-interactions            (reads the data: section, e.g. data.num_samples=20000)
defaults:
  - optional schema@_here_: train_encoder   # prism_rl.train.encoder_config.EncoderTrainConfig
  - schema@data: interaction_data           # its data: section alone (prism-build-interactions reads only that)
  - objective: full
  - regime@data.env: default   # conf/regime/*.yaml into data.env: default | paper
  - model: prism          # prism | t4p (conf/model/)
  - _self_

seed: 0                   # initialisation, minibatch order and dropout (the dataset's is data.seed)
progress: true            # tqdm bars (data.progress follows it)

# weights shared by every Table 1 row (prism_rl.objectives.PrismLossConfig); a row (conf/objective/)
# only switches terms on or off. Override as objective.recon_weight=...
objective:
  recon_weight: 5.0       # on the Recon MSE in metres / m/s (mean over T x 4); the paper's 1.0 is on a scale it does not state (docs/table1)

data:                     # prism_rl.data.InteractionDataConfig + build_if_missing / overwrite (schema/interaction_data)
  path: outputs/datasets/${regime_tag:interactions,${data.env.regime}}   # interactions_<regime> outside the default regime
  progress: ${progress}

# prism_rl.models.PrismEncoderConfig fields (T is data.history); the sizes every published encoder has
encoder:
  d_model: 64
  heads: 2               # 2 heads: 1.3-2x faster than 4 on a CPU (online inference cost, measured on the 2-core machine)
  layers: 1
  D: 128
  dropout: 0.0           # 0.1 makes a CPU step ~20x slower (attention-dropout masks); the encoder is small and the data plentiful
  ffn_dim: 128
  head_hidden: 128
  decoder_hidden: 128
  regressor_hidden: 64

hydra:
  run:
    dir: outputs/encoder/${regime_tag:${model.row},${data.env.regime}}/seed${seed}_${now:%Y%m%d-%H%M%S}
  sweep:
    dir: outputs/encoder/${regime_tag:sweep,${data.env.regime}}_${now:%Y%m%d-%H%M%S}
    subdir: ${model.row}_seed${seed}
  job:
    chdir: false
