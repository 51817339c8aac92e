# @package _global_
# Colour-only LM-O with the paper's protocol: per object, the half of the real crops nearest in
# pose to a template join S_train; the other half is the test set. Crops are cut from the GT
# boxes (bbox_visib, standing in for a detector), as a colour-only user gets them.
# One network of 40 epochs (cosine over them), its nearest 30 templates re-ranked by their colour
# gradients against the crop's (retrieval.verify=edges, LINE-2D's similarity, each template also
# rolled by +-5 and +-10 deg), only among templates whose silhouette box has the detection box's
# shape (aspect_tol: the real training crops' 99th percentile of |log(w/h)| against their
# GT-nearest template). Why one network and the verification rather than two 80-epoch networks
# matched as one ensemble with `k=10 refine vote` and in-plane variants: from a fresh clone it
# takes 21.8 min on a 2-core AVX2-only CPU, the pair 40.3 min on a 2-core AMX Xeon; on the real
# test crops both classify 0.973, and acc_20 is 0.659 against 0.603, acc_20_all 0.641 against
# 0.587, but acc_40 0.798 against 0.837 and the mean error 39.8 against 31.4 deg: the edges pick
# the near pose more often, and the pair's far misses were fewer. The pair is one command:
# `members=2 trainer.max_epochs=80 retrieval.verify=null retrieval.refine=true retrieval.vote=true
# 'retrieval.inplane_tta=[-7.5,7.5]'`.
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
data:
  root: ${paths.data_dir}/lmo
  crop: box
  real_train_fraction: 0.5
  # Real crops as half the anchors (data=linemod: 0.3): on two 80-epoch networks, classification
  # 0.973 against 0.942 with 0.3 on the real test crops, acc_20 0.603 against 0.648
  # (docs/real-photos.md). Checked on the tune crops (one run each, seed 0): acc_20_all 0.657
  # against 0.642 with 0.3, classification 0.948 against 0.963.
  p_real: 0.5
patch:
  channels: [rgb]
trainer:
  max_epochs: 40
retrieval:
  k: 10
  aspect_tol: 0.26
  verify: edges
  # Candidates the verification re-ranks. Chosen on the tune crops (tripose/data/tune_split.py) of
  # seeds 0 and 1: mean tune acc_20_all 0.642 at 30 against 0.623 at 50 (0.601 at 10, 0.634 at
  # 20, 0.619 at 100), classification 0.948 against 0.955 (docs/real-photos.md, "Tune and report").
  verify_k: 30
  verify_rolls: [-10, -5, 5, 10]
# The test also estimates and scores full 6D poses (BOP errors before and after refinement).
test_poses: true
