"""Pure geometry: quaternions, viewpoint sampling, cameras (OpenCV convention)."""
