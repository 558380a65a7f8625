# Visibility control: the oracle's row plus, per human, the privileged flag ("agents", "sees_robot")
# (whether that human reacts to the robot): what the headroom planner knows besides mu.
defaults:
  - height
  - _self_
variant: oracle_vis
