# Online augmentation of the training anchors (CPU, every step).
inplane_deg: 7.5     # random in-plane roll in [-x, x] degrees (pose and puller follow); 0 = off
# Colour/brightness/blur/noise jitter of the anchors (tripose.augment.photometric.Photometric);
# null = off. data=linemod turns it on: real photos are about half as bright as the renders.
color: null
