# @package _global_
# Paper, test (e): many objects, static vs dynamic margin (the two arms), without in-plane
# rotations as the paper ran it (conf/inplane/without.yaml: none in templates, training views,
# pushers, test views; no anchor roll). 50 toy objects by default (21,300 rendered views,
# cached); on BigBIRD: `python -m tripose.train +experiment=test_e data=bigbird data.root=<BigBIRD> -m`.
defaults:
  - /inplane: without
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
