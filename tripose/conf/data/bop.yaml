# @package _global_
# Any BOP dataset (LM, LM-O, T-LESS, YCB-V, IC-BIN, ...) under BOP's protocol: training sees
# rendered views (and, with data.train_split, the real frames of that split: train, train_pbr);
# the test set is the instances of data.targets (BOP's test_targets_bop19.json) in data.split.
# No test image enters training (data.protocol=paper with data.real_train_fraction=0.5 restores
# the paper's split). Objects are named by id (obj_01, ...) unless data.names says otherwise.
# `tripose-train data=bop data.root=/data/bop/tless patch.channels=[rgb]`
data:
  name: bop
  protocol: bop           # bop: no test image trains | paper: real_train_fraction of them do
  root: null             # the BOP dataset root (holds models/ and the split folder)
  crop: auto             # centre | box (window from the GT box: bbox_visib, as a detector gives) | auto (box for colour-only channels)
  split: test            # split folder with the posed frames (the test set)
  targets: test_targets_bop19.json  # the test instances (relative to data.root); null: every GT instance with visib >= min_visib
  train_split: null      # real training frames from this split (train, train_pbr); null: renders only
  scenes: null           # scene ids (null: all)
  obj_ids: null          # object ids (null: every object in the scenes' GT)
  min_visib: 0.7         # keep GT instances with visib_fract >= this (when data.targets is null)
  train_min_visib: 0.7   # the same for the training crops of data.train_split
  real_train_fraction: 0.0  # BOP's protocol; the paper's split: data.protocol=paper data.real_train_fraction=0.5
  real_split: poses       # with data.protocol=paper: poses (the paper's) | frames (training crops' frames hold no test crop)
  # Evaluation on detector-like boxes: each GT box side scaled by U(1-J, 1+J), its centre moved
  # by U(-J/2, J/2) of the side, seeded per instance (0: the GT boxes; in [0, 0.5)).
  box_jitter: 0.0
  p_real: 0.3            # probability that a training anchor is a real crop (of data.train_split)
  p_real_background: 0.5 # probability that a rendered anchor gets a real training crop's clutter as background
  p_real_swap: 0.0       # probability that a real anchor's photo surroundings are swapped for the fill (its rendered silhouette kept)
  names: {}              # {obj_id: name}; unnamed objects are obj_<id>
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
    targets: ${data.targets}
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
