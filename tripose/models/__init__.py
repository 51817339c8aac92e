"""Networks mapping patches to descriptors."""
