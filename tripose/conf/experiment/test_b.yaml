# @package _global_
# Paper, test (b): descriptor length x margin, 4 arms: model.descriptor_dim 3 or 32 (the network's
# last layer) x loss static (a constant margin for every pusher) or dynamic (for a same-object
# pusher the margin is the angle between the two poses; another object's, a constant > pi).
# `python -m tripose.train +experiment=test_b -m` (toy objects; add data=linemod data.root=... for LineMOD),
# then `python -m tripose.report outputs/test_b/multiruns/<time>`.
defaults:
  - override /noise: fractal
task_name: test_b
trainer:
  max_epochs: 15
hydra:
  sweeper:
    params:
      model.descriptor_dim: 3,32
      loss: static,dynamic
  sweep:
    subdir: ${hydra.job.override_dirname}
  job:
    config:
      override_dirname:
        exclude_keys: [experiment, data.root, paths.cache_dir, hydra.sweep.dir, trainer.max_epochs, data.steps_per_epoch]
