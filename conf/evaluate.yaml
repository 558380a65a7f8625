# prism-eval: deterministic evaluation episodes of one policy in one setting
# (schema: prism_rl.eval.config.EvaluateConfig; every field documented there).
#
#   prism-eval variant=height seed=0                        # outputs/policy_multirun/height_train_seed0/checkpoints/final.pt
#   prism-eval variant=prism seed=1 env=more_crowded render=true
#   prism-eval variant=goal episodes=500                    # scripted reference, no checkpoint
#   prism-eval -m variant=height,prism,oracle seed=0,1,2 \
#       env=train,less_crowded,more_crowded,less_constrained,more_constrained
#   prism-eval -m variant=prism seed=0,1,2 ablation=alpha_removed,z_shuffled,z_zeroed env=train
#   prism-eval -m ... hydra/launcher=prism_joblib                  # local parallel jobs (conf/hydra/launcher/)
#   prism-report outputs/eval/table2                        # Table 2, curves
#
# Every job writes records.csv, summary.json, tb/ (and videos/) to
# outputs/eval/<sweep_name>/<variant>_<ablation>_<setting>_seed<seed>, single run or multirun alike,
# so one sweep directory collects everything prism-report reads. A directory holding another job's
# results (another checkpoint, episodes, eval_seed, env) is refused unless overwrite=true; every job's
# config is checked before anything is written.
defaults:
  - env: train            # the evaluation setting: conf/env/*.yaml
  - regime: default        # conf/regime/*.yaml: default | paper (merged into env)
  - _self_

variant: height           # height | prism | oracle (from a checkpoint) | random | goal (references)
seed: 0                   # training seed of the checkpoint (checked against the checkpoint)
ablation: none            # none | alpha_removed | z_shuffled | z_zeroed (variant=prism only)
checkpoint: null          # explicit checkpoint path; null: checkpoint_template
train_dir: outputs/policy_multirun   # where `prism-train -m ...` put its runs
train_setting: train      # the setting the policies were trained in (part of the run name)
checkpoint_template: ${train_dir}/${variant}_${regime_tag:${train_setting},${env.regime}}_seed${seed}/checkpoints/final.pt
encoder_checkpoint: null  # variant=prism: replace the encoder path recorded in the checkpoint

episodes: 500             # the paper: 500 per setting
eval_seed: 20240601       # scenario list seed; disjoint from training seeds and the trainer's eval.seed
num_envs: 100             # envs stepped together (batched); capped at `episodes`
deterministic: true       # argmax actions (the paper's protocol)
device: cpu               # cpu | cuda | cuda:<i>
max_batched_steps: 0      # safety cap; 0 = (ceil(episodes / num_envs) + 1) * (time limit steps + 1)
num_threads: 1            # torch threads per job (null: torch's default; 1 is faster on a busy CPU)
tensorboard: true         # summary scalars (and videos) in <job dir>/tb
logger: null              # tensorboard | csv | none (TorchRL loggers); null: tensorboard when `tensorboard` is true
overwrite: false          # true: replace a job directory that holds another job's results (else refused)

render: false             # true: top-down GIFs of the first render_options.episodes episodes
render_options:
  episodes: 1
  every: 2                # one frame per 2 control steps (0.2 s)
  width: 320               # arena view, pixels
  height: 320
  legend_height: 40       # strip below the arena: the mu colour bar (0: none)
  dpi: 100
  heading_length: 0.6     # m, the robot's heading arrow
  velocity_seconds: 1.5   # each human's velocity arrow: this many seconds of motion
  final_frame_seconds: 2.0  # the last frame (outcome written over it) shows this long
  playback_speed: 2.0     # x real time
  gif: true               # <job dir>/videos/episode_<k>.gif
  tensorboard: true       # and an animated image in TensorBoard

ablation_options:
  alpha_value: 0.0        # alpha_removed: alpha := 0 (a zero input = the input removed)
  z_value: 0.0            # z_zeroed: z := 0
  shuffle_seed: 0         # z_shuffled: permutation generator seed

goal_policy:              # variant=goal (scripted, ignores humans and furniture)
  heading_gain: 2.0
  speed_cos_power: 2.0
  tolerance_fraction: 0.5

outputs: outputs/eval
sweep_name: ${regime_tag:table2,${env.regime}}   # table2, or table2_<regime> outside the default regime
job_name: ${variant}_${ablation}_${env.setting}_seed${seed}

hydra:
  run:
    dir: ${outputs}/${sweep_name}/${job_name}
  sweep:
    dir: ${outputs}/${sweep_name}
    subdir: ${job_name}
  job:
    chdir: false
