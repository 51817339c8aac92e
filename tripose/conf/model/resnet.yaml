# A small residual CNN with BatchNorm (tripose.models.resnet.ResNet): the wide network's stem and
# resolutions with a residual block per stage (seven convolutions), about its compute.
_target_: tripose.models.resnet.ResNet
in_channels: ${tripose.in_channels:${patch.channels}}
descriptor_dim: 32
patch_size: ${patch.size}
widths: [32, 64, 128]
pool: flatten          # flatten (the last maps in place, as the paper's network) | global (their average)
