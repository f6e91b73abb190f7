# python evaluate.py ckpt_path=RUN/checkpoints/last.ckpt [data.val_dir=CACHE] [output=metrics.json]
#                    [save_predictions=true predictions=predictions.npz]
# The model, its data config (sample sizes) and K come from the checkpoint; `data.*` here overrides
# the checkpoint's data config (null = keep).
defaults:
  - _self_
  - paths: default

ckpt_path: ???
output: metrics.json          # metrics + breakdowns (JSON); also printed
breakdowns: true              # per object type / trajectory type / Kalman difficulty
save_predictions: false       # write the kept hypotheses (agent and world frame), labels and per-sample metrics
predictions: predictions.npz  # numpy npz, no pickle (np.load(..., allow_pickle=False))

data:
  val_dir: null               # the cache to evaluate (default: the checkpoint's val split)
  val_batch_size: null
  num_workers: null

trainer:
  accelerator: auto
  devices: 1
  num_nodes: 1
  strategy: auto
  precision: 32-true
  enable_progress_bar: true
  limit_val_batches: null

hydra:
  job:
    chdir: false
  run:
    dir: ${paths.output_dir}/eval/${now:%Y-%m-%d_%H-%M-%S-%f}
  output_subdir: null
