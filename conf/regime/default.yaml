# @package env
# The project's default regime (SimConfig defaults): every human sees the robot, goals 5-6 m away, 50 s.
robot_visible_fraction: 1.0
goal_distance: [5.0, 6.0]
time_limit: 50.0
