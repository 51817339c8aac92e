# @package _global_
# Paper, test (e): many objects, static vs dynamic margin. 50 toy objects by default (about
# 150k rendered views, ~10 min on 2 cores, cached); for BigBIRD: data=bigbird data.root=....
# `python -m tripose.train +experiment=test_e -m`.
defaults:
  - override /noise: fractal
task_name: test_e
data:
  num_objects: 50
trainer:
  max_epochs: 15
hydra:
  sweeper:
    params:
      loss: static,dynamic
  sweep:
    subdir: ${hydra.job.override_dirname}
  job:
    config:
      override_dirname:
        exclude_keys: [experiment, data.root, paths.cache_dir, hydra.sweep.dir, trainer.max_epochs, data.steps_per_epoch, data.num_objects]
