# @package _global_
# `make demo`: 6 toy objects, RGB-D, 32-D descriptor, dynamic margin, into outputs/demo/.
task_name: demo
hydra:
  run:
    dir: ${paths.root_dir}/outputs/demo
trainer:
  max_epochs: 15
