"""The time loop and its outputs (separate from the physics of one step).

A run directory receives ``case.toml``, ``stats.csv``, ``probes.csv``, ``discharge.csv`` (scenes
with a dam), ``front.csv`` (at every output: the surge front, the largest x of fluid within 2 l0 of
the floor with at least 3 fluid neighbours within re_n, and the residual height, the largest y of
fluid within 2 l0 of the back wall x = 0), ``snapshots/NNNNNN.npz``, ``frames/NNNNNN.png`` and
``summary.json``.
"""
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from taichi_mps.case import Case, case_to_toml
from taichi_mps.io.files import (atomic_savez, atomic_write_text, csv_text, nan_to_null, output_subdirs,
                                 prepare_out_dir, remove_stale_temporaries)
from taichi_mps.analysis.signals import arrival_time, centred_difference, moving_average_t
from taichi_mps.analysis.measures import first_impact, residual_height, surge_front

STATS_COLUMNS = ["t", "dt", "courant", "cg_iters", "cg_residual", "cg_converged", "n_surface",
                 "n_fluid_active", "n_escaped", "p_abs_max", "nd_mean"]


class Progress:
    """Progress of a run: on a terminal a one-line bar redrawn every 0.5 s; elsewhere (a log file, nohup)
    one line every ``every`` seconds. The ETA is taken from the throughput since the previous report,
    in simulated seconds per wall second."""

    def __init__(self, end_time, stream=None, every=10.0):
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.every = 0.5 if self.tty else float(every)
        self.end = end_time
        self.t0 = time.perf_counter()
        self.last = self.t0
        self.last_sim = None

    def update(self, t, steps, force=False):
        now = time.perf_counter()
        if not force and now - self.last < self.every:
            return
        el = now - self.t0
        sps = steps / el if el > 0 else 0.0
        if self.last_sim is None or now <= self.last:
            rate = t / el if el > 0 else 0.0
        else:
            rate = (t - self.last_sim) / (now - self.last)
        eta = (self.end - t) / rate if rate > 0 else float("inf")
        self.last, self.last_sim = now, t
        frac = min(1.0, t / self.end) if self.end > 0 else 1.0
        if self.tty:
            bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
            self.stream.write(f"\r[{bar}] t = {t:.4f}/{self.end:g} s  {sps:6.1f} steps/s  ETA {eta:6.0f} s")
        else:
            self.stream.write(f"t = {t:.4f}/{self.end:g} s ({100 * frac:.0f} %), {steps} steps, {sps:.1f} steps/s, "
                              f"ETA {eta:.0f} s\n")
        self.stream.flush()

    def close(self):
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


CHECKPOINT = "checkpoint.npz"


class Runner:
    """The time loop of one run: steps the solver, keeps the records, writes every output
    atomically, checkpoints, and can be resumed from its checkpoint bitwise."""

    def __init__(self, case: Case, out: Path, *, end_time, frames_every, render, log, solver_factory=None,
                 checkpoint_every=None):
        from taichi_mps.core.solver import MPSSolver
        self.case, self.out, self.log = case, Path(out), log
        self.end_time, self.frames_every = float(end_time), float(frames_every)
        self.checkpoint_every = checkpoint_every
        self.t_start = time.perf_counter()
        self.solver = (solver_factory or MPSSolver)(case)
        self.counts = self.solver.counts()
        self._draw = None             # (path, snapshot) -> PNG frame, or None without frames
        if render and case.domain.dim == 3:
            from taichi_mps.render.frames3d import tank_renderer
            r3 = tank_renderer(case, self.solver.n)
            self._draw = lambda path, s: r3.save_png(path, s["x"], s["kind"], s["p"], s["active"], s["t"],
                                                     is_dam=s["is_dam"])
        elif render:
            from taichi_mps.render.frames import Renderer
            lo, hi = case.tank_box()
            l0 = case.domain.l0
            m = case.wall_thickness + l0
            r2 = Renderer((lo[0] - m, lo[1] - m), (hi[0] + m, hi[1] + m), case.output.pressure_min,
                          case.output.pressure_max, 0.6 * l0, self.solver.n, case.output.image_width)
            self._draw = lambda path, s: r2.save_png(path, s["x"], s["kind"], s["is_dam"], s["p"], s["active"],
                                                     s["t"])
        self.probes = list(case.probes)
        self.rec_t, self.rec_pp, self.rec_pd, self.rec_nd, self.rec_fx = [], [], [], [], []
        self.stats_rows, self.cg_iters = [], []
        self.not_converged = 0
        self.frame, self.next_frame = 0, 0.0
        self.frame_times = []
        self.rec_front = []             # (t, surge front x, residual height at x = 0) at every output
        self.next_checkpoint = checkpoint_every if checkpoint_every else math.inf
        self.wall_before = 0.0          # wall time of earlier sessions of this run (resume)
        self.loop_steps_before = 0
        self.loop_time_before = 0.0
        self.status, self.message = "completed", ""
        self.stop_requested = False
        # time.stop_after_arrival: the run ends that long after the first probe is reached
        self.stop_after = case.time.stop_after_arrival if case.probes else 0.0
        self.arrived = math.nan

    # ---------------------------------------------------------------- state
    def checkpoint(self):
        s = self.solver
        meta = dict(t=s.t, dt=s.dt, steps=s.steps, frame=self.frame, next_frame=self.next_frame,
                    frame_times=self.frame_times,
                    not_converged=self.not_converged, end_time=self.end_time, frames_every=self.frames_every,
                    wall=self.wall_before + (time.perf_counter() - self.t_start),
                    loop_steps=self.loop_steps_before + (s.steps - self.steps_at_start),
                    loop_time=self.loop_time_before + (time.perf_counter() - self.t_loop),
                    render=self._draw is not None, checkpoint_every=self.checkpoint_every or 0.0,
                    arrived=None if math.isnan(self.arrived) else self.arrived)
        n_pr = max(1, len(self.probes))
        atomic_savez(self.out / CHECKPOINT, meta=np.array(json.dumps(meta)),
                     x=s.x.to_numpy(), v=s.v.to_numpy(), p=s.p.to_numpy(), active=s.active.to_numpy(),
                     div_left=s.div_left.to_numpy(), p_th=s.p_th.to_numpy(), p_visc=s.p_visc.to_numpy(),
                     was_free=s.was_free.to_numpy(), div_carry=s.div_carry.to_numpy(),
                     stats=s.stats.to_numpy(), order=s.order.to_numpy(), **s.neighbour_state(),
                     rec_t=np.array(self.rec_t, float),
                     rec_pp=np.array(self.rec_pp, float).reshape(-1, n_pr)[:, :len(self.probes)],
                     rec_pd=np.array(self.rec_pd, float).reshape(-1, n_pr)[:, :len(self.probes)],
                     rec_nd=np.array(self.rec_nd, float), rec_fx=np.array(self.rec_fx, float),
                     rec_front=np.array(self.rec_front, float).reshape(-1, 3),
                     stats_rows=np.array(self.stats_rows, float).reshape(-1, len(STATS_COLUMNS)),
                     cg_iters=np.array(self.cg_iters, np.int64))
        self.write_tables(final=False)

    def restore(self):
        z = np.load(self.out / CHECKPOINT)
        meta = json.loads(str(z["meta"]))
        s = self.solver
        s.x.from_numpy(z["x"].astype(s.np_real))
        s.v.from_numpy(z["v"].astype(s.np_real))
        s.p.from_numpy(z["p"].astype(s.np_real))
        s.active.from_numpy(z["active"])
        if "div_left" in z:
            s.div_left.from_numpy(z["div_left"].astype(s.np_real))
        if "p_th" in z:
            s.p_th.from_numpy(z["p_th"].astype(s.np_real))
        if "p_visc" in z and z["p_visc"].shape == s.p_visc.shape:
            s.p_visc.from_numpy(z["p_visc"].astype(s.np_real))
        if "was_free" in z and z["was_free"].shape == s.was_free.shape:
            s.was_free.from_numpy(z["was_free"])
            s.div_carry.from_numpy(z["div_carry"].astype(s.np_real))
        s.stats.from_numpy(z["stats"])
        if "order" in z:
            s.order.from_numpy(z["order"])
        if "x_ref" in z:
            s.restore_neighbours(z["x_ref"], z["n_active_built"], z["list_valid"], z["stats"])
        s.t, s.dt, s.steps = float(meta["t"]), float(meta["dt"]), int(meta["steps"])
        self.frame, self.next_frame = int(meta["frame"]), float(meta["next_frame"])
        self.frame_times = [float(t) for t in meta["frame_times"]]
        self.not_converged = int(meta["not_converged"])
        self.arrived = math.nan if meta.get("arrived") is None else float(meta["arrived"])
        self.wall_before = float(meta["wall"])
        self.loop_steps_before, self.loop_time_before = int(meta["loop_steps"]), float(meta["loop_time"])
        self.rec_t = list(z["rec_t"])
        self.rec_pp = [row for row in z["rec_pp"]] if len(self.probes) else []
        self.rec_pd = [row for row in z["rec_pd"]] if len(self.probes) else []
        self.rec_nd, self.rec_fx = list(z["rec_nd"]), list(z["rec_fx"])
        if "rec_front" in z:
            self.rec_front = [tuple(r) for r in z["rec_front"]]
        self.stats_rows = [tuple(r) for r in z["stats_rows"]]
        if self.stats_rows:
            s.nd_mean0 = float(self.stats_rows[0][STATS_COLUMNS.index("nd_mean")])
        self.cg_iters = [int(c) for c in z["cg_iters"]]
        if self.checkpoint_every:
            self.next_checkpoint = s.t + self.checkpoint_every
        return meta

    # ---------------------------------------------------------------- outputs
    def write_frame(self):
        snap = self.solver.snapshot()
        name = f"{self.frame:06d}"
        atomic_savez(self.out / "snapshots" / f"{name}.npz", t=snap["t"], x=snap["x"], v=snap["v"], p=snap["p"],
                     kind=snap["kind"], active=snap["active"], is_dam=snap["is_dam"])
        if self._draw is not None:
            tmp = self.out / "frames" / f"{name}.tmp.png"
            self._draw(tmp, snap)
            os.replace(tmp, self.out / "frames" / f"{name}.png")
        self.frame_times.append(float(snap["t"]))
        self.rec_front.append((float(snap["t"]), surge_front(snap, self.case.domain.l0, self.solver.const.re_n),
                               residual_height(snap, self.case.domain.l0)))
        if self.case.output.vtk:
            from taichi_mps.io.vtk import write_pvd, write_vtu
            (self.out / "vtk").mkdir(exist_ok=True)
            write_vtu(self.out / "vtk" / f"{name}.vtu", snap)
            write_pvd(self.out / "vtk" / "particles.pvd",
                      [(t, f"{k:06d}.vtu") for k, t in enumerate(self.frame_times)])
        self.frame += 1
        self.next_frame += self.frames_every
        self.write_tables(final=False)      # the CSVs so far: a run killed later keeps its history

    def write_tables(self, final):
        case, l0, D = self.case, self.case.domain.l0, self.case.domain.dim
        rows = [[f"{r[0]:.7g}", f"{r[1]:.6g}", f"{r[2]:.6g}", int(r[3]), f"{r[4]:.4e}", int(r[5]), int(r[6]),
                 int(r[7]), int(r[8]), f"{r[9]:.6g}", f"{r[10]:.6g}"] for r in self.stats_rows]
        atomic_write_text(self.out / "stats.csv", csv_text(STATS_COLUMNS, rows))
        t_arr = np.array(self.rec_t, float)
        summary = self.summary_dict(final)
        atomic_write_text(self.out / "front.csv", csv_text(
            ["t", "front_x", "residual_height"],
            [[f"{t:.7g}", f"{x:.6g}", f"{h:.6g}"] for t, x, h in self.rec_front]))
        if self.probes and len(t_arr):
            pp, pd = np.array(self.rec_pp), np.array(self.rec_pd)
            filt = np.stack([moving_average_t(t_arr, pp[:, k], case.output.probe_filter)
                             for k in range(len(self.probes))], axis=1)
            head = ["t"] + [c for p in self.probes for c in (f"{p.name}_raw", f"{p.name}_filtered")]
            body = [[f"{t_arr[i]:.7g}"] + [f"{v:.6g}" for k in range(len(self.probes))
                                           for v in (pp[i, k], filt[i, k])] for i in range(len(t_arr))]
            atomic_write_text(self.out / "probes.csv", csv_text(head, body))
            for k, p in enumerate(self.probes):
                ip = int(np.argmax(filt[:, k]))
                arr = arrival_time(t_arr, pd[:, k], case.arrival_distance)
                first, t_first = first_impact(t_arr, filt[:, k], arr)
                summary["probes"][p.name] = dict(arrival_time=arr, peak_filtered=float(filt[ip, k]),
                                                 peak_time=float(t_arr[ip]), first_peak_filtered=first,
                                                 first_peak_time=t_first)
        if case.dam is not None and len(t_arr):
            vdown = np.array(self.rec_nd) * l0 ** D
            q = centred_difference(t_arr, vdown, case.output.discharge_window)
            qf = np.array(self.rec_fx)
            body = [[f"{t_arr[i]:.7g}", f"{q[i]:.6g}", f"{vdown[i]:.6g}", f"{qf[i]:.6g}"] for i in range(len(t_arr))]
            atomic_write_text(self.out / "discharge.csv", csv_text(["t", "Q", "V_down", "Q_flux"], body))
            v_flux = float(np.sum(qf * np.diff(np.concatenate([[0.0], t_arr]))))
            summary["discharge"] = dict(volume_down_end=float(vdown[-1]), volume_flux_integral=v_flux,
                                        volume_total=self.counts["n_fluid"] * l0 ** D)
        atomic_write_text(self.out / "summary.json", json.dumps(nan_to_null(summary), indent=2, default=_json_default,
                                                                allow_nan=False))
        return summary

    def summary_dict(self, final):
        s, c = self.solver, self.counts
        wall = self.wall_before + (time.perf_counter() - self.t_start)
        loop = self.loop_time_before + (time.perf_counter() - self.t_loop)
        loop_steps = self.loop_steps_before + (s.steps - self.steps_at_start)
        last = self.stats_rows[-1] if self.stats_rows else None
        return dict(case=self.case.name, status=self.status if final else "running", message=self.message,
                    t_end=s.t, steps=s.steps, wall_time_s=wall, loop_time_s=loop,
                    steps_per_s=loop_steps / loop if loop > 0 else 0.0,
                    n_fluid=c["n_fluid"], n_total=c["n_total"], n_wall=c["n_wall"], n_dummy=c["n_dummy"],
                    n_dam=c["n_dam"], n_fluid_active_end=int(last[7]) if last else c["n_fluid"],
                    n_escaped=int(last[8]) if last else 0,
                    cg_iters_mean=float(np.mean(self.cg_iters)) if self.cg_iters else 0.0,
                    cg_iters_max=int(np.max(self.cg_iters)) if self.cg_iters else 0,
                    cg_not_converged=self.not_converged, stages=s.stage_names, probes={})

    # ---------------------------------------------------------------- the loop
    def _on_sigint(self, signum, frame):
        self.stop_requested = True

    def loop(self, first_frame=True):
        import signal
        from taichi_mps.core.solver import SimulationError
        case, solver = self.case, self.solver
        self.t_loop = time.perf_counter()
        self.steps_at_start = solver.steps
        prog = Progress(self.end_time)
        old = None
        try:
            old = signal.signal(signal.SIGINT, self._on_sigint)
        except ValueError:              # not the main thread (e.g. a Dask worker thread)
            old = None
        try:
            if first_frame:
                self.write_frame()
            n_steps = int(math.ceil(self.end_time / case.time.dt - 1e-9))
            while solver.t < self.end_time - 1e-12 and solver.steps < 100 * n_steps:
                o = solver.step()
                self.stats_rows.append((o["t"], o["dt"], o["courant"], o["cg_iters"], o["cg_residual"],
                                        int(o["cg_converged"]), o["n_surface"], o["n_fluid_active"],
                                        o["n_escaped"], o["p_abs_max"], o["nd_mean"]))
                self.cg_iters.append(o["cg_iters"])
                self.not_converged += 0 if o["cg_converged"] else 1
                self.rec_t.append(o["t"])
                if self.probes:
                    self.rec_pp.append(o["probe_p"])
                    self.rec_pd.append(o["probe_dmin"])
                if case.dam is not None:
                    self.rec_nd.append(o["n_down"])
                    self.rec_fx.append(o["flux"])
                solver.adapt_dt(o)
                if self.stop_after > 0:
                    if math.isnan(self.arrived) and o["probe_dmin"][0] <= case.arrival_distance:
                        self.arrived = solver.t
                    if solver.t >= self.arrived + self.stop_after - 1e-12:
                        self.message = f"ended {self.stop_after:g} s after the arrival at {self.probes[0].name}"
                        if solver.t >= self.next_frame - 1e-9:
                            self.write_frame()
                        break
                if solver.t >= self.next_frame - 1e-9:
                    self.write_frame()
                if solver.t >= self.next_checkpoint - 1e-12:
                    self.checkpoint()
                    self.next_checkpoint += self.checkpoint_every
                prog.update(solver.t, solver.steps)
                if self.stop_requested:
                    self.checkpoint()
                    self.status, self.message = "interrupted", f"interrupted at t = {solver.t:.6g} s; resume it with: taichi-mps resume {self.out}"
                    break
        except SimulationError as e:
            self.status, self.message = "failed", str(e)
        finally:
            if old is not None:
                signal.signal(signal.SIGINT, old)
            prog.update(solver.t, solver.steps, force=True)
            prog.close()
        return self.write_tables(final=True)


def _announce(r, log):
    c = r.counts
    log(f"particles: {c['n_total']} ({c['n_fluid']} fluid, {c['n_wall']} wall, "
        f"{c['n_dummy']} dummy, of which {c['n_dam']} dam)")
    log("stages: " + " -> ".join(f"{k} ({w})" for k, w in r.solver.stage_work.items()))


def run_case(case: Case, out: Path, *, end_time=None, frames_every=None, force=False,
             log=print, render=True, solver_factory=None, checkpoint_every=None):
    """Run ``case`` to ``end_time`` writing every output into ``out``. Returns the summary dict."""
    out = Path(out)
    prepare_out_dir(out, force)
    for stale in (out / CHECKPOINT,):
        if stale.exists():
            stale.unlink()
    end_time = case.time.end_time if end_time is None else float(end_time)
    frames_every = case.output.frames_every if frames_every is None else float(frames_every)
    atomic_write_text(out / "case.toml", case_to_toml(case))
    r = Runner(case, out, end_time=end_time, frames_every=frames_every, render=render, log=log,
               solver_factory=solver_factory, checkpoint_every=checkpoint_every)
    _announce(r, log)
    return r.loop(first_frame=True)


def resume_run(out: Path, *, end_time=None, log=print, render=None, checkpoint_every=None):
    """Continue the run in ``out`` from its checkpoint (dam motion, probe filters and every output
    included). Raises FileNotFoundError when there is no checkpoint."""
    from taichi_mps.case import load_case
    out = Path(out)
    if not (out / CHECKPOINT).is_file():
        raise FileNotFoundError(f"{out}: no {CHECKPOINT} to resume from (run with --checkpoint-every S)")
    n = remove_stale_temporaries(out)
    if n:
        log(f"removed {n} temporary file(s) left by the interrupted run")
    output_subdirs(out)
    case = load_case(out / "case.toml")
    meta = json.loads(str(np.load(out / CHECKPOINT)["meta"]))
    end_time = float(meta["end_time"]) if end_time is None else float(end_time)
    render = bool(meta["render"]) if render is None else render
    if checkpoint_every is None:
        checkpoint_every = float(meta["checkpoint_every"]) or None
    r = Runner(case, out, end_time=end_time, frames_every=float(meta["frames_every"]), render=render, log=log,
               checkpoint_every=checkpoint_every)
    r.restore()
    _announce(r, log)
    log(f"resuming at t = {r.solver.t:.6g} s (step {r.solver.steps})")
    return r.loop(first_frame=False)


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    raise TypeError(o)
