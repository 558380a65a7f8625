# Table 1 row "RnC Only" (prism_rl.train.encoder_config.ObjectiveConfig).
# Terms switched off still get a probe head trained on stop-gradient z, so every row reports a
# stiffness MAE and a reconstruction ADE without that head shaping z. Weights: train_encoder.yaml (objective:).
name: rnc_only
label: RnC Only
use_recon: false
use_rnc: true
use_reg: false
