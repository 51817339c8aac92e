# Random ellipses and polygons of uniform colour, at depths near the object's.
_target_: tripose.augment.shapes.Shapes
count: 12           # shapes behind the object per sample
min_size: 0.05      # shape radius, fraction of the patch side
max_size: 0.35
depth_spread: 0.4   # depths: object mean depth + U(-spread/2, spread), normalised
p_foreground: 0.0   # probability of also painting shapes over the object (occluding clutter)
foreground: 1       # how many
seed: ${seed}
