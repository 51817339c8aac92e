# @package _global_
# Paper, test (c): synthetic-only training, one arm per background filled behind the training
# anchors: white (uniform per-pixel noise in colour and depth), shapes (random ellipses and
# polygons at depths near the object's), fractal (multi-octave gradient noise), real (metric crops
# of real RGB-D scenes). On a BOP root no real crop joins the training batches (data.p_real=0)
# and every real crop is a test crop.
# `python -m tripose.train +experiment=test_c -m` (noise=real reads noise.root, ../shared/data/backgrounds).
task_name: test_c
data:
  p_real: 0.0
  p_real_background: 0.0
  real_train_fraction: 0.0
trainer:
  max_epochs: 15
hydra:
  sweeper:
    params:
      noise: white,shapes,fractal,real
  sweep:
    subdir: ${hydra.job.override_dirname}
  job:
    config:
      override_dirname:
        exclude_keys: [experiment, data.root, paths.cache_dir, hydra.sweep.dir, trainer.max_epochs, data.steps_per_epoch]
