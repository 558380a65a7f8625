"""Training entry points (Hydra): ``encoder`` (phase 1) and ``policy`` (phase 2).

Kept free of imports so ``import prism_rl.train.encoder`` does not load the policy stack.
"""
