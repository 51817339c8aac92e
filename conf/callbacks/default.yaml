model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "epoch_{epoch:03d}"
  auto_insert_metric_name: false
  monitor: val/acc_20_all     # correct object AND rotation within 20 degrees
  mode: max
  save_last: true
  save_top_k: 1
figures:
  _target_: tripose.lit.callbacks.RetrievalFigures
  every_n_epochs: 5     # angular-error histogram (and 3-D descriptor scatter) in TensorBoard
  max_points: 2000
