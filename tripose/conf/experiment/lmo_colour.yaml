# @package _global_
# Colour-only LM-O with the paper's protocol: per object, the half of the real crops nearest in
# pose to a template join S_train; the other half is the test set. Crops are cut from the GT
# boxes (bbox_visib, standing in for a detector), as a colour-only user gets them.
# `python -m tripose.train +experiment=lmo_colour data.root=../shared/data/lmo`
# Figures and the levers behind these settings: docs/real-photos.md.
defaults:
  - override /data: linemod
  - override /noise: fractal
  - override /model: wide
task_name: lmo_colour
data:
  root: ${paths.data_dir}/lmo
  crop: box
  real_train_fraction: 0.5
patch:
  channels: [rgb]
trainer:
  max_epochs: 150
