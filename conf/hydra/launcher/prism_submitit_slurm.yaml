# A Slurm cluster through submitit (pip install hydra-submitit-launcher). One Slurm job per sweep job.
#   prism-train -m seed=0,1,2 policy=height,prism,oracle ppo=height_paper total_frames=200000000 \
#       hydra/launcher=prism_submitit_slurm hydra.launcher.partition=<partition> \
#       hydra.launcher.gpus_per_node=1 device=cuda          # GPU jobs: request a GPU and use it
#   prism-eval -m ... hydra/launcher=prism_submitit_slurm hydra.launcher.partition=<partition>
# GPU option: gpus_per_node (or gres: "gpu:1") requests the GPU from Slurm; `device=cuda` makes the
# networks (and the env's output tensors) use it. The simulator itself always runs on the CPU, so
# keep cpus_per_task >= 2 for GPU jobs.
# the plugin's own config (submitit_slurm) is the base, named explicitly: Hydra validates against it
defaults:
  - submitit_slurm
  - _self_

_target_: hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
timeout_min: 4320         # 3 days: the paper's 2e8-frame budget (~50 h in HEIGHT's report)
cpus_per_task: 8
gpus_per_node: null       # 1 for GPU training (with device=cuda)
tasks_per_node: 1
mem_gb: 16
nodes: 1
name: ${hydra.job.name}
stderr_to_stdout: false
partition: null           # your cluster's partition
qos: null
comment: null
constraint: null
exclude: null
gres: null                # alternative GPU request, e.g. "gpu:1"
cpus_per_gpu: null
gpus_per_task: null
mem_per_gpu: null
mem_per_cpu: null
account: null
signal_delay_s: 120
max_num_timeout: 0        # >0 resubmits on timeout; prism-train needs resume=true for that
additional_parameters: {}
array_parallelism: 256
setup: null               # shell lines before srun, e.g. ["source .venv/bin/activate"]
