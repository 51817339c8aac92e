# Uniform [0, 1] noise per pixel behind the training anchors (colour planes and depth).
_target_: tripose.augment.noises.WhiteNoise
seed: ${seed}
