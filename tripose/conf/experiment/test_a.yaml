# @package _global_
# Paper, test (a): in-plane rotations in the training views on / off; static margin, fractal
# noise, 32-D descriptors. `python -m tripose.train +experiment=test_a -m`.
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
      views.inplane: true,false
  sweep:
    subdir: ${hydra.job.override_dirname}
  job:
    config:
      override_dirname:
        exclude_keys: [experiment, data.root, paths.cache_dir, hydra.sweep.dir, trainer.max_epochs, data.steps_per_epoch]
