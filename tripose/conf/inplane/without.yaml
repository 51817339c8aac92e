# @package _global_
# In-plane rotations off, everywhere, as the paper's test (a) "without in-plane rotations": no
# in-plane angle in the templates, the training views, the pushers (drawn from the templates) or
# the rendered val/test views (views.inplane_max: 0 leaves the angle 0 alone), and no random roll
# of the training anchors (augment.inplane_deg: 0).
views:
  inplane_max: 0.0
augment:
  inplane_deg: 0.0
