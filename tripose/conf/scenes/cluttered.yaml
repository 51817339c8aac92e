# Rendered scene crops (tripose/data/scene_set.py): each training object on a textured ground
# plane among the dataset's other objects and generated boxes and cylinders, under a sampled light
# with shadows, cut from its visible box like a real BOP crop. They join S_train and are drawn
# as anchors with probability p, keeping their own surroundings. Rendered once, cached.
per_object: 400          # scene crops per object (off-grid poses)
p: 0.4                   # probability that a training anchor is a scene crop (at most 1 - data.p_real)
neighbours: [2, 5]       # the dataset's other objects around the anchor
distractors: [0, 3]      # generated boxes and cylinders around it
gap: [1.0, 1.6]          # neighbour centre distance over the two footprint radii's sum
min_visib: 0.7           # layouts hiding more of the anchor are redrawn (the test crops' filter)
tries: 4                 # layouts per view before its neighbours are dropped
textures: ${paths.data_dir}/backgrounds   # ground images (*color*/*rgb* files); null: procedural only
procedural_textures: 8   # smooth colour-noise grounds added
shadows: true
lights:                  # one light per scene (tripose/render/lighting.py's ranges; the meshes keep their materials)
  p_headlight: 0.3
  headlight_tilt: 30.0
  max_tilt: 60.0
  intensity: [1.5, 4.5]
  ambient: [0.15, 0.5]
seed: ${seed}
