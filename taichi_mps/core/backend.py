"""Taichi initialisation: once per process, on the backend asked for, never a silent fallback.

Precision: f64 where the backend has it, f32 otherwise, and said so. A run asked in f64 on a
backend other than the CPU first tries the f64 the solver needs (arithmetic, and the atomic add,
max and min of its reductions) in a child process (:mod:`taichi_mps.core.f64_probe`); where that
fails the backend is started in f32 and :func:`fit_case` turns the case into its f32 version
with a log line saying why.
"""
import dataclasses
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import taichi as ti

from taichi_mps.case import F32_MIN_TOL

ARCHS = {"cpu": "cpu", "cuda": "cuda", "vulkan": "vulkan", "opengl": "opengl", "metal": "metal"}
PROBE_TIMEOUT_S = 300

# why a backend may not start, beside Taichi's own message (which is often just "not supported")
HINTS = {
    "cuda": "needs an NVIDIA GPU and its driver (libcuda.so)",
    "vulkan": "needs a Vulkan driver; on Debian the software one is the packages mesa-vulkan-drivers and libvulkan1",
    "opengl": "needs OpenGL 4.3 through EGL; on Debian libegl1 and libgl1-mesa-dri (headless: EGL_PLATFORM=surfaceless)",
    "metal": "runs on macOS only" if sys.platform != "darwin" else "needs a Metal GPU",
}


class BackendError(RuntimeError):
    """The requested Taichi backend cannot start."""


_state = {"arch": None, "precision": None, "note": None}


def f64_missing(arch: str) -> str | None:
    """None if ``arch`` runs the f64 test kernel correctly, else why not (run in a child process)."""
    env = dict(os.environ)
    if arch == "opengl":
        env.setdefault("EGL_PLATFORM", "surfaceless")
    cmd = [sys.executable, str(Path(__file__).with_name("f64_probe.py")), arch]
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=PROBE_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        return f"the f64 test kernel did not finish in {PROBE_TIMEOUT_S} s"
    if p.returncode == 0:
        return None
    # Taichi's log lines without their "[E date time pid] [file:function@line] " prefix
    lines = [re.sub(r"^\[\w [^\]]*\] \[[^\]]*\] ", "", ln.strip())
             for ln in (p.stdout + "\n" + p.stderr).splitlines() if ln.strip()]
    said = [ln for ln in lines if ln.startswith("f64 ")] or [ln for ln in lines if "rror" in ln][:1] or lines[-1:]
    if p.returncode < 0:
        how = f"killed the process ({signal.Signals(-p.returncode).name})"
    else:
        how = f"failed (exit code {p.returncode})"
    return f"a test kernel with f64 arithmetic and atomics {how}" + (f": {said[0][:200]}" if said else "")


def init_taichi(arch: str = "cpu", threads: int | None = None, precision: str = "f64",
                quiet: bool = True) -> str:
    """Initialise Taichi on ``arch``; raise :class:`BackendError` if it does not start there.
    Asked for f64 on a backend without it, start in f32 (see :func:`fit_case`)."""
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
    _start(arch, kw)
    note = None
    if precision == "f64" and arch != "cpu":
        why = f64_missing(arch)
        if why is not None:
            precision = "f32"
            note = f"the {arch} backend has no usable f64 ({why})"
            kw["default_fp"] = ti.f32
            _start(arch, kw)
    _state.update(arch=arch, precision=precision, note=note)
    return arch


def _start(arch, kw):
    try:
        ti.init(**kw)
    except Exception as e:  # taichi raises RuntimeError and friends
        raise BackendError(f"the Taichi backend {arch!r} could not start: {e} ({arch} {HINTS[arch]})") from None
    got = ti.lang.impl.current_cfg().arch
    if got != kw["arch"]:
        raise BackendError(f"the Taichi backend {arch!r} could not start (Taichi chose {got}; {arch} {HINTS[arch]})")


def precision() -> str | None:
    """The precision the backend was started in (None before :func:`init_taichi`)."""
    return _state["precision"]


def fit_case(case, log=print):
    """``case`` as it runs on the started backend: unchanged, or where the backend has no f64,
    in f32 with ``solver.cg_tol`` raised to f32's floor, said in a log line."""
    got = _state["precision"]
    s = case.solver
    if got is None or got == s.precision:
        return case
    tol = max(s.cg_tol, F32_MIN_TOL)
    log(f"precision: f32, not the case's {s.precision}: {_state['note']}"
        + (f"; solver.cg_tol raised from {s.cg_tol:g} to {tol:g} (the least f32 reaches)" if tol != s.cg_tol else ""))
    return dataclasses.replace(case, solver=dataclasses.replace(s, precision=got, cg_tol=tol))
