# @package _global_
# Colour-only LM-O from renders alone: no real crop in training (no real anchor, no clutter taken
# from the test frames); backgrounds from the real RGB-D scenes of ../shared/data/backgrounds.
# Every real crop (visib >= 0.7) is a test crop, cut from its GT box as a detector would give it.
# `python -m tripose.train +experiment=lmo_synthetic data.root=../shared/data/lmo`
# Figures and the levers behind these settings: docs/real-photos.md.
defaults:
  - override /data: linemod
  - override /noise: real
  - override /model: wide
task_name: lmo_synthetic
data:
  root: ${paths.data_dir}/lmo
  crop: box
  real_train_fraction: 0.0
  p_real: 0.0
  p_real_background: 0.0
patch:
  channels: [rgb]
trainer:
  max_epochs: 150
