# One SLURM job per run of a sweep (hydra-submitit-launcher): `python train.py -m hydra/launcher=slurm ...`.
# SLURM starts trainer.devices tasks per node; Lightning reads the ranks from SLURM (no re-launch).
defaults:
  - submitit_slurm

timeout_min: 4320
nodes: ${trainer.num_nodes}
tasks_per_node: ${trainer.devices}
gpus_per_node: ${trainer.devices}
cpus_per_task: 8
mem_gb: null
partition: null
account: null
qos: null
constraint: null
array_parallelism: 64
setup: []
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
