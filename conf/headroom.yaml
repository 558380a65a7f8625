# prism-rl headroom: the model-predictive planner under one crowd model (prism_rl.headroom.probe.HeadroomConfig).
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
  - env: train            # the density setting: conf/env/*.yaml
  - regime: default       # conf/regime/*.yaml: default | paper (merged into env; explicit env.* overrides win)
  - _self_

crowd_model: "true"       # true | nominal | constant_velocity | estimated (prism_rl.headroom.planner.CROWD_MODELS)
episodes: 300             # scenarios played per cell (the probe's bar: >= 300)
eval_seed: 20240601       # scenario list seed (prism-eval's default: the same lists)
num_envs: 16              # envs stepped together
num_threads: 1            # torch threads (the encoder of crowd_model=estimated)
encoder_checkpoint: docs/results/checkpoints/encoder.pt   # crowd_model=estimated: the PRISM encoder
prism: {}                 # keyword arguments of prism_rl.transforms.prism_transforms (estimated only)

planner:                  # prism_rl.headroom.planner.PlannerConfig (every field documented there)
  horizon: 20             # steps of 0.1 s: 2 s
  replan_every: 2
  v_targets: [0.0, 0.25, 0.5]
  w_targets: [-1.0, -0.4, 0.0, 0.4, 1.0]
  prediction: shared      # shared (one crowd rollout, robot on its previous plan) | per_candidate (16x the ORCA cost)
  discount: 0.95
  nominal_mu: 0.5
  collision_margin: 0.12
  grid_resolution: 0.1
  field_clearance: 0.1
  field_penalty: 4.0
  field_blocked: 1000.0
  tile_spacing: 30.0
  visibility: known       # known: told who sees the robot | unknown: every human gets the prior's more likely label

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
