_target_: lightning.pytorch.loggers.TensorBoardLogger
save_dir: ${paths.output_dir}/tensorboard
name: ""
version: ""
default_hp_metric: false
