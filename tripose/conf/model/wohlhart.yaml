_target_: tripose.models.descriptor.DescriptorNet
in_channels: ${tripose.in_channels:${patch.channels}}
descriptor_dim: 32
patch_size: ${patch.size}
