# @package _global_
# `make demo`: 6 toy objects, RGB-D, 32-D descriptor, dynamic margin, into outputs/demo/.
# The toy objects are 10-25 cm, so a 30 cm cube frames them better than the paper's 40 cm one
# (test acc_20 0.871 at 40 cm, see docs/design-decisions.md).
task_name: demo
hydra:
  run:
    dir: ${paths.root_dir}/outputs/demo
patch:
  cube: 0.3
trainer:
  max_epochs: 25
