# prism-rl headroom: the model-predictive planner under one crowd model.
# Schema: prism_rl.headroom.probe.HeadroomConfig (schema/headroom; planner: is
# prism_rl.headroom.planner.PlannerConfig): every field, its default and its meaning are there; this file
# holds only what differs from it. `prism-rl headroom --cfg job` prints every field.
# Every crowd model plays the same scenario list (eval_seed), so cells pair episode by episode.
#
#   prism-rl headroom crowd_model=nominal                         # one cell, 300 episodes of `train`
#   prism-rl headroom -m '+env.robot_visible_fraction=0.2,1.0' '+env.goal_distance=[7,9],[5,6]' \
#       crowd_model=true,nominal,estimated,constant_velocity sweep_name=probe
#   prism-rl headroom -m regime=paper env=train,less_crowded,more_crowded,less_constrained,more_constrained \
#       crowd_model=true,nominal,estimated,constant_velocity
#   prism-rl headroom-report outputs/headroom/<sweep> --out docs/headroom
# A re-run of a sweep keeps its finished cells (same config) and plays the rest.
#
# Hydra reads the bare word `true` as a boolean: crowd_model=true is taken as the model "true".
defaults:
  - schema/headroom@_here_   # prism_rl.headroom.probe.HeadroomConfig (first: the groups and this file merge into it)
  - env: train            # the density setting: conf/env/*.yaml
  - regime: default       # conf/regime/*.yaml: default | paper (merged into env; explicit env.* overrides win)
  - _self_

sweep_name: default
cell: ${crowd_model_name:${crowd_model}}_${env_tag:${env}}   # e.g. true_train_vis0.2_goal7-9, nominal_more_crowded_paper

hydra:
  run:
    dir: outputs/headroom/${sweep_name}/${cell}
  sweep:
    dir: outputs/headroom/${sweep_name}
    subdir: ${cell}
  job:
    chdir: false
