"""The README's picture: three toy objects in one image, posed from the demo's model file.

``python scripts/toy_poses_figure.py <demo.tripose> docs/figures/toy_poses.png`` after
``make demo`` and ``tripose-export run_dir=outputs/demo out=<demo.tripose>``; prints each
object's rotation and translation error.
"""
import sys
import numpy as np
from tripose import Predictor
from tripose.analysis.overlay import draw_predictions, save_image
from tripose.data.toy import ToyObjects
from tripose.geometry.camera import LINEMOD_K, look_at_rotation
from tripose.geometry.quaternion import matrix_to_quaternion, quaternion_angle_np
from tripose.render.renderer import Renderer

p = Predictor.load(sys.argv[1])
meshes = ToyObjects(len(p.names), seed=0).meshes()
def view(v, roll):
    v = np.asarray(v, float); return look_at_rotation(v / np.linalg.norm(v), roll)
poses = [(0, view([0.3, -0.5, 0.8], 0.3), np.array([-0.14, -0.07, 0.6])),
         (2, view([-0.2, -0.6, 0.75], -0.2), np.array([0.14, -0.07, 0.61])),
         (4, view([0.1, -0.4, 0.9], 0.5), np.array([0.0, 0.1, 0.62]))]
# a soft gradient background, so that the outlines read
yy, xx = np.mgrid[0:480, 0:640]
scene = np.stack([60 + 40 * xx / 640, 70 + 30 * yy / 480, 90 + 20 * (xx + yy) / 1120], -1).astype(np.uint8)
depth = np.zeros((480, 640), np.float32)
boxes = []
with Renderer(640, 480) as r:
    for o, R, t in poses:
        r.set_mesh(meshes[o])
        v = r.render(LINEMOD_K, R, t)
        m = v.mask & ((depth == 0) | (v.depth < depth))
        scene[m], depth[m] = v.rgb[m], v.depth[m]
        ys, xs = np.nonzero(v.mask)
        boxes.append([int(xs.min()), int(ys.min()), int(np.ptp(xs) + 1), int(np.ptp(ys) + 1)])
preds = p.predict(scene, LINEMOD_K, bbox=boxes, depth=depth)
for (o, R, t), pr in zip(poses, preds):
    err = np.degrees(quaternion_angle_np(np.array(pr.quaternion), matrix_to_quaternion(R)))
    print(f"{pr.name} (true {p.names[o]}): rotation error {err:.1f} deg, translation error {1000 * np.linalg.norm(np.array(pr.t) - t):.0f} mm, refined {pr.refined}")
save_image(draw_predictions(scene, LINEMOD_K, p.meshes, [x.to_dict() for x in preds]), sys.argv[2])
