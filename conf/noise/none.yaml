_target_: tripose.augment.background.NoBackground
