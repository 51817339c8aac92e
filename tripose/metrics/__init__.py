"""Recognition and pose metrics."""
