# @package env
# The `paper` regime (values in prism_rl.sim.REGIMES["paper"]; chosen with the headroom probe, docs/headroom):
# HEIGHT's released config as the PRISM paper's Table 2 implies it (HEIGHT's released config): only 20 % of the
# humans react to the robot (HEIGHT's robot.visible_prob = 0.2) and robot goals are 7-9 m away (the 50 s
# time limit fits a 9 m route at 0.5 m/s with room to spare). Explicit env.* overrides win.
# Select it with `regime=paper` in prism-build-interactions, prism-train-encoder, prism-train, prism-eval
# and prism-rl headroom; prism-report and prism-rl quickstart take --regime paper.
regime: paper
