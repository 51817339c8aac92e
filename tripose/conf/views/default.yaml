db_level: 2          # icosphere subdivisions of the templates (162 vertices, upper half kept)
train_level: 3       # icosphere subdivisions of the training views (642 vertices)
inplane: true        # in-plane rotations in the training views (templates: always, up to inplane_max)
inplane_max: 45.0    # degrees; 0: no in-plane angle in any set (conf/inplane/without.yaml)
inplane_step: 15.0   # degrees
distance: 0.6        # metres from the camera to the object centre
# Which part of each object's view sphere the templates and the training views cover:
#   upper: the side the model frame's up axis (data.up_axis, +z unless the data group says
#          otherwise) points to, equator included: the paper's, for objects that stand on a table;
#   full:  every side (twice the templates and training views): an object seen from any side, or
#          a model file whose frame says nothing of which side is up.
# Default: the data group's `hemisphere` (data=meshes: full; the datasets: upper).
hemisphere: ${oc.select:data.hemisphere,upper}
