"""Backends: the same short dam break on Vulkan and on the CPU agrees; a backend that cannot start
is an error naming it; a backend without f64 runs in f32 and says so.

Taichi starts once per process (conftest: CPU, f64), so every run on another backend is a child
process. On Linux CI, Vulkan is Mesa's software driver lavapipe (Debian mesa-vulkan-drivers,
libvulkan1, installed by .ci/run): there the cross-backend test must run, so where Vulkan does not
start it fails when the environment variable CI is set and is skipped otherwise.
"""
import csv
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from taichi_mps.core import backend
from taichi_mps.core.backend import fit_case

from helpers import case_file

ROOT = Path(__file__).resolve().parents[1]
L0 = 0.008
END = 0.01            # 100 steps of dt = 1e-4 s; a snapshot at 0 and at END
# the same numerics on both: f32 (what every backend has), Jacobi-PCG (SSOR needs serial loops) or
# the multigrid (parallel loops on Vulkan, serial on the CPU: the same arithmetic in the same order)
SETS = ["domain.l0=0.008", 'solver.precision="f32"', "solver.cg_tol=1e-6"]

# Tolerances. The two runs differ only by f32 round-off: the backends sum in different orders
# (the CPU runs its particle loops and the CG serially, Vulkan in parallel with atomic reductions),
# so the CG meets its tolerance (relative residual 1e-6) at different iterations (up to 5 apart
# per step, measured) and each step's pressure differs by about that tolerance. Measured after
# 100 steps (lavapipe, Mesa 22.3): positions 1.5e-8 m = 2e-6 l0, velocities 5.5e-7 m/s = 4e-6 of
# the largest, pressures 0.063 Pa = 7e-5 of the largest, per-step largest |p| 8e-5. The bounds
# below are 10 to 500 times that, and far below what a lost neighbour term does: one missing
# kernel weight in a particle's n* changes its PPE source by gamma rho/dt^2 W/n0, hundreds of Pa.
TOL_X = 1e-3 * L0          # [m]
TOL_V = 1e-3               # of the largest speed
TOL_P = 1e-3               # of the largest pressure
TOL_CG = 0.05              # mean CG iterations per step, relative
# With the multigrid (measured: the same iteration count at every one of the 100 steps, positions
# 7.5e-9 m apart, pressures 1.3e-6 of the largest), every step's count within 10 % of the CPU's
TOL_CG_STEP_MG = 0.10
END_MG = 0.004        # 40 steps: the multigrid's compile and lavapipe's speed make 100 cost a minute


def _run(arch, out, extra=(), end=END):
    cmd = [sys.executable, "-m", "taichi_mps", "run", str(ROOT / "cases" / "dam_break_2d.toml"), "--arch", arch,
           "--out", str(out), "--end-time", str(end), "--frames-every", str(end), "--no-frames"]
    for s in extra:
        cmd += ["--set", s]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT)] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
    return subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=env, timeout=900)


def _stats(out):
    rows = list(csv.DictReader(open(out / "stats.csv")))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


@pytest.mark.parametrize("pre", ["jacobi", "mg"])
def test_vulkan_and_cpu_agree_on_a_short_dam_break(tmp_path, pre):
    sets = SETS + [f'solver.preconditioner="{pre}"']
    end = END if pre == "jacobi" else END_MG
    vk = _run("vulkan", tmp_path / "vulkan", sets, end=end)
    if vk.returncode == 3 and "could not start" in vk.stderr:
        msg = f"Vulkan does not start here: {vk.stderr.strip().splitlines()[-1]}"
        if os.environ.get("CI"):
            pytest.fail(msg + " (CI must run this test: .ci/run installs mesa-vulkan-drivers and libvulkan1)")
        pytest.skip(msg)
    assert vk.returncode == 0, vk.stdout[-2000:] + vk.stderr[-3000:]
    assert "backend: vulkan, f32" in vk.stdout
    cpu = _run("cpu", tmp_path / "cpu", sets, end=end)
    assert cpu.returncode == 0, cpu.stderr[-3000:]
    assert "backend: cpu, f32" in cpu.stdout

    a = np.load(tmp_path / "vulkan" / "snapshots" / "000001.npz")
    b = np.load(tmp_path / "cpu" / "snapshots" / "000001.npz")
    assert float(a["t"]) == pytest.approx(end) and float(b["t"]) == pytest.approx(end)
    assert np.array_equal(a["active"], b["active"]) and np.array_equal(a["kind"], b["kind"])
    act = b["active"]
    dx = np.abs(a["x"] - b["x"])[act].max()
    dv = np.abs(a["v"] - b["v"])[act].max() / np.abs(b["v"]).max()
    dp = np.abs(a["p"] - b["p"])[act].max() / np.abs(b["p"]).max()
    assert dx <= TOL_X, f"positions differ by {dx:.3g} m"
    assert dv <= TOL_V, f"velocities differ by {dv:.3g} of the largest"
    assert dp <= TOL_P, f"pressures differ by {dp:.3g} of the largest"

    sa, sb = _stats(tmp_path / "vulkan"), _stats(tmp_path / "cpu")
    assert len(sa["t"]) == len(sb["t"]) == round(end / 1e-4)
    for k in ("n_fluid_active", "n_escaped", "cg_converged"):
        assert np.array_equal(sa[k], sb[k]), k
    assert np.abs(sa["n_surface"] - sb["n_surface"]).max() <= 1
    assert np.abs(sa["p_abs_max"] - sb["p_abs_max"]).max() <= TOL_P * sb["p_abs_max"].max()
    assert abs(sa["cg_iters"].mean() - sb["cg_iters"].mean()) <= TOL_CG * sb["cg_iters"].mean()
    if pre == "mg":
        assert (np.abs(sa["cg_iters"] - sb["cg_iters"]) <= TOL_CG_STEP_MG * sb["cg_iters"]).all()


@pytest.mark.parametrize("arch", ["metal", "cuda"])
def test_a_backend_that_cannot_start_is_an_error_naming_it(arch, tmp_path):
    if arch == "metal" and sys.platform == "darwin":
        pytest.skip("Metal may start on macOS")
    p = _run(arch, tmp_path / "out", end=0.001)
    if arch == "cuda" and p.returncode == 0:
        pytest.skip("CUDA starts here")
    assert p.returncode == 3, p.stdout[-2000:] + p.stderr[-2000:]
    err = p.stderr.strip().splitlines()[-1]
    assert err.startswith(f"error: the Taichi backend '{arch}' could not start:"), err
    assert "Traceback" not in p.stdout + p.stderr
    assert not (tmp_path / "out").exists()       # refused before any work


def test_without_f64_the_case_runs_in_f32_and_the_log_says_why(monkeypatch):
    case = case_file("dam_break_2d")
    assert case.solver.precision == "f64" and case.solver.cg_tol == 1e-10
    lines = []
    monkeypatch.setattr(backend, "_state", dict(backend._state, precision="f64", note=None))
    assert fit_case(case, log=lines.append) is case and lines == []
    monkeypatch.setattr(backend, "_state", dict(backend._state, precision="f32",
                                                 note="the opengl backend has no usable f64 (a reason)"))
    got = fit_case(case, log=lines.append)
    assert got.solver.precision == "f32" and got.solver.cg_tol == 1e-6
    assert got.solver.preconditioner == case.solver.preconditioner and got.domain == case.domain
    assert len(lines) == 1 and lines[0].startswith("precision: f32, not the case's f64: the opengl backend")
    assert "cg_tol raised from 1e-10 to 1e-06" in lines[0]
