"""taichi-mps: a Moving Particle Semi-implicit (MPS) fluid solver on Taichi.

The Python API, in the order a script uses it::

    import taichi_mps as tm
    case = tm.load_case("cases/gradual_dam_2d.toml", {"dam.T": 0.4, "domain.l0": 0.004})
    summary = tm.run(case, "runs/T0.4")      # the outputs of `taichi-mps run` (CSVs, frames, summary.json)

    sim = tm.Solver(case)                     # or step a solver yourself
    while sim.t < 0.1:
        measures = sim.step()                 # dict: t, dt, umax, cg_iters, probe_p, ...
        sim.adapt_dt(measures)
    x, p = sim.x.to_numpy(), sim.p.to_numpy()

``tm.init(arch, threads, precision)`` chooses the backend once per process; ``Solver`` and ``run`` start
the CPU in the case's precision when nothing was chosen. A backend that cannot start raises
``tm.BackendError``; a bad case raises ``tm.CaseError``.
"""
from taichi_mps.core.backend import BackendError
from taichi_mps.case import CaseError, case_from_dict, load_case

__all__ = ["BackendError", "CaseError", "Solver", "case_from_dict", "init", "load_case", "run"]


def init(arch: str = "cpu", threads: int | None = None, precision: str = "f64") -> str:
    """Start Taichi on ``arch`` (cpu, cuda, vulkan, opengl, metal); once per process."""
    from taichi_mps.core.backend import init_taichi
    return init_taichi(arch, threads, precision)


def _ensure_backend(case):
    from taichi_mps.core.backend import fit_case, precision
    if precision() is None:
        init("cpu", None, case.solver.precision)
    return fit_case(case)


def Solver(case, particles=None):
    """An MPS solver of ``case`` at t = 0 (the CPU is started if no backend was chosen)."""
    case = _ensure_backend(case)
    from taichi_mps.core.solver import MPSSolver
    return MPSSolver(case, particles)


def run(case, out, *, end_time=None, frames=True, force=False, checkpoint_every=None, log=print):
    """Run ``case`` into the directory ``out`` as `taichi-mps run` does; returns the summary dict."""
    from pathlib import Path
    from taichi_mps.apps.runner import run_case
    case = _ensure_backend(case)
    return run_case(case, Path(out), end_time=end_time, force=force, render=frames, log=log,
                    checkpoint_every=checkpoint_every)
