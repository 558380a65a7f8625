# Local parallel jobs through joblib (pip install hydra-joblib-launcher):
#   prism-eval -m variant=height,prism seed=0,1,2 hydra/launcher=prism_joblib hydra.launcher.n_jobs=2 num_threads=1
# Each job is a separate process (loky backend): its envs, writers and collectors die with it.
# Give each job one torch thread (num_threads=1) and at most one job per core.
# the plugin's own config (joblib) is the base, named explicitly: Hydra validates against it
defaults:
  - joblib
  - _self_

_target_: hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher
n_jobs: 2                 # concurrent jobs (-1: one per CPU)
backend: null             # the plugin always uses loky (processes)
prefer: processes
require: null
verbose: 0
timeout: null
pre_dispatch: 2*n_jobs
batch_size: auto
temp_folder: null
max_nbytes: null
mmap_mode: r
