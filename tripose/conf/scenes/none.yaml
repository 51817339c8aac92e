# No rendered scene crops (tripose/data/scene_set.py): rendered anchors are views on black whose
# background the training fill draws.
per_object: 0
