# HEIGHT actor-critic (prism_rl.models.height.HeightConfig): the network of Liu et al., "HEIGHT: Heterogeneous
# Interaction Graph Transformer for Robot Navigation in Crowded and Constrained Environments" (2024).
# policy=height is the geometry-only baseline; prism.yaml, oracle.yaml, oracle_vis.yaml and vis.yaml extend
# this file and change only `variant`, so the networks are identical apart from the per-human input row.
variant: height            # height | prism | oracle | oracle_vis | vis
action_head: discrete      # discrete: Categorical(num_actions) over HEIGHT's (dv, dw) increments | continuous: TanhNormal
num_actions: 9
continuous_low: [-0.5, -1.0]   # fallback (v m/s, omega rad/s) bounds when the env gives no bounded spec
continuous_high: [0.5, 1.0]
robot_features: goal_frame # goal_frame: [goal x, goal y in the robot frame, goal distance, v, omega] | raw: [px, py, gx, gy, theta, v, omega]
human_geometry_dim: 4      # [rel px, rel py, vx, vy] in the robot frame
style_dim: 128             # D of ("prism", "z"); set from the encoder checkpoint for policy=prism
style_proj_dim: 8          # Linear(D -> 8): the paper's eight projected style values (+ alpha = nine)
robot_embed_dim: 64
robot_out_dim: 32
human_embed_dim: 128
human_heads: 8
human_out_dim: 64
attn_dim: 64
crowd_out_dim: 32
# lidar_rays: not set here: the LiDAR input size is the env's (env.lidar_rays), see TrainConfig
lidar_scale: 5.0           # metres; LiDAR ranges are divided by this before the convolutions
lidar_channels: [16, 32, 32, 32]
lidar_kernels: [10, 5, 5, 5]
lidar_strides: [2, 2, 2, 2]
lidar_out_dim: 64
gru_hidden: 128
gru_layers: 1
actor_cells: [256, 256]
critic_cells: [256, 256]
init_gain: 1.4142135623730951   # sqrt(2), orthogonal init of the heads' hidden layers
actor_out_gain: 0.01            # near-uniform initial policy
critic_out_gain: 1.0
input_scaling: none        # none: metres, m/s and mu as they are | standard: every input column on one scale
position_scale: 3.0        # standard: metres that map to 1 (relative positions, goal offset and distance)
velocity_scale: 0.5        # standard: m/s that map to 1 (the robot's and the humans' top speed)
turn_scale: 1.0            # standard: rad/s that map to 1 (the robot's top turn rate)
stiffness_mean: 0.5        # standard: mu -> (mu - mean) / std (mean and std of mu ~ U[0, 1])
stiffness_std: 0.2887
time_input: false          # true: the share of the time limit left joins the robot node (time-aware policy)
