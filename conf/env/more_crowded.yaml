# Setting `more_crowded` (more humans; PRISM paper section 4.1): 10-14 humans, 8-12 furniture boxes.
# Keys are prism_rl.sim.SimConfig fields (see its docstrings); add any field here to override it,
# e.g. `robot_visible_fraction: 0.2` (HEIGHT's value) or `action_space: continuous`.
setting: more_crowded
num_humans: [10, 14]
num_boxes: [8, 12]
