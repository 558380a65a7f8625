# Setting `less_crowded` (fewer humans; PRISM paper section 4.1): 0-4 humans, 8-12 furniture boxes.
# Keys are prism_rl.sim.SimConfig fields (see its docstrings); add any field here to override it,
# e.g. `robot_visible_fraction: 0.2` (HEIGHT's value) or `action_space: continuous`.
setting: less_crowded
num_humans: [0, 4]
num_boxes: [8, 12]
