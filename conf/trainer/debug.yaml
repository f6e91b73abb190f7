# A quick smoke run: one CPU epoch over a couple of batches, anomaly detection on.
defaults:
  - cpu
  - _self_
max_epochs: 1
limit_train_batches: 2
limit_val_batches: 2
num_sanity_val_steps: 0
log_every_n_steps: 1
detect_anomaly: true
