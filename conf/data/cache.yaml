# An agent-centric cache built with python -m data_prep, in ${paths.data_dir}/<name>/{train,val}: the base of
# conf/data/{av2,womd,scenarionet,synthetic}.yaml; `data=cache data.name=nuscenes` reads any other one.
defaults:
  - sample: wayformer       # conf/data/sample/: sizes and map rule (data/sample=mtr on the command line)
  - _self_
_target_: unitraj_awta.data.datamodule.ForecastDataModule
name: cache
train_dir: ${paths.data_dir}/${data.name}/train   # python -m data_prep <source> --input ... --output <this>
val_dir: ${paths.data_dir}/${data.name}/val
test_dir: null
synthetic: null
sample:
  current_frame: 20         # UniTraj's window (paper numbers); null = the dataset's official frame
features:
  mask_z: true
  mask_size: true
batch_size: 32
val_batch_size: 64
num_workers: 0
pin_memory: false
persistent_workers: false
shuffle: true
# read by the model configs; derived from `sample` (resolvers: unitraj_awta/config_resolvers.py)
past_len: ${data.sample.past_len}
future_len: ${data.sample.future_len}
agent_feat_dim: ${agent_feat_dim:${data.sample.past_len}}   # 18 + past_len
map_feat_dim: ${map_feat_dim:}                                # 9 + the 20 polyline types
