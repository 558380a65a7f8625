# Setting `less_constrained` (fewer boxes; PRISM paper section 4.1): 5-9 humans, 3-7 furniture boxes.
# Keys are prism_rl.sim.SimConfig fields (see its docstrings); add any field here to override it,
# e.g. `robot_visible_fraction: 0.2` (HEIGHT's value) or `action_space: continuous`.
setting: less_constrained
num_humans: [5, 9]
num_boxes: [3, 7]
