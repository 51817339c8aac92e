# @package _global_
# The LM-O colour preset at full length: two networks (seeds 0 and 1) of 150 epochs each, matched
# 1-NN in training (validation picks each one's best epoch as it did when measured), real crops as
# 0.3 of the anchors. About 100 min on 2 cores; its test (1-NN, the +-7.5 deg in-plane variants and
# the box-shape gate): 0.946 / 0.624 / 0.591; evaluated with `retrieval.k=10 retrieval.refine=true
# retrieval.vote=true` as well: 0.958 / 0.665 / 0.637 on the real test crops.
# `python -m tripose.train +experiment=lmo_colour_long data.root=../shared/data/lmo`
# Figures: docs/real-photos.md, "Ensembles of seeds".
defaults:
  - lmo_colour
  - _self_
task_name: lmo_colour_long
# Spelled out, since lmo_colour trains one network matched by the verification: two members,
# 150 epochs, 1-NN with the in-plane variants and the box-shape gate, no verification.
members: 2
data:
  p_real: 0.3        # as measured; lmo_colour's 0.5 classifies more crops right, puts fewer within 20 deg
trainer:
  max_epochs: 150
retrieval:
  k: 1
  refine: false
  vote: false
  inplane_tta: [-7.5, 7.5]
  verify: null
