"""Headless pyrender renderer returning OpenCV-convention views.

The OpenGL platform must be chosen before anything imports OpenGL, so this module sets
``PYOPENGL_PLATFORM`` (EGL, or OSMesa when EGL is unavailable) at import time, unless the
user already set it.
"""
from __future__ import annotations

import atexit
import ctypes.util
import os
from collections.abc import Iterable

import numpy as np
import trimesh
from tqdm.auto import tqdm


def _choose_platform() -> str:
    if os.environ.get("PYOPENGL_PLATFORM"):
        return os.environ["PYOPENGL_PLATFORM"]
    if ctypes.util.find_library("EGL"):
        return "egl"
    if ctypes.util.find_library("OSMesa"):
        return "osmesa"
    raise RuntimeError(
        "No headless OpenGL platform found. Install EGL with Mesa's software renderer, e.g. "
        "`apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libgles2` (Debian/Ubuntu), "
        "or OSMesa (`libosmesa6`), or set PYOPENGL_PLATFORM."
    )


os.environ["PYOPENGL_PLATFORM"] = _choose_platform()
if not hasattr(np, "infty"):  # pyrender 0.1.45 still uses the alias numpy 2 removed
    np.infty = np.inf  # type: ignore[attr-defined]
import pyrender  # noqa: E402  (must follow the platform choice)

from tripose.data.view import View
from tripose.render.settings import AMBIENT, LIGHT, MSAA_SAMPLES

# OpenCV camera (x right, y down, z forward) -> OpenGL camera (x right, y up, z backward).
_CV_TO_GL = np.diag([1.0, -1.0, -1.0])


def _install_msaa_samples() -> None:
    """Makes pyrender allocate its multisample buffers with ``MSAA_SAMPLES`` samples
    (:mod:`tripose.render.settings`).

    pyrender 0.1.45 has no option for it; its renderer module calls the GL function by the name
    it imported, so replacing that one name changes the sample count and nothing else.
    """
    import pyrender.renderer as pr

    gl_storage = getattr(pr.glRenderbufferStorageMultisample, "tripose_original", pr.glRenderbufferStorageMultisample)

    def storage(target, samples, internalformat, width, height):
        return gl_storage(target, MSAA_SAMPLES, internalformat, width, height)

    storage.tripose_original = gl_storage
    pr.glRenderbufferStorageMultisample = storage


_install_msaa_samples()


def aim_camera(cam: pyrender.IntrinsicsCamera, K: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Sets ``cam``'s intrinsics to ``K`` and returns its node pose (4, 4) for the OpenCV
    object-to-camera pose (R, t)."""
    cam.fx, cam.fy, cam.cx, cam.cy = float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])
    pose = np.eye(4)
    pose[:3, :3] = R.T @ _CV_TO_GL
    pose[:3, 3] = -R.T @ t
    return pose


def light_pose(towards: np.ndarray) -> np.ndarray:
    """The node pose (4, 4) of a directional light shining from unit direction ``towards`` (the
    lamp's side, scene frame): pyrender's directional light shines along its node's -z."""
    d = np.asarray(towards, np.float64) / np.linalg.norm(towards)
    a = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(a, d)
    x /= np.linalg.norm(x)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([x, np.cross(d, x), d], 1)
    return pose


class ResidentScene(pyrender.Scene):
    """A scene whose ``resident`` meshes stay uploaded while no node shows them.

    pyrender frees the GL buffers and textures of every mesh that leaves the scene at the next
    render (``Renderer._update_context`` diffs ``Scene.meshes``, its only reader) and uploads
    them again when the mesh comes back: a 27k-face scan's vertex buffer each time. Reporting
    the resident meshes as present keeps each uploaded once; what is drawn, and the bounds a
    shadow map is fitted to, still come from the nodes alone.
    """

    resident: frozenset = frozenset()

    @property
    def meshes(self) -> set:
        return set(self.resident) | {n.mesh for n in self.mesh_nodes}


#: Meshes a :class:`Renderer` keeps converted and uploaded (the most recently set): a dataset's
#: objects alternate within a frame's instances, and a few dozen scans fit in memory.
MAX_RESIDENT = 16

_OFFSCREEN: pyrender.OffscreenRenderer | None = None


def _offscreen(width: int, height: int) -> pyrender.OffscreenRenderer:
    """The process's one GL context; each :meth:`Renderer.render` sets its own viewport.

    EGL (Mesa) fails to make a second context current after the first is deleted in the same
    process, so every :class:`Renderer` shares this one and only changes the viewport.
    """
    global _OFFSCREEN
    if _OFFSCREEN is None:
        try:
            _OFFSCREEN = pyrender.OffscreenRenderer(width, height)
        except Exception as e:
            raise RuntimeError(
                f"Could not create a headless OpenGL context (PYOPENGL_PLATFORM="
                f"{os.environ.get('PYOPENGL_PLATFORM')}): {e}. Install EGL + Mesa "
                "(`apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libgles2`) or OSMesa."
            ) from e
        atexit.register(_release)
    return _OFFSCREEN


def _release() -> None:
    global _OFFSCREEN
    if _OFFSCREEN is not None:
        _OFFSCREEN.delete()
        _OFFSCREEN = None


class Renderer:
    """Off-screen renderer reused across views and meshes (one GL context).

    Never use it inside a forked DataLoader worker: an EGL context does not survive a fork.
    Render in the main process and cache the arrays instead.

    Args:
        width: image width in pixels.
        height: image height in pixels.
        ambient: ambient light intensity in [0, 1].
        light: intensity of the directional light attached to the camera.
    """

    def __init__(self, width: int, height: int, ambient: float = AMBIENT, light: float = LIGHT) -> None:
        self.width, self.height = int(width), int(height)
        self._r: pyrender.OffscreenRenderer | None = _offscreen(self.width, self.height)
        self._scene = ResidentScene(bg_color=[0, 0, 0, 0], ambient_light=[ambient] * 3)
        # One camera node, re-aimed per view: adding and removing nodes costs more than drawing.
        self._cam = pyrender.IntrinsicsCamera(fx=1.0, fy=1.0, cx=0.0, cy=0.0, znear=0.01, zfar=20.0)
        self._cam_node = self._scene.add(self._cam)
        self._light = pyrender.DirectionalLight(color=np.ones(3), intensity=light)
        self._light_node = self._scene.add(self._light)
        self._default_light, self._default_ambient = float(light), np.full(3, float(ambient))
        self._materials: list[tuple[float, float]] = []
        self._mesh_node = None
        self._mesh_key: tuple[int, bool] | None = None
        # (id(mesh), smooth) -> (the trimesh, kept so its id stays its own; the pyrender mesh; its
        # own material factors), most recently set last.
        self._converted: dict[tuple[int, bool], tuple[trimesh.Trimesh, pyrender.Mesh, list[tuple[float, float]]]] = {}
        self.mesh_vertices = np.zeros((0, 3))

    def close(self) -> None:
        """Detaches from the shared GL context (freed at interpreter exit)."""
        self._r = None

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def set_mesh(self, mesh: trimesh.Trimesh, smooth: bool = False) -> None:
        """Puts ``mesh`` (metres, object frame) in the scene, replacing the previous one.

        The last MAX_RESIDENT meshes stay converted and uploaded, so switching back to one (the
        objects of a real frame, instance after instance) costs no conversion and no upload.
        """
        key = (id(mesh), bool(smooth))
        if self._mesh_key == key:
            return
        if self._mesh_node is not None:
            self._scene.remove_node(self._mesh_node)
        if key in self._converted:
            entry = self._converted.pop(key)
        else:
            pm = pyrender.Mesh.from_trimesh(mesh, smooth=smooth)
            # The mesh's own material factors, restored whenever the fixed light renders.
            entry = (mesh, pm, [(p.material.metallicFactor, p.material.roughnessFactor) if p.material is not None
                                else (0, 0) for p in pm.primitives])
        self._converted[key] = entry
        while len(self._converted) > MAX_RESIDENT:
            del self._converted[next(iter(self._converted))]
        self._scene.resident = frozenset(e[1] for e in self._converted.values())
        self._mesh_node = self._scene.add(entry[1])
        self._mesh_key = key
        self._materials = entry[2]
        # Box crops frame the silhouette, whose box is the box of the projected vertices.
        self.mesh_vertices = np.asarray(mesh.vertices, np.float64)

    def _set_light(self, camera_pose: np.ndarray, R: np.ndarray, light: np.ndarray | None) -> None:
        """The fixed camera lamp (``light`` None) or a sampled light row
        (:data:`tripose.render.lighting.LIGHT_COLUMNS`, direction in the OpenCV camera frame)."""
        if light is None:
            self._scene.set_pose(self._light_node, camera_pose)
            self._light.intensity, self._scene.ambient_light = self._default_light, self._default_ambient
            factors = self._materials
        else:
            self._scene.set_pose(self._light_node, light_pose(R.T @ np.asarray(light[:3], np.float64)))
            self._light.intensity = float(light[3])
            self._scene.ambient_light = np.full(3, float(light[4]))
            factors = [(float(light[5]), float(light[6]))] * len(self._materials)
        for prim, (metallic, roughness) in zip(self._mesh_node.mesh.primitives, factors):
            if prim.material is not None:  # pyrender reads the factors at every draw
                prim.material.metallicFactor, prim.material.roughnessFactor = metallic, roughness

    def _aim(self, K: np.ndarray, R: np.ndarray, t: np.ndarray, caller: str) -> np.ndarray:
        """Points the camera at pose (R, t) with intrinsics K on the shared context, after checking
        that a mesh is set and the renderer is open; returns the camera node's pose (4, 4)."""
        if self._mesh_node is None:
            raise RuntimeError(f"Renderer.{caller} called before set_mesh")
        if self._r is None:
            raise RuntimeError(f"Renderer.{caller} called after close")
        pose = aim_camera(self._cam, K, R, t)
        self._scene.set_pose(self._cam_node, pose)
        # Another Renderer may have resized the shared context since.
        self._r.viewport_width, self._r.viewport_height = self.width, self.height
        return pose

    def render(self, K: np.ndarray, R: np.ndarray, t: np.ndarray, light: np.ndarray | None = None) -> View:
        """Renders the current mesh at object-to-camera pose (R, t) with intrinsics K.

        Args:
            light: a sampled light (a row of :func:`tripose.render.lighting.sample_lights`), or
                None for the fixed lamp on the camera with the default ambient level and materials.

        Returns:
            A :class:`View` with (H, W) images at this renderer's size, black background.
        """
        pose = self._aim(K, R, t, "render")
        self._set_light(pose, np.asarray(R, np.float64), light)
        rgb, depth = self._r.render(self._scene, flags=pyrender.RenderFlags.RGBA)
        depth = np.asarray(depth, np.float32)
        mask = depth > 0
        rgb = np.ascontiguousarray(rgb[..., :3])
        rgb[~mask] = 0
        return View(rgb=rgb, depth=depth, mask=mask, K=np.asarray(K, np.float64), R=np.asarray(R, np.float64), t=np.asarray(t, np.float64))

    def silhouette(self, K: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """(H, W) bool: the current mesh's pixels at pose (R, t), from a depth-only pass (no
        shading, no colour read-back); the ``mask`` :meth:`render` gives."""
        self._aim(K, R, t, "silhouette")
        return np.asarray(self._r.render(self._scene, flags=pyrender.RenderFlags.DEPTH_ONLY)) > 0

    def render_many(
        self,
        mesh: trimesh.Trimesh,
        K: np.ndarray,
        poses: Iterable[tuple[np.ndarray, np.ndarray]],
        desc: str | None = None,
        total: int | None = None,
    ) -> list[View]:
        """Renders ``mesh`` at each (R, t), with a progress bar when ``desc`` is given."""
        self.set_mesh(mesh)
        it = tqdm(poses, desc=desc, total=total, leave=False, disable=desc is None)
        return [self.render(K, R, t) for R, t in it]
