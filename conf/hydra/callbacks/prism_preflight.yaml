# The pre-flight of every prism-rl Hydra command (prism_rl.launch.Preflight): each job of a run or a
# sweep is checked before Hydra writes anything. The commands select it (hydra/callbacks=prism_preflight);
# an option of your own keeps it by listing it in its defaults:
#   defaults:
#     - prism_preflight
#   my_callback:
#     _target_: my_package.MyCallback
prism_preflight:
  _target_: prism_rl.launch.Preflight
