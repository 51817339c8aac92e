"""Online augmentations: background fills and (later) in-plane rotation."""
