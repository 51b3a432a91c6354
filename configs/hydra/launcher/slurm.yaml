# SLURM cluster launcher: hydra-submitit-launcher's submitit_slurm with the sizes of one
# training run (one GPU, a few CPU cores for the env and the replay buffer).
#   python recipes/mtc_sac.py -m hydra/launcher=slurm hydra.launcher.partition=<partition> seed=0,1,2 algo=mtc,sac
# Any submitit_slurm key can be overridden the same way (qos, account, constraint, mem_gb,
# additional_parameters, setup, ...).
defaults:
  - submitit_slurm

# the cluster's partition (queue); required by most clusters
partition: null
gpus_per_node: 1
cpus_per_task: 4
tasks_per_node: 1
nodes: 1
mem_gb: 32
# 1M frames take about a day on one GPU (paper settings); resume with resume=<run folder>
timeout_min: 1440
# jobs of the array running at once
array_parallelism: 64
