# Embedded toy objects, generated from primitives (nothing shipped as files).
name: toy
root: null
# Patch windows: centre (the cube around the 3D centre) | box (the 2D box: what a colour-only
# user has) | auto (box when patch.channels need no depth, else centre).
crop: auto
num_objects: 6
object_seed: 0
objects:
  _target_: tripose.data.toy.ToyObjects
  num_objects: ${data.num_objects}
  seed: ${data.object_seed}
batch_size: 100          # triplets per step
steps_per_epoch: 100     # online batches per epoch
p_same_object: 0.5       # probability that a pusher shows the anchor's object
near_k: 0                # same-object pushers: pool of the near_k templates nearest the anchor (0: uniform)
p_near: 0.5              # fraction of same-object pushers drawn from that pool
val_per_object: 30       # random off-grid views per object, validation
test_per_object: 100     # random off-grid views per object, test
test_seed: 1000          # val uses test_seed + 500
distance_jitter: 0.1     # +- fraction of views.distance for val/test views
