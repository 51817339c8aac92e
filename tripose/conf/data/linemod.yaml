# @package _global_
# A BOP dataset (LineMOD, LM-O, ...): models + real posed frames. The real GT crops are split:
# the real_train_fraction nearest in pose to a template join S_train, the rest is S_test.
# `python -m tripose.train data=linemod data.root=../shared/data/lmo patch.channels=[rgb]`
data:
  name: linemod
  protocol: paper        # the paper's split of the real crops (data=bop: BOP's, no test image trains)
  root: null             # the BOP dataset root (holds models/ and the split folder)
  crop: auto             # centre | box (window from the GT box: bbox_visib, as a detector gives) | auto (box for colour-only channels)
  split: test            # split folder with the posed frames
  scenes: null           # scene ids (null: all)
  obj_ids: null          # object ids (null: every object in the scenes' GT)
  min_visib: 0.7         # keep GT instances with visib_fract >= this
  real_train_fraction: 0.5
  # poses: the real_train_fraction of each object's crops nearest a template train (the paper's);
  # frames: the crops of half of the frames train and no test crop shares a frame with them
  # (stricter: frame-mates share clutter and light). tune/report: tripose/data/tune_split.py
  real_split: poses
  # Evaluation on detector-like boxes: each GT box side scaled by U(1-J, 1+J), its centre moved
  # by U(-J/2, J/2) of the side, seeded per instance (0: the GT boxes; in [0, 0.5)).
  box_jitter: 0.0
  p_real: 0.3            # probability that a training anchor is a real crop
  p_real_background: 0.5 # probability that a rendered anchor gets a real training crop's clutter as background
  p_real_swap: 0.0       # probability that a real anchor's photo surroundings are swapped for the fill (its rendered silhouette kept)
  names: {1: ape, 2: benchvise, 3: bowl, 4: camera, 5: can, 6: cat, 7: cup, 8: driller, 9: duck,
          10: eggbox, 11: glue, 12: holepuncher, 13: iron, 14: lamp, 15: phone}
  objects:
    _target_: tripose.data.bop.BopObjects
    root: ${data.root}
    obj_ids: ${data.obj_ids}
    scenes: ${data.scenes}
    split: ${data.split}
    min_visib: ${data.min_visib}
    names: ${data.names}
    box_jitter: ${data.box_jitter}
    box_seed: ${data.test_seed}
  batch_size: 100
  steps_per_epoch: 100
  p_same_object: 0.5
  near_k: 0
  p_near: 0.5
  val_per_object: 30     # rendered off-grid views per object (validation; the test set is real)
  test_per_object: 100   # unused: the real crops not used for training are the test set
  test_seed: 1000
  distance_jitter: 0.1
views:
  distance: 1.0          # LineMOD objects are ~0.7-1.3 m from the camera
patch:
  cube: 0.25             # a 40 cm cube frames 10 cm objects in clutter (DESIGN.md); driller is 26 cm
augment:
  color:
    _target_: tripose.augment.photometric.Photometric
    gain: [0.4, 1.2]
    channel_gain: 0.15
    contrast: 0.3
    saturation: 0.3
    p_blur: 0.3
    blur_sigma: [0.3, 1.2]
    noise: 0.03
    object_gain: null    # (lo, hi): the rendered object alone scaled before the fill (its scan texture vs the photo's exposure)
    seed: ${seed}
  occlusion:
    p: 0.5               # occluders over half the rendered anchors: LM-O acc_20 0.367 -> 0.478 (docs/real-photos.md)
trainer:
  max_epochs: 150        # ~45 min on 2 CPU cores after ~9 min of rendering
