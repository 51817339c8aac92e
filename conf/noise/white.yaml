_target_: tripose.augment.background.WhiteNoise
