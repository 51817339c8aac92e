# A wider CNN with BatchNorm (tripose.models.convnet.ConvNet): about the paper network's compute,
# for real photos in clutter. The paper's network (model=wohlhart) stays the default.
_target_: tripose.models.convnet.ConvNet
in_channels: ${tripose.in_channels:${patch.channels}}
descriptor_dim: 32
patch_size: ${patch.size}
widths: [32, 64, 128]
