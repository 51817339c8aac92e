# @package _global_
# Colour-only LM-O from renders alone: no real crop in training (no real anchor, no clutter taken
# from the test frames); backgrounds from the real RGB-D scenes of ../shared/data/backgrounds.
# Every real crop (visib >= 0.7) is a test crop, cut from its GT box as a detector would give it.
# Cluttered scene crops (the object among the others on a textured ground, cut from its visible
# box like a real crop) are 0.4 of the anchors: at 40 epochs acc_20 0.182 on the real crops,
# against 0.142 without them (1-NN). Test queries are gated by their box shape (aspect_tol,
# chosen on the tune crops below), and the nearest 50 templates, each also rolled by +-5 and
# +-10 deg and moved by up to a pixel, are re-ranked by their colour gradients against the
# crop's (retrieval.verify; its settings chosen on rendered crops, bench/verify_settings.py). On
# the real crops of two 40-epoch runs, acc_20 0.51-0.53 with it against 0.14-0.18 with 1-NN,
# classification 0.84-0.86 against 0.64-0.67.
# `python -m tripose.train +experiment=lmo_synthetic data.root=../shared/data/lmo`
# Figures and the levers behind these settings: docs/real-photos.md.
defaults:
  - override /data: linemod
  - override /noise: real
  - override /model: wide
  - override /scenes: cluttered
task_name: lmo_synthetic
# Two render processes: the LM-O scans (27k faces) keep one process's GL busy, and on 2 cores
# the 4,984 templates took 62 s in two against 104 s in one (small sets stay in-process).
render_workers: 2
data:
  root: ${paths.data_dir}/lmo
  crop: box
  real_train_fraction: 0.0
  p_real: 0.0
  p_real_background: 0.0
patch:
  channels: [rgb]
trainer:
  # 40 epochs, the cosine schedule over them: from a fresh clone on a 2-core AVX2-only CPU (fp32,
  # 25.4 s an epoch that day), 6.4 min of preparation and 17.0 min of fit, 23.6 min in all (about
  # 31 min on a slower day of that VM, 34 s an epoch), against 58.5 min for a 75-epoch schedule
  # (best epoch 49, stopped after 64; 43 s an epoch). On the 515 real crops: acc_20 0.537 against
  # 0.500 at 75 epochs, acc_20_all 0.450 against 0.427, classification 0.839 against 0.854; with
  # seed=1, 0.872 / 0.566 / 0.493 (docs/real-photos.md). 150 epochs gave 0.878 / 0.588 / 0.517 in
  # four times the fit.
  max_epochs: 40
# Stop 15 epochs after the last gain in validation acc_20_all (the schedule still spans
# max_epochs): a guard for longer schedules (`trainer.max_epochs=75` stopped after 64, testing its
# epoch-49 checkpoint); the 40-epoch run's best was epoch 35 and it ran all 40.
early_stop_patience: 15
retrieval:
  k: 10
  # The box-shape gate's tolerance. Chosen on the tune crops (tripose/data/tune_split.py) of seeds
  # 0 and 1: mean tune acc_20_all 0.528 at 0.15 against 0.495 at 0.32 (0.450 at 0.05, 0.519 at
  # 0.1, 0.511 at 0.2, 0.507 at 0.26, 0.476 at 0.4, 0.461 without), classification 0.893 against
  # 0.883. A tight gate trusts the box's shape: with detector boxes, measure again.
  aspect_tol: 0.15
  verify: edges
  verify_k: 50
  verify_rolls: [-10, -5, 5, 10]
# The test also estimates and scores full 6D poses (BOP errors before and after refinement).
test_poses: true
