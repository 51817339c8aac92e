size: 64             # patch side in pixels
cube: 0.4            # side of the cube around the object centre, metres
render_scale: 2      # views are rendered at size * render_scale and area-averaged down
channels: [rgb, depth]
rgb_norm: fixed      # colour normalisation: fixed (one affine map for all patches) | patch (per-patch standardisation)
box_scale: 1.2       # data.crop=box: window side over the detection box's larger side
