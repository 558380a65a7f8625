# The 4-epoch preset: conf/ppo/default.yaml with 4 epochs x 4 minibatches (8 env sequences x 64 steps =
# 512 samples per gradient step). docs/results, docs/results_paper and docs/learning's 4-epoch run were
# trained with it: pass ppo=epochs4 to reproduce them or to continue their runs (resume refuses another
# ppo config; tests/train/test_config_schema.py checks that it still composes to their saved config.json).
defaults:
  - default
  - _self_

epochs: 4
minibatches: 4
