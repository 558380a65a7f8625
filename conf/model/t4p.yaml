# The T4P baseline (prism_rl.models.t4p.T4PEncoder; Park et al., CVPR 2024), trained self-supervised:
#   prism-train-encoder model=t4p seed=0            # = python -m prism_rl.train.encoder model=t4p
#   prism-train-encoder -m model=t4p seed=0,1,2     # the Table 1 row
# Schema: prism_rl.models.t4p.T4PConfig (T is data.history). Not read for this model: objective,
# encoder, standardize_inputs, recon_units (PRISM's).
name: t4p
row: t4p                  # Table 1 row name (metrics.json "row", run directory)
label: T4P
d_model: 64               # token width = out_dim (T4P: 128); 64 keeps 3 seeds within the CPU budget
heads: 2                  # T4P: 8; 2 heads of 32 (CPU: small heads are slow, see encoder.heads)
layers: 2                 # scene-transformer blocks (T4P: 4)
decoder_layers: 1         # MAE decoder blocks (T4P: 4)
ffn_dim: 128              # feed-forward width (T4P: mlp_ratio 4 = 512)
embed_hidden: 128         # per-actor history / future embedding MLP
forecast_hidden: 128      # forecasting head (T4P's dense_predictor: 256)
future_frames: 10         # the last 1 s of a 3 s window is its future; the first 2 s its history
mask_ratio: 0.5           # T4P's actor_mask_ratio: half of the actors hide their history, the others their future
ttt_steps: 5              # test-time Adam steps on the actor tokens (0: none)
ttt_lr: 0.01              # T4P's lr2 for the actor tokens
forecast_weight: 1.0      # T4P's loss weights: forecast, hidden histories, hidden futures
history_weight: 1.0
future_weight: 1.0
