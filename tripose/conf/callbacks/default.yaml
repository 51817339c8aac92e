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
  pairs: 16             # test queries above their matched templates (an image in TensorBoard)
triplets:
  _target_: tripose.lit.callbacks.TrainingTriplets
  every_n_epochs: 10    # a grid of the epoch's first training triplets, as the network got them
  count: 8
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: epoch
