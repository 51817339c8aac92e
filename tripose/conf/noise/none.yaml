# The renders' black background (colour 0, depth far): the paper's no-noise ablation.
_target_: tripose.augment.packed.NoBackground
seed: ${seed}
