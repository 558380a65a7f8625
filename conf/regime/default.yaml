# @package env
# The project's default regime (values in prism_rl.sim.REGIMES["default"]): every human sees the robot as
# an ORCA agent, robot goals 5-6 m from its start. Explicit env.* overrides win over a regime's values.
regime: default
