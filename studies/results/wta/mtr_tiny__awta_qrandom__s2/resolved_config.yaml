seed: 2
flush_denormal: true
ckpt_path: null
run_dir: /work/main/studies/results/wta/mtr_tiny__awta_qrandom__s2
run_name: callbacks.plots=null,data.synthetic.seed=0,data.synthetic.train_scenes=4000,data.synthetic.val_scenes=600,data=synthetic,logger=csv,loss.T0=10.0,loss.linear_end=30,loss.rho=0.834,loss.schedule=exp,loss=awta,model.intention_points=/work/main/data/study/intention_points_64_synthetic_s0_n4000_600_a32_m64_p6x2.5_resample.npz,model.optimizer.lr=0.001,model.query_init=random,model=mtr_tiny,seed=2,trainer.enable_model_summary=False,trainer.enable_progress_bar=False,trainer.max_epochs=30
module:
  num_modes: 6
  miss_threshold: 2.0
  breakdowns: false
paths:
  data_dir: /work/main/data/study
  output_dir: outputs
data:
  sample:
    past_len: 21
    future_len: 60
    current_frame: null
    max_agents: 32
    max_polylines: 64
    max_points: 6
    point_spacing: 2.5
    map_range: 100.0
    center_offset:
    - 30.0
    - 0.0
    object_types:
    - VEHICLE
    agent_filter: unitraj
    min_valid_ratio: 0.5
    min_vehicle_motion: 2.0
    map_selection: resample
    break_distance: 1.0
  _target_: unitraj_awta.data.datamodule.ForecastDataModule
  name: synthetic
  train_dir: /work/main/data/study/synthetic_s0_n4000_600_a32_m64_p6x2.5_resample/train
  val_dir: /work/main/data/study/synthetic_s0_n4000_600_a32_m64_p6x2.5_resample/val
  test_dir: null
  synthetic:
    train_scenes: 4000
    val_scenes: 600
    seed: 0
  features:
    mask_z: true
    mask_size: true
  batch_size: 32
  val_batch_size: 64
  num_workers: 0
  pin_memory: false
  persistent_workers: false
  shuffle: true
  past_len: 21
  future_len: 60
  agent_feat_dim: 39
  map_feat_dim: 29
  split_name: synthetic_s0_n4000_600_a32_m64_p6x2.5_resample
model:
  optimizer:
    _target_: torch.optim.AdamW
    _partial_: true
    lr: 0.001
    weight_decay: 0.01
  scheduler:
    _target_: unitraj_awta.optim.step_decay
    _partial_: true
    milestones:
    - 12
    - 18
    - 24
    - 27
    gamma: 0.5
    min_lr: 5.0e-05
  scheduler_interval: epoch
  gradient_clip_val: 1000.0
  _target_: unitraj_awta.models.mtr.MTR
  agent_feat_dim: 39
  map_feat_dim: 29
  past_len: 21
  future_len: 60
  intention_points: /work/main/data/study/intention_points_64_synthetic_s0_n4000_600_a32_m64_p6x2.5_resample.npz
  num_queries: 6
  d_encoder: 48
  encoder_layers: 2
  encoder_heads: 4
  encoder_knn: 8
  agent_hidden: 48
  agent_layers: 2
  agent_pre_layers: 1
  map_hidden: 64
  map_layers: 5
  map_pre_layers: 3
  d_decoder: 48
  d_map_decoder: 32
  decoder_layers: 6
  decoder_heads: 4
  num_base_polylines: 64
  num_waypoint_polylines: 32
  map_center_offset:
  - 30.0
  - 0.0
  dropout: 0.0
  nms: false
  nms_threshold: 2.5
  renormalize: true
  traj_scale: 10.0
  query_init: random
  polyline_norm: batch
  mlp_norm: batch
  detach_query_center: false
loss:
  _target_: unitraj_awta.losses.objective.MultiHypothesisLoss
  assign: ade
  use_last: true
  regression: nll
  reg_weight: 1.0
  vel_weight: 0.5
  cls_weight: 1.0
  cls_reduction: mean
  dense_weight: 1.0
  method: awta
  T0: 10.0
  rho: 0.834
  T0_auto_batches: 50
  cool_by: null
  T_end: 0.1
  schedule: exp
  schedule_unit: epoch
  T_min: 1.0e-08
  linear_end: 30
  weighting:
    _target_: unitraj_awta.losses.methods.AnnealedWTA
    T0: 10.0
    rho: 0.834
    T0_auto_batches: 50
    cool_by: null
    T_end: 0.1
    schedule: exp
    schedule_unit: epoch
    T_min: 1.0e-08
    linear_end: 30
callbacks:
  best_checkpoint:
    _target_: unitraj_awta.checkpoints.CheckedCheckpoint
    dirpath: /work/main/studies/results/wta/mtr_tiny__awta_qrandom__s2/checkpoints
    monitor: val/minFDE6
    mode: min
    save_top_k: 1
    save_last: false
    filename: best-epoch{epoch:03d}-minFDE6_{val/minFDE6:.4f}
    auto_insert_metric_name: false
  last_checkpoint:
    _target_: unitraj_awta.checkpoints.CheckedCheckpoint
    dirpath: /work/main/studies/results/wta/mtr_tiny__awta_qrandom__s2/checkpoints
    filename: last
    monitor: null
    save_top_k: 1
    enable_version_counter: false
  nonfinite_guard:
    _target_: unitraj_awta.guards.NonFiniteGuard
  metrics_file:
    _target_: unitraj_awta.module.MetricsFileWriter
    run_dir: /work/main/studies/results/wta/mtr_tiny__awta_qrandom__s2
  plots: null
trainer:
  _target_: lightning.pytorch.Trainer
  accelerator: cpu
  devices: 1
  num_nodes: 1
  strategy: auto
  precision: 32-true
  max_epochs: 30
  max_steps: -1
  deterministic: true
  benchmark: false
  gradient_clip_val: 1000.0
  gradient_clip_algorithm: norm
  check_val_every_n_epoch: 1
  log_every_n_steps: 10
  num_sanity_val_steps: 2
  limit_train_batches: null
  limit_val_batches: null
  accumulate_grad_batches: 1
  enable_progress_bar: false
  enable_model_summary: false
  use_distributed_sampler: true
logger:
  _target_: lightning.pytorch.loggers.CSVLogger
  save_dir: /work/main/studies/results/wta/mtr_tiny__awta_qrandom__s2
  name: csv
  version: ''
