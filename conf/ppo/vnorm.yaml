# The learner of docs/learning/robustness: conf/ppo/default.yaml with value targets of order 1 and no value
# clipping. Rewards are divided by a running standard deviation of the discounted return
# (prism_rl.train.ppo.ReturnScaler) and the value loss is not clipped; the best learner the protocol
# (prism-rl bench robustness, its config `vnorm`) measured in the `paper` regime, where today's default
# stalls in most seeds.
defaults:
  - default
  - _self_

reward_scaling: true
clip_value: false
