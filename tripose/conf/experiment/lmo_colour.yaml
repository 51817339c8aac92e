# @package _global_
# Colour-only LM-O with the paper's protocol: per object, the half of the real crops nearest in
# pose to a template join S_train; the other half is the test set. Crops are cut from the GT
# boxes (bbox_visib, standing in for a detector), as a colour-only user gets them.
# Two networks (seeds 0 and 1, 80 epochs each, one after the other on the same sets) matched as
# one ensemble with k=10 refine vote: within the hour on 2 cores, and 0.10 more acc_20 on the
# real test crops than one 150-epoch network matched 1-NN (the preset until session 22). The test
# queries are also matched rolled by +-7.5 deg (half the templates' in-plane step), and only
# against templates whose silhouette box has the detection box's shape (aspect_tol: the real
# training crops' 99th percentile of |log(w/h)| against their GT-nearest template).
# `python -m tripose.train +experiment=lmo_colour data.root=../shared/data/lmo`
# Figures and the levers behind these settings: docs/real-photos.md.
defaults:
  - override /data: linemod
  - override /noise: fractal
  - override /model: wide
task_name: lmo_colour
# Two render processes: the LM-O scans (27k faces) keep one process's GL busy, and on 2 cores
# the 4,984 templates took 62 s in two against 104 s in one (small sets stay in-process).
render_workers: 2
members: 2
data:
  root: ${paths.data_dir}/lmo
  crop: box
  real_train_fraction: 0.5
  # Real crops as half the anchors (data=linemod: 0.3): classification 0.942 -> 0.973 on the real
  # test crops, acc_20 0.648 -> 0.603 (docs/real-photos.md); p_real=0.3 is the more pose-precise.
  p_real: 0.5
patch:
  channels: [rgb]
trainer:
  max_epochs: 80
retrieval:
  k: 10
  refine: true
  vote: true
  inplane_tta: [-7.5, 7.5]
  aspect_tol: 0.26
