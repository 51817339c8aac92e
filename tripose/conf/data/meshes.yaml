# Your own objects: every PLY/OBJ/glTF/STL file in data.root is one object (named after the file).
# `python -m tripose.train data=meshes data.root=/path/to/models data.units=0.001`
name: meshes
root: null
# Patch windows: centre (the cube around the 3D centre) | box (the 2D box: what a colour-only
# user has) | auto (box when patch.channels need no depth, else centre).
crop: auto
units: 1.0               # metres per model unit (0.001 for millimetres)
# A model more than 3 m or less than 1 cm across with these units stops the run (the usual cause:
# a millimetre file with data.units=1, which trains a useless model); false: train anyway.
units_check: true
# The model frame's axis that points up (z, -z, y, -y, x, -x): the side the upper view range
# sees the object from, and the image's up in its views. glTF files are y-up by their standard.
up_axis: z
# views.hemisphere's default here: a model file's frame says nothing of how the object is seen,
# so every side is covered. upper (with up_axis) halves the views for an object seen from above.
hemisphere: full
objects:
  _target_: tripose.data.meshes.MeshObjects
  root: ${data.root}
  units: ${data.units}
  units_check: ${data.units_check}
batch_size: 100
steps_per_epoch: 100
p_same_object: 0.5
near_k: 0
p_near: 0.5
val_per_object: 30
test_per_object: 100
test_seed: 1000
distance_jitter: 0.1
