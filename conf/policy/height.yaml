# HEIGHT actor-critic (prism_rl.models.height.HeightConfig, every field documented there): the network of
# Liu et al., "HEIGHT: Heterogeneous Interaction Graph Transformer for Robot Navigation in Crowded and
# Constrained Environments" (2024). policy=height is the geometry-only baseline; prism.yaml, oracle.yaml,
# oracle_vis.yaml and vis.yaml extend this file and change only `variant`, so the networks are identical
# apart from the per-human input row. Its input sizes come from the env and the encoder:
# policy.lidar_rays follows env.lidar_rays, policy.style_dim the encoder checkpoint (policy=prism).
defaults:
  - optional /schema@_here_: policy   # prism_rl.models.height.HeightConfig
  - _self_

variant: height            # height | prism | oracle | oracle_vis | vis
