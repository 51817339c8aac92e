# @package _global_
# Paper, test (b): descriptor length 3 and 32 x static and dynamic margin.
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
