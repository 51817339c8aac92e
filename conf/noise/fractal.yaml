# Octaves of smooth noise behind the training anchors, in colour and depth.
_target_: tripose.augment.background.FractalNoise
base_cells: 2
octaves: 4
gain: 0.5
