# @package _global_
# Paper, test (d): the network's input planes, 3 arms, no colour in any: [depth] (depth normalised
# in the cube, 1 plane), [normals] (surface normals from depth, 3 planes), [depth,normals] (4).
# `python -m tripose.train +experiment=test_d -m`.
defaults:
  - override /noise: fractal
task_name: test_d
trainer:
  max_epochs: 15
hydra:
  sweeper:
    params:
      patch.channels: "[depth],[normals],[depth,normals]"
  sweep:
    subdir: ${hydra.job.override_dirname}
  job:
    config:
      override_dirname:
        exclude_keys: [experiment, data.root, paths.cache_dir, hydra.sweep.dir, trainer.max_epochs, data.steps_per_epoch]
