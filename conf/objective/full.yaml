# Table 1 row "Full Model (PRISM)" (prism_rl.train.encoder_config.ObjectiveConfig).
# Terms switched off still get a probe head trained on stop-gradient z, so every row reports a
# stiffness MAE and a reconstruction ADE without that head shaping z. Weights: train_encoder.yaml (objective:).
name: full
label: Full Model (PRISM)
use_recon: true
use_rnc: true
use_reg: true
