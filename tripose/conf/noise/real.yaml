# Random metric crops of real RGB-D scenes behind the training anchors (../shared/data/backgrounds).
_target_: tripose.augment.real.RealBackgrounds.from_folder
root: ${paths.data_dir}/backgrounds
# metres per stored depth unit, or an encoding name, per folder or file (relative to root)
depth:
  kinect_room: 0.001
  open3d/TUM_depth.png: 0.0002
  open3d/NYU_depth.pgm: nyu_disparity
  open3d/SUN_depth.png: sun_bitshift
default_scale: 0.001   # for depth files no entry covers (null: error)
fx: 525.0              # focal length of the background images, pixels
cube: ${patch.cube}
max_gap: 0.2           # the object's cube sits up to this far in front of the surface, metres
seed: ${seed}
