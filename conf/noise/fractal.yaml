# Octaves of gradient noise behind the training anchors, in colour and depth.
_target_: tripose.augment.background.FractalNoise
base_cells: 2     # lattice cells of the first octave
octaves: 4        # each doubles the frequency
gain: 0.5         # amplitude factor per octave
min_span: 0.05    # smallest value range per plane after the random contrast stretch
bank: 2           # batches' worth of octave fields kept and reused in new flips/channel orders/stretches; 0 = all fresh
refresh: 0.25     # share of a batch's fields redrawn every step
seed: ${seed}
