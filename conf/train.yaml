# prism-train: PPO for the HEIGHT / PRISM / oracle navigation policy.
# Schema: prism_rl.train.config.TrainConfig (schema/train): every field, its default and its meaning are
# there; this file holds only what differs from it. `prism-train --cfg job` prints every field.
#   prism-train policy=height                      # geometry-only baseline
#   prism-train policy=prism encoder.checkpoint=PATH
#   prism-train policy=oracle ppo=height_paper total_frames=200000000   # HEIGHT's budget: 2e8 frames
#   prism-train run_name=NAME resume=true          # continue a killed run from its last checkpoint
#   prism-train collector=async ppo.lr=1e-4 eval.every=10 logger=csv   # any field, no `+` needed
defaults:
  - schema/train@_here_   # prism_rl.train.config.TrainConfig (first: the groups and this file merge into it)
  - env: train          # conf/env/*.yaml: setting + SimConfig overrides (`+env.<field>=...` adds one)
  - regime: default     # conf/regime/*.yaml: default | paper (merged into env; explicit env.* overrides win)
  - policy: height      # height | prism | oracle | oracle_vis | vis (conf/policy/)
  - ppo: default        # default (CPU-tuned) | epochs4 (4 epochs x 4 minibatches, docs/results) | vnorm (return scaling, no value clipping) | height_paper (conf/ppo/)
  - _self_

# <variant>_<setting>[_<regime>]_seed<seed>: the regime only outside the default one
run_name: ${policy.variant}_${regime_tag:${env.setting},${env.regime}}_seed${seed}

hydra:
  run:
    dir: outputs/policy/${run_name}
  sweep:
    dir: outputs/policy_multirun
    subdir: ${run_name}
  job:
    chdir: false
