# Visibility control: HEIGHT plus, per human, the privileged flag ("agents", "sees_robot") alone.
defaults:
  - height
  - _self_
variant: vis
