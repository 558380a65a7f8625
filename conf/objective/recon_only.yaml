# Table 1 row "Recon Only" (prism_rl.train.encoder.ObjectiveConfig).
# Terms switched off still get a probe head trained on stop-gradient z, so every row reports a
# stiffness MAE and a reconstruction ADE without that head shaping z.
name: recon_only
label: Recon Only
use_recon: true
use_rnc: false
use_reg: false
recon_weight: 5.0      # on the MSE in metres / m/s (mean over T x 4); paper 1.0 on its unstated scale (docs/table1)
rnc_weight: 1.0
reg_weight: 0.1
temperature: 2.0
probe_disabled_heads: true
probe_weight: 1.0
