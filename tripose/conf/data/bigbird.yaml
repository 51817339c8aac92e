# @package _global_
# BigBIRD turntable captures (data.root = folder of object folders). Every crop is real, with
# BigBIRD's object mask: training pastes the noise around the real object. The crops nearest in
# pose to a template (real_train_fraction) join S_train, the rest is S_test.
# `python -m tripose.train data=bigbird data.root=/data/bigbird`
data:
  name: bigbird
  root: null
  crop: auto             # centre | box (from the box of the object mask) | auto (box for colour-only channels)
  objects_list: null     # object folder names (null: every folder with calibration.h5)
  cameras: [1, 2, 3, 4, 5]
  angle_step: 9          # turntable degrees between used captures (multiple of 3)
  real_train_fraction: 0.5
  p_real: 0.5
  objects:
    _target_: tripose.data.bigbird.BigBirdObjects
    root: ${data.root}
    objects: ${data.objects_list}
    cameras: ${data.cameras}
    angle_step: ${data.angle_step}
  batch_size: 100
  steps_per_epoch: 100
  p_same_object: 0.5
  near_k: 0
  p_near: 0.5
  val_per_object: 30
  test_per_object: 100   # unused: the real crops not used for training are the test set
  test_seed: 1000
  distance_jitter: 0.1
views:
  distance: 0.7
augment:
  color:
    _target_: tripose.augment.photometric.Photometric
    gain: [0.6, 1.2]
    channel_gain: 0.1
    contrast: 0.2
    saturation: 0.2
    p_blur: 0.3
    blur_sigma: [0.3, 1.2]
    noise: 0.02
    seed: ${seed}
