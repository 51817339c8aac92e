# @package _global_
# Paper, test (a): with and without in-plane rotations (static margin, fractal noise, 32-D).
# The two arms (conf/inplane/): `with`, the defaults; `without`, no in-plane angle in the templates, the
# training views, the pushers or the rendered test views, and no anchor roll.
# `python -m tripose.train +experiment=test_a -m`.
defaults:
  - override /noise: fractal
  - override /loss: static
task_name: test_a
model:
  descriptor_dim: 32
trainer:
  max_epochs: 15
hydra:
  sweeper:
    params:
      +inplane: with,without
  sweep:
    subdir: ${hydra.job.override_dirname}
  job:
    config:
      override_dirname:
        exclude_keys: [experiment, data.root, paths.cache_dir, hydra.sweep.dir, trainer.max_epochs, data.steps_per_epoch]
