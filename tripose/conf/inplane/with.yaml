# @package _global_
# In-plane rotations on (the default): -45..45 deg in 15-deg steps in the templates, the training
# views (and so the pushers, drawn from the templates) and the rendered val/test views, plus a
# random +-7.5 deg roll of each training anchor. Nothing to change from the defaults.
