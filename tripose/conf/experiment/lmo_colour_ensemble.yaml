# @package _global_
# The LM-O colour preset twice, seeds 0 and 1, trained one after another on the same sets and
# tested as one ensemble (members=2: their descriptors side by side). About twice the preset's
# time (~100 min on 2 cores), for the best figures on real photos; tripose-evaluate and the
# Predictor load both networks from the run folder.
# `python -m tripose.train +experiment=lmo_colour_ensemble data.root=../shared/data/lmo`
# Figures (and the same with retrieval.k=10 retrieval.refine=true retrieval.vote=true at
# evaluation): docs/real-photos.md, "Ensembles of seeds".
defaults:
  - lmo_colour
  - _self_
task_name: lmo_colour_ensemble
members: 2
