"""Headless rendering of cluttered scenes: an anchor object among others on a textured ground.

Shares the process's one GL context with :class:`tripose.render.renderer.Renderer` (importing
that module chooses the OpenGL platform). Every mesh is uploaded once; a view only moves nodes.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh
from PIL import Image

from tripose.data.scene_layout import Layout
from tripose.data.view import View
from tripose.render.renderer import ResidentScene, _offscreen, aim_camera, light_pose, pyrender
from tripose.render.settings import AMBIENT

#: Side of the square ground plane in metres: the upper-hemisphere views see its edge only near
#: the horizon, where the fill takes over.
GROUND_SIDE = 3.0
#: Ground texture repeats over the plane: one image spans about 0.75 m, a table's width.
GROUND_REPEAT = 4.0


def ground_plane(texture: np.ndarray) -> trimesh.Trimesh:
    """A GROUND_SIDE square in the z = 0 plane, normal +z, with ``texture`` (H, W, 3) uint8 tiled."""
    h = GROUND_SIDE / 2
    v = np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])
    uv = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]) * GROUND_REPEAT
    m = trimesh.Trimesh(v, np.array([[0, 1, 2], [0, 2, 3]]), process=False)
    m.visual = trimesh.visual.TextureVisuals(uv=uv, image=Image.fromarray(np.ascontiguousarray(texture)))
    return m


class SceneRenderer:
    """Renders layouts (:class:`tripose.data.scene_layout.Layout`) of a bank of meshes.

    Args:
        side: square image side in pixels.
        meshes: the bank, object frame, metres (the dataset's objects, then the distractors).
        textures: ground textures, each (H, W, 3) uint8.
        shadows: cast directional shadows.
    """

    def __init__(self, side: int, meshes: Sequence[trimesh.Trimesh], textures: Sequence[np.ndarray], shadows: bool = True) -> None:
        self.side = int(side)
        self._r = _offscreen(self.side, self.side)
        self._scene = ResidentScene(bg_color=[0, 0, 0, 0], ambient_light=[AMBIENT] * 3)
        self._meshes = [pyrender.Mesh.from_trimesh(m, smooth=False) for m in meshes]
        self._grounds = [pyrender.Mesh.from_trimesh(ground_plane(t), smooth=False) for t in textures]
        self._scene.resident = frozenset(self._meshes + self._grounds)
        self.vertices = [np.asarray(m.vertices, np.float64) for m in meshes]
        self._cam = pyrender.IntrinsicsCamera(fx=1.0, fy=1.0, cx=0.0, cy=0.0, znear=0.01, zfar=20.0)
        self._cam_node = self._scene.add(self._cam)
        self._light = pyrender.DirectionalLight(color=np.ones(3), intensity=3.0)
        self._light_node = self._scene.add(self._light)
        self._nodes: list = []
        self._anchor_node = None
        self._flags = pyrender.RenderFlags.RGBA | (pyrender.RenderFlags.SHADOWS_DIRECTIONAL if shadows else 0)

    def set_layout(self, anchor: int, layout: Layout) -> None:
        """Puts mesh ``anchor`` at the origin with the layout's neighbours, ground and light."""
        for n in self._nodes:
            self._scene.remove_node(n)
        self._anchor_node = self._scene.add(self._meshes[anchor])
        self._nodes = [self._anchor_node, self._scene.add(self._grounds[layout.ground], pose=layout.ground_pose)]
        self._nodes += [self._scene.add(self._meshes[i], pose=T) for i, T in zip(layout.items, layout.poses)]
        self._light_row = np.asarray(layout.light, np.float64)

    def _aim(self, K: np.ndarray, R: np.ndarray, t: np.ndarray, R_light: np.ndarray) -> None:
        self._scene.set_pose(self._cam_node, aim_camera(self._cam, K, R, t))
        # The light row's direction is in the frame of the camera at rotation R_light (the view's
        # own camera, before a box crop turns it): towards the lamp, in the anchor's frame.
        self._scene.set_pose(self._light_node, light_pose(R_light.T @ self._light_row[:3]))
        self._light.intensity = float(self._light_row[3])
        self._scene.ambient_light = np.full(3, float(self._light_row[4]))
        self._r.viewport_width = self._r.viewport_height = self.side

    def anchor_pixels(self, K: np.ndarray, R: np.ndarray, t: np.ndarray, alone: bool = False) -> np.ndarray:
        """(side, side) bool: the anchor's pixels, camera at object-to-camera pose (R, t): those
        the layout leaves visible, or (``alone``) its full silhouette, which no layout changes."""
        self._aim(K, R, t, R)
        return self._anchor_pixels(alone)

    def _anchor_pixels(self, alone: bool) -> np.ndarray:
        """The anchor's pixels at the current camera, with the other nodes in front of it drawn
        (``alone`` False) or skipped (pyrender's segmentation pass draws only the nodes it maps)."""
        seg = {} if alone else {n: (0, 0, 255) for n in self._nodes}
        seg[self._anchor_node] = (255, 255, 255)
        return self._r.render(self._scene, flags=pyrender.RenderFlags.SEG, seg_node_map=seg)[0][..., 0] > 127

    def render(self, K: np.ndarray, R: np.ndarray, t: np.ndarray, R_light: np.ndarray) -> tuple[View, np.ndarray]:
        """The scene at object-to-camera pose (R, t) of the anchor, lit from the layout's light
        given in the frame of a camera at rotation ``R_light``.

        Returns:
            (a :class:`View` whose ``mask`` is every pixel something covers, the anchor's visible
            pixels (side, side) bool).
        """
        self._aim(K, R, t, R_light)
        rgb, depth = self._r.render(self._scene, flags=self._flags)
        vis = self._anchor_pixels(alone=False)
        depth = np.asarray(depth, np.float32)
        mask = depth > 0
        rgb = np.ascontiguousarray(rgb[..., :3])
        rgb[~mask] = 0
        view = View(rgb=rgb, depth=depth, mask=mask, K=np.asarray(K, np.float64), R=np.asarray(R, np.float64),
                    t=np.asarray(t, np.float64))
        return view, vis
