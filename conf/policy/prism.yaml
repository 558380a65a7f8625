# PRISM policy: HEIGHT plus, per human row, Linear(D -> 8)(z) and alpha from the frozen encoder.
defaults:
  - height
  - _self_
variant: prism
