"""Taichi initialisation: once per process, on the backend asked for, never a silent fallback."""
import os

import taichi as ti

ARCHS = {"cpu": "cpu", "cuda": "cuda", "vulkan": "vulkan", "opengl": "opengl", "metal": "metal"}


class BackendError(RuntimeError):
    """The requested Taichi backend cannot start."""


_state = {"arch": None}


def init_taichi(arch: str = "cpu", threads: int | None = None, precision: str = "f64",
                quiet: bool = True) -> str:
    """Initialise Taichi on ``arch``; raise :class:`BackendError` if it does not start there."""
    if arch not in ARCHS:
        raise BackendError(f"--arch {arch!r}: expected one of {', '.join(ARCHS)}")
    if _state["arch"] is not None:
        if _state["arch"] != arch:
            raise BackendError(f"Taichi already initialised on {_state['arch']}, cannot switch to {arch}")
        return arch
    if arch == "opengl":
        os.environ.setdefault("EGL_PLATFORM", "surfaceless")
    kw = dict(arch=getattr(ti, ARCHS[arch]), default_fp=ti.f64 if precision == "f64" else ti.f32,
              log_level=ti.WARN if quiet else ti.INFO)
    if arch == "cpu":
        if threads:
            kw["cpu_max_num_threads"] = int(threads)
    else:
        kw["enable_fallback"] = False
    try:
        ti.init(**kw)
    except Exception as e:  # taichi raises RuntimeError and friends
        raise BackendError(f"the Taichi backend {arch!r} could not start: {e}") from None
    got = ti.lang.impl.current_cfg().arch
    if got != kw["arch"]:
        raise BackendError(f"the Taichi backend {arch!r} could not start (Taichi chose {got})")
    _state["arch"] = arch
    return arch
