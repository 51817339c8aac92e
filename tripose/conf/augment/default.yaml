# Online augmentation of the training anchors (CPU, every step).
inplane_deg: 7.5     # random in-plane roll in [-x, x] degrees (pose and puller follow); 0 = off
# Colour/brightness/blur/noise jitter of the anchors (tripose.augment.photometric.Photometric);
# null = off. data=linemod turns it on: real photos are about half as bright as the renders.
color: null
# Occluders over rendered anchors (tripose.augment.occlusion.Occlusion): other views' silhouettes,
# scaled and moved off the centre, in their own colours or a real crop's clutter, covering
# min_fraction..max_fraction of the object (LM-O test objects are up to 30% hidden). p=0: off.
occlusion:
  _target_: tripose.augment.occlusion.Occlusion
  p: 0.0
  max_fraction: 0.3
  min_fraction: 0.05
  scale: [0.5, 1.0]
  offset: [0.5, 1.2]
  p_clutter: 0.5
  tries: 4
  seed: ${seed}
