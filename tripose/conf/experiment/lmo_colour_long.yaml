# @package _global_
# The LM-O colour preset at full length: two networks (seeds 0 and 1) of 150 epochs each, matched
# 1-NN in training (validation picks each one's best epoch as it did when measured), real crops as
# 0.3 of the anchors. About 100 min on 2 cores; its test (1-NN, lmo_colour's in-plane variants and
# box-shape gate): 0.946 / 0.624 / 0.591; evaluated with `retrieval.k=10 retrieval.refine=true
# retrieval.vote=true`: 0.958 / 0.665 / 0.637 on the real test crops.
# `python -m tripose.train +experiment=lmo_colour_long data.root=../shared/data/lmo`
# Figures: docs/real-photos.md, "Ensembles of seeds".
defaults:
  - lmo_colour
  - _self_
task_name: lmo_colour_long
# Spelled out: lmo_colour itself trains one network matched by the verification since session 30.
members: 2
data:
  p_real: 0.3        # as measured (lmo_colour moved to 0.5 in session 23)
trainer:
  max_epochs: 150
retrieval:
  k: 1
  refine: false
  vote: false
  inplane_tta: [-7.5, 7.5]
  verify: null
