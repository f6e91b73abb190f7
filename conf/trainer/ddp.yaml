# Data-parallel over N GPUs per node (`trainer.devices=8`) and M nodes (`trainer.num_nodes=M`).
# The per-process batch is data.batch_size (the global batch is batch_size x devices x num_nodes).
# Plain `ddp` re-executes the command line for ranks > 0: fine for a single run; for sweeps use
# hydra/launcher=slurm (SLURM starts one process per GPU) or trainer.strategy=ddp_spawn.
defaults:
  - gpu
  - _self_
strategy: ddp
devices: 8
num_nodes: 1
sync_batchnorm: false     # MTR's BatchNorms use per-GPU statistics (as MTR); true syncs them (GPU only)
