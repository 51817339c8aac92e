# @package _global_
# The LM-O colour preset at full length: two networks (seeds 0 and 1) of 150 epochs each, matched
# 1-NN in training (validation picks each one's best epoch as it did when measured). About 100 min
# on 2 cores; the best figures on the real test crops so far come from evaluating it with
# `tripose-evaluate run_dir=<run> retrieval.k=10 retrieval.refine=true retrieval.vote=true`.
# `python -m tripose.train +experiment=lmo_colour_long data.root=../shared/data/lmo`
# Figures: docs/real-photos.md, "Ensembles of seeds".
defaults:
  - lmo_colour
  - _self_
task_name: lmo_colour_long
trainer:
  max_epochs: 150
retrieval:
  k: 1
  refine: false
  vote: false
