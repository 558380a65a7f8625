# Jobs as local subprocesses through submitit (pip install hydra-submitit-launcher): the same
# interface as the Slurm launcher, on this machine (try a cluster sweep locally first).
#   prism-eval -m variant=height,prism seed=0,1 hydra/launcher=prism_submitit_local num_threads=1
# the plugin's own config (submitit_local) is the base, named explicitly: Hydra validates against it
defaults:
  - submitit_local
  - _self_

_target_: hydra_plugins.hydra_submitit_launcher.submitit_launcher.LocalLauncher
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
timeout_min: 60           # per job
cpus_per_task: 1
gpus_per_node: null       # local jobs use the CPU; set device=cuda to use this machine's GPU
tasks_per_node: 1
mem_gb: 4
nodes: 1
name: ${hydra.job.name}
stderr_to_stdout: false
