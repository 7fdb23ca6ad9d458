"""Headless MuJoCo rendering: backend choice, the ``fast_render`` switch, a kept camera.

Nothing here imports mujoco at import time. :func:`configure_gl` must run before the first
``import mujoco`` / ``import dm_control`` of the process, because both read
``MUJOCO_GL`` once, at import time; ``dreamsmooth.envs`` calls it on import.
"""

from __future__ import annotations

import ctypes
import glob
import os
import sys
import warnings

__all__ = ["configure_gl", "gl_backend", "apply_fast_render", "FAST_RENDER_DOC", "KeptCamera"]

FAST_RENDER_DOC = (
    "fast_render=True turns off shadows (light_castshadow=0), reflections "
    "(mat_reflectance=0) and multisample anti-aliasing (vis.quality.offsamples=0) "
    "in the MuJoCo model before its first frame. Software (llvmpipe) rendering is "
    "then several times faster, but images differ (e.g. thin geoms alias away at "
    "64 px), so record the setting with every result."
)

_EGL_VENDOR_DIRS = ("/usr/share/glvnd/egl_vendor.d", "/etc/glvnd/egl_vendor.d")


def _loadable(name: str) -> bool:
    try:
        ctypes.CDLL(name)
        return True
    except OSError:
        return False


def _egl_available() -> bool:
    if not _loadable("libEGL.so.1"):
        return False
    # GLVND's libEGL is only a dispatcher: it needs a vendor (Mesa or NVIDIA).
    env_vendor = os.environ.get("__EGL_VENDOR_LIBRARY_FILENAMES")
    if env_vendor:
        return True
    return any(glob.glob(os.path.join(d, "*.json")) for d in _EGL_VENDOR_DIRS)


def _osmesa_available() -> bool:
    return _loadable("libOSMesa.so.8") or _loadable("libOSMesa.so")


def gl_backend() -> str | None:
    """The backend this process uses (``MUJOCO_GL``), or None if unset."""
    return os.environ.get("MUJOCO_GL")


def configure_gl() -> str | None:
    """Sets ``MUJOCO_GL`` when the user has not: ``egl``, else ``osmesa``.

    EGL is taken when ``libEGL.so.1`` loads and an EGL vendor library is
    registered (Mesa's ``libegl-mesa0`` or a GPU driver); otherwise OSMesa when
    ``libOSMesa`` loads. With neither, ``MUJOCO_GL`` stays unset and rendering
    fails with MuJoCo's own error (install them with ``.ci/install_render_libs.sh``).
    Returns the backend in effect.
    """
    if "MUJOCO_GL" in os.environ:
        return os.environ["MUJOCO_GL"]
    # ``import mujoco`` itself does not read MUJOCO_GL (torchrl.envs imports it
    # while probing for mujoco.mjx); dm_control reads it when dm_control._render
    # is imported, PyOpenGL reads PYOPENGL_PLATFORM on ``import OpenGL``, and
    # gymnasium's MujocoRenderer when it is created.
    late = [m for m in ("dm_control._render", "OpenGL") if m in sys.modules]
    if late:
        warnings.warn(
            f"dreamsmooth.envs: {', '.join(late)} imported before MUJOCO_GL was chosen; "
            "headless rendering may fail. Import dreamsmooth.envs first or set MUJOCO_GL.",
            stacklevel=2,
        )
    choice = None
    if _egl_available():
        choice = "egl"
    elif _osmesa_available():
        choice = "osmesa"
    if choice is not None:
        os.environ["MUJOCO_GL"] = choice
        # PyOpenGL (used by dm_control's renderers) must agree with MuJoCo.
        os.environ.setdefault("PYOPENGL_PLATFORM", choice)
    return choice


def apply_fast_render(model) -> None:
    """Turns off shadows, reflections and MSAA in a ``mujoco.MjModel`` (in place).

    Must be called before the model's first rendering context is created (the
    multisample count is fixed when the offscreen buffer is allocated).
    """
    model.light_castshadow[:] = 0
    model.mat_reflectance[:] = 0.0
    model.vis.quality.offsamples = 0


class KeptCamera:
    """One ``dm_control.mujoco.Camera`` kept for every frame of an env, instead of a new one per frame.

    dm_control's ``Physics.render`` (and upstream RoboDesk's ``render``) builds a ``Camera``, and
    with it a fresh ``MjvScene``, for each frame and frees it after; at 64x64 pixels that set-up is
    a noticeable share of a frame's CPU. A kept camera renders the same images: its scene is
    rebuilt from the physics at every :meth:`render`. ``setup(camera)``, if given, adjusts a newly
    built camera (e.g. a free camera's pose). The camera is built at the first :meth:`render`, and
    anew whenever ``physics`` is a different object than the one it was built for.
    """

    def __init__(self, height: int, width: int, camera_id: int | str = -1, setup=None):
        self.height, self.width, self.camera_id, self.setup = height, width, camera_id, setup
        self._camera = None

    def render(self, physics):
        """The frame, uint8 ``[height, width, 3]``, of ``physics`` (a ``dm_control.mujoco.Physics``)."""
        if self._camera is None or self._camera._physics is not physics:  # noqa: SLF001
            from dm_control.mujoco import Camera

            self.free()
            self._camera = Camera(physics, height=self.height, width=self.width, camera_id=self.camera_id)
            if self.setup is not None:
                self.setup(self._camera)
        return self._camera.render()

    def free(self) -> None:
        """Release the camera's scene (as ``Physics.render`` does after each frame); the next
        :meth:`render` builds a new camera."""
        if self._camera is not None:
            self._camera._scene.free()  # noqa: SLF001
            self._camera = None
