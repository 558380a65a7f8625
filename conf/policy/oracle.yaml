# Oracle control: HEIGHT plus, per human row, the true social stiffness mu from ("agents", "stiffness").
defaults:
  - height
  - _self_
variant: oracle
