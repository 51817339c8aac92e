# Online augmentation of the training anchors (CPU, every step).
inplane_deg: 7.5     # random in-plane roll in [-x, x] degrees (pose and puller follow); 0 = off
