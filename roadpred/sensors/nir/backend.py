"""The headless OpenGL backend, chosen once at the edge of the program.

PyOpenGL picks its platform (EGL, OSMesa, GLX) from the environment variable ``PYOPENGL_PLATFORM``
when ``OpenGL`` is first imported, and pyrender's ``OffscreenRenderer`` reads the same variable when it
opens a context. Nothing else in roadpred reads it: the entry point calls :func:`use_backend` (or
:func:`make_offscreen_renderer`, which calls it) before anything imports pyrender, and the renderer is
passed down to the code that renders.

This module imports neither pyrender nor OpenGL at import time.
"""

from __future__ import annotations

import ctypes
import numbers
import os
import sys
import threading
from typing import TYPE_CHECKING

from roadpred.errors import RoadpredError

if TYPE_CHECKING:
    import pyrender

BACKENDS = ("egl", "osmesa")
#: Debian packages that provide each headless backend on Mesa (llvmpipe on the CPU, or a GPU driver).
DEBIAN_PACKAGES = {
    "egl": "libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1",
    "osmesa": "libosmesa6 libgl1-mesa-dri",
}
_ENV = "PYOPENGL_PLATFORM"


def _check_name(name: str) -> str:
    if name not in BACKENDS:
        raise ValueError(f"unknown OpenGL backend {name!r}; allowed: {', '.join(BACKENDS)}")
    return name


def _loaded_platform() -> str | None:
    """The platform PyOpenGL already loaded in this process ('egl', 'osmesa', 'glx', ...), or None."""
    platform = sys.modules.get("OpenGL.platform")
    loaded = getattr(platform, "PLATFORM", None)
    if loaded is None:
        return None
    module = type(loaded).__module__.rsplit(".", 1)[-1]  # OpenGL.platform.egl -> egl
    return module.lower()


def use_backend(name: str = "egl") -> str:
    """Select the headless OpenGL backend for this process; call it before anything imports pyrender.

    Parameters
    ----------
    name : {"egl", "osmesa"}
        EGL works with Mesa's llvmpipe (CPU) and with GPU drivers; OSMesa is CPU only.

    Returns
    -------
    str
        The backend name, for the caller to pass on.

    Raises
    ------
    ValueError
        ``name`` is not one of :data:`BACKENDS`.
    RoadpredError
        PyOpenGL's platform (loaded by the first ``import OpenGL.GL``, e.g. through pyrender) is
        already another one; it cannot change within a process.
    """
    _check_name(name)
    loaded = _loaded_platform()
    if loaded is not None and loaded != name:
        raise RoadpredError(
            f"OpenGL backend {name!r} requested, but PyOpenGL is already loaded with platform {loaded!r}; "
            "call roadpred.sensors.nir.backend.use_backend() before anything imports pyrender or OpenGL"
        )
    os.environ[_ENV] = name
    return name


def missing_backend_message(backend: str, cause: BaseException | None = None) -> str:
    """The one-line message for a backend that cannot open a context, naming the packages to install."""
    line = (
        f"cannot open a headless OpenGL context with the {backend!r} backend; install the Debian packages "
        f"{DEBIAN_PACKAGES[backend]} (sudo apt-get install {DEBIAN_PACKAGES[backend]})"
    )
    if cause is not None:
        detail = " ".join(str(cause).split())[:200]
        line += f" [{type(cause).__name__}: {detail}]" if detail else f" [{type(cause).__name__}]"
    return line


# EGL displays are per device and shared by every context on it: pyrender's EGL platform calls
# eglTerminate on delete, which kills every other renderer in the process (EGL_BAD_DISPLAY). The
# renderers opened here count their users per display and terminate it only when the last one closes.
_DISPLAY_USERS: dict[int, int] = {}
_DISPLAY_LOCK = threading.Lock()
_CLASSES: dict[str, type] = {}


def _display_key(display) -> int:
    return int(ctypes.cast(display, ctypes.c_void_p).value or 0)


def _counted_egl_platform() -> type:
    """pyrender's ``EGLPlatform`` with a per-display user count (built on first use: imports pyrender)."""
    if "egl" in _CLASSES:
        return _CLASSES["egl"]
    from pyrender.platforms.egl import EGLPlatform

    class CountedEGLPlatform(EGLPlatform):
        counted = False  # this context is one of its display's users

        def init_context(self):
            with _DISPLAY_LOCK:
                super().init_context()
                key = _display_key(self._egl_display)
                _DISPLAY_USERS[key] = _DISPLAY_USERS.get(key, 0) + 1
                self.counted = True

        def delete_context(self):
            from OpenGL import EGL

            with _DISPLAY_LOCK:
                display, context = self._egl_display, self._egl_context
                if display is None:
                    return
                self._egl_display = self._egl_context = None
                key = _display_key(display)
                users = _DISPLAY_USERS.pop(key, 0) - (1 if self.counted else 0)  # a failed init is no user
                self.counted = False
                if users > 0:
                    _DISPLAY_USERS[key] = users
                try:
                    if context is not None:  # release it from this thread, then free it
                        try:
                            EGL.eglMakeCurrent(display, EGL.EGL_NO_SURFACE, EGL.EGL_NO_SURFACE, EGL.EGL_NO_CONTEXT)
                        finally:
                            EGL.eglDestroyContext(display, context)
                finally:
                    if users <= 0:
                        EGL.eglTerminate(display)

    _CLASSES["egl"] = CountedEGLPlatform
    return CountedEGLPlatform


def _renderer_class() -> type:
    """``pyrender.OffscreenRenderer`` whose EGL display is shared safely and whose ``delete`` is idempotent."""
    if "renderer" in _CLASSES:
        return _CLASSES["renderer"]
    import pyrender
    from pyrender.renderer import Renderer

    class SharedDisplayOffscreenRenderer(pyrender.OffscreenRenderer):
        def _create(self):
            if os.environ.get(_ENV) != "egl":
                return super()._create()
            from pyrender.platforms import egl

            device = egl.get_device_by_index(int(os.environ.get("EGL_DEVICE_ID", "0")))
            self._platform = _counted_egl_platform()(self.viewport_width, self.viewport_height, device=device)
            self._platform.init_context()
            self._platform.make_current()
            self._renderer = Renderer(self.viewport_width, self.viewport_height)

        def delete(self):
            """Free the context (and the display when no other renderer uses it); a no-op once done."""
            platform, renderer = self._platform, self._renderer
            if platform is None:
                return
            self._platform = self._renderer = None
            try:
                if renderer is not None:
                    platform.make_current()
                    renderer.delete()
            finally:
                platform.delete_context()

    _CLASSES["renderer"] = SharedDisplayOffscreenRenderer
    return SharedDisplayOffscreenRenderer


def _open_renderer(width_px: int, height_px: int) -> pyrender.OffscreenRenderer:
    """Import pyrender and open one offscreen context (the only place that touches pyrender here)."""
    return _renderer_class()(width_px, height_px)


def egl_display_users() -> dict[int, int]:
    """The open renderers of :func:`make_offscreen_renderer` per EGL display (diagnostics, tests)."""
    with _DISPLAY_LOCK:
        return dict(_DISPLAY_USERS)


def make_offscreen_renderer(width_px: int, height_px: int, backend: str = "egl") -> pyrender.OffscreenRenderer:
    """Select ``backend`` (see :func:`use_backend`) and open a ``pyrender.OffscreenRenderer``.

    Open one renderer and reuse it for every frame: opening a context costs far more than a render.
    Call ``renderer.delete()`` when done; it may be called again (a no-op). Each renderer has its own
    context; with EGL the display they share is terminated only when the last renderer is deleted, so
    deleting one leaves the others working.

    Parameters
    ----------
    width_px, height_px : int [px]
        Viewport size, > 0.
    backend : {"egl", "osmesa"}

    Raises
    ------
    ValueError
        A bad size or backend name.
    RoadpredError
        pyrender is not installed, or the backend's system libraries are missing or cannot create a
        context; the one-line message names the Debian packages to install.
    """
    for name, value in (("width_px", width_px), ("height_px", height_px)):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value <= 0:
            raise ValueError(f"{name} must be a positive integer number of pixels, got {value!r}")
    use_backend(backend)
    try:
        return _open_renderer(width_px, height_px)
    except ModuleNotFoundError as exc:
        if exc.name is not None and exc.name.split(".")[0] in ("pyrender", "OpenGL", "trimesh"):
            raise RoadpredError(
                f"the Python package {exc.name.split('.')[0]!r} is missing; install the project's "
                "dependencies (pyrender-maintained, PyOpenGL, trimesh) with `make setup`"
            ) from exc
        raise RoadpredError(missing_backend_message(backend, exc)) from exc
    except Exception as exc:  # noqa: BLE001 - PyOpenGL/EGL raise many types for one cause
        raise RoadpredError(missing_backend_message(backend, exc)) from exc
