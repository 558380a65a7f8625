# prism-eval: deterministic evaluation episodes of one policy in one setting.
# Schema: prism_rl.eval.config.EvaluateConfig (schema/evaluate): every field, its default and its meaning
# are there; this file holds only what differs from it. `prism-eval --cfg job` prints every field.
#
#   prism-eval variant=height seed=0                        # the checkpoint of prism-train's run height_train_seed0:
#                                                           # outputs/policy/... (a single run) or outputs/policy_multirun/...
#   prism-eval variant=prism seed=1 env=more_crowded render=true
#   prism-eval variant=height checkpoint=path/to/final.pt   # any checkpoint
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
  - schema/evaluate@_here_   # prism_rl.eval.config.EvaluateConfig (first: the groups and this file merge into it)
  - env: train             # the evaluation setting: conf/env/*.yaml
  - regime: default        # conf/regime/*.yaml: default | paper (merged into env)
  - _self_

variant: height           # height | prism | oracle | oracle_vis | vis (from a checkpoint) | random | goal (references)
seed: 0                   # training seed of the checkpoint (checked against the checkpoint)
checkpoint: null          # explicit checkpoint path; null: checkpoint_template, or <train_dir>/<train_run>/checkpoints/final.pt
train_dir: null           # where prism-train put its runs; null: outputs/policy (single run) or outputs/policy_multirun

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
