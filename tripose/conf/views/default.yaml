db_level: 2          # icosphere subdivisions of the templates (162 vertices, upper half kept)
train_level: 3       # icosphere subdivisions of the training views (642 vertices)
inplane: true        # in-plane rotations in the training views (templates: always, up to inplane_max)
inplane_max: 45.0    # degrees; 0: no in-plane angle in any set (conf/inplane/without.yaml)
inplane_step: 15.0   # degrees
distance: 0.6        # metres from the camera to the object centre
