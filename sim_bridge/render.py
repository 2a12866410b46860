"""One-camera offscreen MuJoCo renderer: RGB and metric depth from a single pass.

Robosuite's own camera observations render with shadows, reflections, skybox
and 4x MSAA and read back upside down (OpenGL rows). This renderer draws only
the requested camera, with those effects switchable (off by default for
learning), and returns images top row first (the ROS convention).
"""
from __future__ import annotations

import atexit
import contextlib
import threading

import mujoco
import numpy as np

from sugarl_ros.core.backends.robosuite import RenderSettings


class CameraRenderer:
    """Renders one MuJoCo camera of a model to uint8 RGB and float32 depth (metres along the optical axis)."""

    def __init__(self, model: mujoco.MjModel, camera_id: int, width: int, height: int,
                 settings: RenderSettings = RenderSettings()) -> None:
        if not (0 <= camera_id < model.ncam):
            raise ValueError(f"camera id {camera_id} is not a camera of the model (ncam={model.ncam})")
        self.width, self.height = int(width), int(height)
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
        model.vis.quality.offsamples = 4 if settings.msaa else 0
        self._model = model
        self._gl = mujoco.GLContext(self.width, self.height)
        self._gl.make_current()
        self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        self._scene = mujoco.MjvScene(model, maxgeom=10000)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = settings.shadows
        self._scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = settings.reflections
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = settings.skybox
        self._option = mujoco.MjvOption()
        self._option.geomgroup[0] = 0  # robosuite's collision geoms; its cameras hide them too
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = camera_id
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._rgb = np.empty((self.height, self.width, 3), np.uint8)
        self._zbuf = np.empty((self.height, self.width), np.float32)
        extent = model.stat.extent
        near, far = model.vis.map.znear * extent, model.vis.map.zfar * extent
        self._near, self._far = near, far
        self._lock = threading.Lock()  # one GL context: renders and close never overlap across threads
        self._release()
        atexit.register(self.close)

    @contextlib.contextmanager
    def _drawing(self, data: mujoco.MjData, what: str):
        """Hold the GL context with the scene of `data` updated for this camera; released afterwards
        (also on an error), so the next draw may come from another thread."""
        with self._lock:
            if self._gl is None:
                raise RuntimeError(f"{what}() after close()")
            self._gl.make_current()
            try:
                mujoco.mjv_updateScene(self._model, data, self._option, None, self._camera,
                                       mujoco.mjtCatBit.mjCAT_ALL, self._scene)
                yield
            finally:
                self._release()

    def render(self, data: mujoco.MjData, depth: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """Draw the camera; returns (rgb HxWx3 uint8, depth HxW float32 metres or None), top row first."""
        with self._drawing(data, "render"):
            mujoco.mjr_render(self._rect, self._scene, self._context)
            mujoco.mjr_readPixels(self._rgb, self._zbuf if depth else None, self._rect, self._context)
        rgb = np.ascontiguousarray(self._rgb[::-1])
        if not depth:
            return rgb, None
        # Window depth d in [0, 1] of a perspective projection -> metric depth along the axis.
        d = self._zbuf[::-1].astype(np.float64)
        metric = self._near * self._far / (self._far - d * (self._far - self._near))
        return rgb, metric.astype(np.float32)

    def segment(self, data: mujoco.MjData) -> np.ndarray:
        """Draw the camera's segmentation: the model geom id seen at each pixel (HxW int32, -1 for none),
        top row first (MuJoCo's segmentation pass colours each scene geom by its index)."""
        with self._drawing(data, "segment"):
            flags = self._scene.flags
            saved = flags[mujoco.mjtRndFlag.mjRND_SEGMENT], flags[mujoco.mjtRndFlag.mjRND_IDCOLOR]
            flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = 1
            try:
                mujoco.mjr_render(self._rect, self._scene, self._context)
                mujoco.mjr_readPixels(self._rgb, None, self._rect, self._context)
            finally:
                flags[mujoco.mjtRndFlag.mjRND_SEGMENT], flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = saved
            scene_ids = (self._rgb[::-1].astype(np.int64) @ np.array([1, 1 << 8, 1 << 16])) - 1
            geoms = np.array([g.objid if g.objtype == mujoco.mjtObj.mjOBJ_GEOM else -1
                              for g in self._scene.geoms[: self._scene.ngeom]] + [-1], np.int64)
        scene_ids = np.where((scene_ids >= 0) & (scene_ids < len(geoms) - 1), scene_ids, -1)
        return geoms[scene_ids].astype(np.int32)

    def _release(self) -> None:
        """Un-current the GL context so the next render may come from another thread (ROS executors)."""
        if type(self._gl).__module__ == "mujoco.egl":
            import mujoco.egl as egl

            egl.EGL.eglMakeCurrent(egl.EGL_DISPLAY, egl.EGL.EGL_NO_SURFACE, egl.EGL.EGL_NO_SURFACE, egl.EGL.EGL_NO_CONTEXT)
        elif type(self._gl).__module__ == "mujoco.glfw":
            import glfw

            glfw.make_context_current(None)

    def close(self) -> None:
        with self._lock:
            if self._gl is not None:
                atexit.unregister(self.close)
                self._gl.make_current()
                self._context.free()
                self._gl.free()
                self._gl = None

