model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "epoch_{epoch:03d}"
  auto_insert_metric_name: false
  monitor: val/acc_20_all     # correct object AND rotation within 20 degrees
  mode: max
  save_last: false   # Lightning 2.6 refreshes its last.ckpt only when the monitored metric improves
  save_top_k: 1
# checkpoints/last.ckpt after every epoch, whatever the metric did: what resume= continues from.
last_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: last
  monitor: null
  save_top_k: 1
  every_n_epochs: 1
  enable_version_counter: false
figures:
  _target_: tripose.lit.callbacks.RetrievalFigures
  every_n_epochs: 5     # angular-error histogram (and 3-D descriptor scatter) in TensorBoard
  max_points: 2000
