# prism-train: PPO for the HEIGHT / PRISM / oracle navigation policy (prism_rl.train.config.TrainConfig).
#   prism-train policy=height                      # geometry-only baseline
#   prism-train policy=prism encoder.checkpoint=PATH
#   prism-train policy=oracle ppo=height_paper total_frames=200000000   # HEIGHT's budget: 2e8 frames
#   prism-train run_name=NAME resume=true          # continue a killed run from its last checkpoint
defaults:
  - env: train          # conf/env/*.yaml: setting + SimConfig overrides
  - regime: default     # conf/regime/*.yaml: default | paper (merged into env; explicit env.* overrides win)
  - policy: height      # height | prism | oracle (conf/policy/)
  - ppo: default        # default (CPU-tuned) | epochs4 (the default before issue 14) | height_paper (conf/ppo/)
  - _self_

seed: 0                 # torch / numpy / python RNGs and the training scenario stream
device: cpu             # cpu | cuda | cuda:<i> (network and env output tensors)
total_frames: 2000000   # env steps summed over all envs
run_name: ${policy.variant}_${regime_tag:${env.setting},${env.regime}}_seed${seed}   # <setting>_<regime> outside the default regime
resume: false           # true: continue outputs/policy/<run_name>/checkpoints/last.pt
checkpoint_every: 20    # updates between atomic checkpoints (one more at the end)
log_every: 1            # updates between TensorBoard scalars
episode_window: 200     # recent episodes behind the success / collision / timeout rates
progress: true          # tqdm bar: frames, frames/s, recent success rate
logger: tensorboard     # tensorboard | csv | none (TorchRL loggers)
collector: sync         # sync: collect then optimise (deterministic) | async: worker processes collect the
                        # next batches while this one optimises (~2x frames/s on 2 free cores, not bitwise
                        # deterministic, batches up to collector_workers updates behind) | multi: workers
                        # share the envs, collect each batch together (on-policy) | ray: as multi, on Ray
collector_workers: 1    # worker processes (async: num_envs envs each; multi / ray: num_envs / workers each)
collector_oversubscribe: false  # allow more busy local processes than CPU cores (refused otherwise)
ray_address: null       # collector=ray: null = local Ray on 127.0.0.1 | auto = this node's cluster | host:port | ray://head:10001
ray_connect_timeout: 10.0  # seconds to reach ray_address before anything is built
ray_worker_cpus: 1      # CPUs Ray reserves per worker actor
torch_threads: 1        # torch.set_num_threads (0: torch default); 1 wins on a small shared CPU, where
                        # two OpenMP threads spin-wait on each other while the simulator holds a core
learner_threads: 0      # torch threads of the optimisation phase only (0: torch_threads); 2 with collector=sync
                        # on an otherwise idle 2-core machine: nothing else runs while it optimises

eval:
  every: 25             # updates between evaluations on held-out seeds (0: never)
  episodes: 32          # one episode per eval env, deterministic actions
  seed: 1000003         # held-out scenario seed (must differ from `seed`)
  max_steps: 600        # safety cap; the env's 50 s time limit (500 steps) ends episodes first
  video_every: 0        # record one episode into the logger every this many evaluations (0: never)
  video_size: 128       # pixels of the recorded frames

encoder:                # policy=prism only: the frozen phase-1 encoder
  checkpoint: null      # path of the encoder checkpoint
  untrained: false      # true: random encoder (smoke tests only)
  config: {}            # PrismEncoderConfig fields for the untrained encoder

prism: {}               # keyword arguments of prism_rl.transforms.prism_transforms (the training env
                        # defaults to history_output: when_encoding, the policy reads z and alpha only)

hydra:
  run:
    dir: outputs/policy/${run_name}
  sweep:
    dir: outputs/policy_multirun
    subdir: ${run_name}
  job:
    chdir: false
