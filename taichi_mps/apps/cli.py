"""Command line: ``taichi-mps run|bench``."""
import argparse
import sys
from pathlib import Path

from taichi_mps.core.backend import ARCHS, BackendError, fit_case, init_taichi
from taichi_mps.case import CaseError, load_case, parse_overrides
from taichi_mps.io.files import refuse_overwrite


def _positive(kind):
    def conv(s):
        try:
            v = kind(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{s!r}: expected a number") from None
        if v <= 0:
            raise argparse.ArgumentTypeError(f"{s!r}: expected a value > 0")
        return v
    return conv


def build_parser():
    p = argparse.ArgumentParser(prog="taichi-mps", description="MPS particle fluid solver on Taichi")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="run a case and write its outputs")
    r.add_argument("case", help="case file (TOML)")
    r.add_argument("--out", required=True, help="output directory (must be empty unless --force)")
    r.add_argument("--arch", default="cpu", choices=sorted(ARCHS), help="Taichi backend")
    r.add_argument("--threads", type=_positive(int), default=None, help="CPU threads")
    r.add_argument("--end-time", type=_positive(float), default=None, help="simulated time [s]")
    r.add_argument("--frames-every", type=_positive(float), default=None, help="time between frames [s]")
    r.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE",
                   help="override a case value (TOML syntax), e.g. --set dam.T=0.3")
    r.add_argument("--force", action="store_true", help="overwrite a non-empty output directory")
    r.add_argument("--no-frames", action="store_true", help="write no PNG frames")
    r.add_argument("--checkpoint-every", type=_positive(float), default=None, metavar="S",
                   help="write a checkpoint every S seconds of simulated time (resume with 'taichi-mps resume')")

    rs = sub.add_parser("resume", help="continue a run from its checkpoint")
    rs.add_argument("dir", help="run directory with checkpoint.npz")
    rs.add_argument("--arch", default="cpu", choices=sorted(ARCHS),
                    help="Taichi backend (the same as the run's for a bitwise continuation)")
    rs.add_argument("--threads", type=_positive(int), default=None, help="CPU threads")
    rs.add_argument("--end-time", type=_positive(float), default=None,
                    help="new end time [s] (default: the run's own end time)")
    rs.add_argument("--checkpoint-every", type=_positive(float), default=None, metavar="S",
                    help="write a checkpoint every S seconds of simulated time from here on")

    b = sub.add_parser("bench", help="time steps without output (or the benchmark suite: --suite)")
    b.add_argument("case", nargs="?", default=None, help="case file (not with --suite)")
    b.add_argument("--suite", action="store_true",
                   help="run the benchmark suite (2D l0 = 0.002, 0.001 and 0.0005, 3D), each configuration in its own process")
    b.add_argument("--roofline", action="store_true",
                   help="with a case: instead of the timing report, the machine's copy bandwidth and the "
                        "bandwidth each stage reaches against it")
    b.add_argument("--cases", default="cases", help="with --suite: the directory of the case files (default cases)")
    b.add_argument("--only", action="append", default=None, metavar="NAME", help="with --suite: only this entry")
    b.add_argument("--steps", type=_positive(int), default=1100, help="last measured step (default 1100)")
    b.add_argument("--warmup", type=int, default=100, help="steps before measuring (default 100)")
    b.add_argument("--threads", type=_positive(int), default=None, help="CPU threads")
    b.add_argument("--arch", default="cpu", choices=sorted(ARCHS), help="Taichi backend")
    b.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE", help="override a case value")
    b.add_argument("--json", default=None, help="write the results as JSON to this file (a new file unless --force)")
    b.add_argument("--force", action="store_true", help="overwrite an existing --json file")
    mm = sub.add_parser("memory", help="bytes per particle and the largest scene that fits, from the field layout")
    mm.add_argument("case")
    mm.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE")
    w = sub.add_parser("sweep", help="run a case for each value of one or more parameters")
    w.add_argument("case")
    w.add_argument("--param", action="append", required=True, metavar="TABLE.KEY=V1,V2,...",
                   help="values to sweep (several --param give every combination)")
    w.add_argument("--out", required=True, help="sweep directory (one run directory per value)")
    w.add_argument("--workers", type=_positive(int), default=1, help="local processes at once (default 1)")
    w.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="submit the runs to this Dask distributed scheduler instead (tcp://host:8786)")
    w.add_argument("--threads", type=_positive(int), default=1, help="CPU threads per run (default 1)")
    w.add_argument("--arch", default="cpu", choices=sorted(ARCHS))
    w.add_argument("--end-time", type=_positive(float), default=None)
    w.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE",
                   help="a fixed override applied to every run")
    w.add_argument("--no-frames", action="store_true")
    w.add_argument("--checkpoint-every", type=_positive(float), default=None, metavar="S",
                   help="checkpoint each run every S simulated seconds; a rerun of the sweep resumes them")

    en = sub.add_parser("ensemble", help="run jittered copies of a case (round-off ensembles) and tabulate "
                                         "each member's arrival and first impact peak")
    en.add_argument("case")
    en.add_argument("--members", type=_positive(int), default=None,
                    help="members per withdrawal time (needed unless --tabulate)")
    en.add_argument("--param", default=None, metavar="dam.T=V1,V2,...", help="withdrawal times to run")
    en.add_argument("--out", required=True, help="ensemble directory: one run per member, ensemble.csv, ENSEMBLE.md")
    en.add_argument("--jitter", type=_positive(float), default=1e-6,
                    help="initial position jitter in l0 (water.jitter; default 1e-6)")
    en.add_argument("--probe", default=None, help="the probe whose arrival and first peak are tabulated "
                                                  "(default the case's first)")
    en.add_argument("--workers", type=_positive(int), default=1, help="local processes at once (default 1)")
    en.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="submit the runs to this Dask distributed scheduler instead (tcp://host:8786)")
    en.add_argument("--threads", type=_positive(int), default=1, help="CPU threads per run (default 1)")
    en.add_argument("--arch", default="cpu", choices=sorted(ARCHS))
    en.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE",
                    help="a fixed override for every member (e.g. time.stop_after_arrival=0.3)")
    en.add_argument("--checkpoint-every", type=_positive(float), default=None, metavar="S",
                    help="checkpoint each member every S simulated seconds; a rerun resumes them")
    en.add_argument("--tabulate", action="store_true",
                    help="run nothing: write ensemble.csv and ENSEMBLE.md from the members already in --out "
                         "(completed ones count; one still running or stopped is listed with its status)")

    st = sub.add_parser("study", help="studies: accuracy (error against run time), equivalence (settings "
                                      "against an f64, tol 1e-10 reference), stability (stiff and extreme cases), "
                                      "scales (dam breaks of many sizes, judged on their pressure)")
    st.add_argument("which", choices=["accuracy", "equivalence", "stability", "scales"],
                    help="accuracy: error against run time; equivalence: settings against the reference; "
                         "stability: stiff and extreme cases; scales: dam breaks of many sizes and resolutions, "
                         "judged on their pressure's bounds and noise")
    st.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE",
                    help="scales: a case override applied to every run (e.g. a model option)")
    st.add_argument("--only", action="append", default=None, metavar="NAME",
                    help="scales: only this configuration (e.g. H0.3_LH2_res50); may be repeated")
    st.add_argument("--out", required=True, help="where the table, plot and notes go (e.g. renders/accuracy)")
    st.add_argument("--runs", default=None, help="where each configuration's result goes, resumable "
                                                 "(default runs/accuracy or runs/equivalence)")
    st.add_argument("--workers", type=_positive(int), default=2, help="configurations at once (default 2)")
    st.add_argument("--cases", default="cases", help="directory of the case files (default cases)")
    st.add_argument("--data", default=None,
                    help="directory of the validation tables (Martin & Moyce, Koshizuka & Oka)")
    rp = sub.add_parser("report", help="figures and tables of a gradual dam-break sweep")
    rp.add_argument("sweep_dir")
    rp.add_argument("--out", required=True, help="where the figures, summary.csv and REPORT.md go")
    rp.add_argument("--ensemble", default=None, metavar="DIR",
                    help="2D: a 'taichi-mps ensemble' directory; Fig. 8a/8b and their claims then use its means "
                         "and show its spread")
    rp.add_argument("--compare-2d", default="renders/gradual_dam_2d/summary.csv",
                    help="3D sweeps: the 2D report's summary.csv to compare arrival and first impact with "
                         "(default renders/gradual_dam_2d/summary.csv)")
    rp.add_argument("--force", action="store_true", help="overwrite a non-empty output directory")
    return p


def _finish(s, out=None):
    print(f"{s['status']}: {s['steps']} steps to t = {s['t_end']:.4f} s in {s['wall_time_s']:.1f} s "
          f"({s['steps_per_s']:.1f} steps/s), mean CG iterations {s['cg_iters_mean']:.1f}")
    for name, pr in s["probes"].items():
        print(f"  probe {name}: arrival {pr['arrival_time']:.4f} s, peak {pr['peak_filtered']:.1f} Pa "
              f"at {pr['peak_time']:.4f} s")
    if out is not None:
        print(f"outputs in {out}")
    if s["status"] == "interrupted":
        print(f"interrupted: {s['message']}", file=sys.stderr)
        return 130
    if s["status"] != "completed":
        print(f"error: {s['message']}", file=sys.stderr)
        return 1
    return 0


def start_backend(arch, threads, case):
    """Start Taichi on ``arch`` for ``case``; returns the case as it runs there (f32 where the
    backend has no f64) and logs the backend and precision."""
    init_taichi(arch, threads, case.solver.precision)
    case = fit_case(case)
    print(f"backend: {arch}, {case.solver.precision}")
    return case


def console(argv=None):
    """The command line's entry point: ``main``'s exit code as the process's. After a backend that
    could not start (code 3) the process ends without Python's exit hooks: Taichi's would tear down
    (and write the compile cache of) a runtime that never started, which can crash the process
    after the error was printed."""
    code = main(argv)
    if code == 3:
        import os
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(3)
    sys.exit(code)


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        if args.command == "resume":
            from taichi_mps.case import load_case as _load
            out = Path(args.dir)
            from taichi_mps.io.files import load_summary
            done = load_summary(out / "summary.json") if (out / "summary.json").is_file() else {}
            if done.get("status") == "completed" and (args.end_time is None or args.end_time <= done["t_end"] + 1e-12):
                print(f"{out}: the run is finished (t = {done['t_end']:.6g} s); nothing to resume "
                      f"(give --end-time to run it further)")
                return 0
            if not (out / "checkpoint.npz").is_file():
                print(f"error: {out}: no checkpoint.npz to resume from (run with --checkpoint-every S)",
                      file=sys.stderr)
                return 2
            case = _load(out / "case.toml")
            if start_backend(args.arch, args.threads, case).solver.precision != case.solver.precision:
                # a resumed run equals the uninterrupted one bit for bit: not in another precision
                raise BackendError(f"cannot resume a {case.solver.precision} run on {args.arch} in f32; "
                                   f"resume it on a backend with f64 (e.g. --arch cpu)")
            from taichi_mps.apps.runner import resume_run
            return _finish(resume_run(out, end_time=args.end_time, checkpoint_every=args.checkpoint_every), out)
        if args.command == "study" and args.which == "scales":
            from taichi_mps.apps.scales import configurations, config_name, run_scales
            names = {config_name(*c) for c in configurations()}
            for n in args.only or ():
                if n not in names:
                    print(f"error: --only {n}: not a configuration; expected one of {', '.join(sorted(names))}",
                          file=sys.stderr)
                    return 2
            for sv in args.set:       # validated against the schema before anything runs
                load_case(Path(args.cases) / "dam_break_2d.toml", parse_overrides([sv]))
            run_scales(args.runs or "runs/scales", args.out, workers=args.workers, sets=args.set, only=args.only,
                       log=lambda m: print(m, file=sys.stderr, flush=True))
            print(f"scale matrix written to {args.out}")
            return 0
        if args.command == "study" and args.which == "stability":
            from taichi_mps.apps.study import run_stability
            run_stability(args.cases, args.runs or "runs/stability", args.out, workers=args.workers,
                          log=lambda m: print(m, file=sys.stderr, flush=True))
            print(f"stability study written to {args.out}")
            return 0
        if args.command == "study" and args.which == "equivalence":
            from taichi_mps.apps.study import run_equivalence
            if not (Path(args.cases) / "gradual_dam_2d.toml").is_file():
                print(f"error: --cases {args.cases}: no gradual_dam_2d.toml there", file=sys.stderr)
                return 2
            run_equivalence(args.cases, args.runs or "runs/equivalence", args.out, workers=args.workers,
                            log=lambda m: print(m, file=sys.stderr, flush=True))
            print(f"equivalence written to {args.out}")
            return 0
        if args.command == "study":
            from taichi_mps.apps.study import SCENES, run_accuracy
            for f in SCENES.values():
                if not (Path(args.cases) / f).is_file():
                    print(f"error: --cases {args.cases}: no {f} there", file=sys.stderr)
                    return 2
            from taichi_mps.analysis.measures import DATA
            args.data = args.data or str(DATA)
            if not (Path(args.data) / "martin_moyce_1952_n2_2.csv").is_file():
                print(f"error: --data {args.data}: no martin_moyce_1952_n2_2.csv there", file=sys.stderr)
                return 2
            run_accuracy(args.cases, args.data, args.runs or "runs/accuracy", args.out, workers=args.workers,
                         log=lambda m: print(m, file=sys.stderr, flush=True))
            print(f"accuracy study written to {args.out}")
            return 0
        if args.command == "report":
            from taichi_mps.analysis.report import load_ensemble, load_sweep, make_report
            refuse_overwrite(args.out, args.force, directory=True)
            try:
                runs = load_sweep(Path(args.sweep_dir))
                if args.ensemble:
                    load_ensemble(Path(args.ensemble))
            except FileNotFoundError as e:
                print(f"error: {e}", file=sys.stderr)
                return 2
            if runs[0].case.domain.dim == 3:
                from taichi_mps.analysis.report3d import make_report_3d
                init_taichi("cpu", None, "f32")
                make_report_3d(Path(args.sweep_dir), Path(args.out), args.compare_2d)
            else:
                make_report(Path(args.sweep_dir), Path(args.out),
                            Path(args.ensemble) if args.ensemble else None)
            print(f"report written to {args.out}")
            return 0
        if args.command == "bench" and args.json:
            refuse_overwrite(args.json, args.force, directory=False)
            if args.suite:                  # the suite's table goes beside its JSON
                refuse_overwrite(Path(args.json).with_suffix(".md"), args.force, directory=False)
        if args.command == "bench" and args.suite:
            if args.case is not None:
                print("error: bench --suite takes no case file", file=sys.stderr)
                return 2
            if args.roofline:
                print("error: bench --roofline takes a case file, not --suite", file=sys.stderr)
                return 2
            from taichi_mps.apps.bench import SUITE, run_suite, suite_table
            names = [s[0] for s in SUITE]
            for n in args.only or []:
                if n not in names:
                    print(f"error: --only {n!r}: expected one of {', '.join(names)}", file=sys.stderr)
                    return 2
            for s in SUITE:
                if not (Path(args.cases) / s[1]).is_file():
                    print(f"error: --cases {args.cases}: no {s[1]} there", file=sys.stderr)
                    return 2
            res = run_suite(args.cases, arch=args.arch, out_json=args.json, only=args.only,
                            log=lambda m: print(m, file=sys.stderr, flush=True))
            print(suite_table(res))
            return 0
        if args.command == "bench" and args.case is None:
            print("error: bench needs a case file (or --suite)", file=sys.stderr)
            return 2
        case = load_case(args.case, parse_overrides(args.set))
        if args.command == "memory":
            init_taichi("cpu", None, case.solver.precision)
            from taichi_mps.core.memory import format_report, memory_report
            from taichi_mps.core.solver import MPSSolver
            print(format_report(case, memory_report(MPSSolver(case))))
            return 0
        if args.command == "ensemble":
            from taichi_mps.apps.ensemble import run_ensemble, summarise, tabulate_ensemble
            from taichi_mps.apps.sweep import parse_params
            Ts = ()
            if args.param:
                (key, vals), = parse_params([args.param])
                if key != "dam.T":
                    print(f"error: --param {args.param}: expected dam.T=V1,V2,...", file=sys.stderr)
                    return 2
                Ts = vals
            if args.members is None and not args.tabulate:
                print("error: ensemble: --members N is needed (or --tabulate, to tabulate the members already run)",
                      file=sys.stderr)
                return 2
            if args.tabulate and (args.members is not None or args.param):
                print("error: ensemble --tabulate runs nothing, so --members and --param have no meaning with it: "
                      "drop them (it tabulates every member already in --out)", file=sys.stderr)
                return 2
            if args.tabulate:
                rows = tabulate_ensemble(args.case, Path(args.out), probe=args.probe, fixed=args.set)
            else:
                rows = run_ensemble(args.case, args.members, Path(args.out), T_values=Ts, jitter=args.jitter,
                                    probe=args.probe, fixed=args.set, workers=args.workers, scheduler=args.scheduler,
                                    threads=args.threads, arch=args.arch, checkpoint_every=args.checkpoint_every,
                                    log=lambda m: print(m, file=sys.stderr, flush=True))
            for srow in summarise(rows):
                print(f"T = {srow['T']}: {srow['members']} members, arrival {srow['arrival_mean']:.4f} s "
                      f"(cv {100 * srow['arrival_cv']:.2f} %, 90 % interval {100 * srow['arrival_cv_lo']:.2f}"
                      f"-{100 * srow['arrival_cv_hi']:.2f} %), first peak {srow['peak_mean']:.0f} Pa "
                      f"(cv {100 * srow['peak_cv']:.1f} %, {100 * srow['peak_cv_lo']:.1f}-{100 * srow['peak_cv_hi']:.1f} %)")
            print(f"ensemble written to {args.out}")
            if args.tabulate:
                return 0
            return 0 if all(r["status"] == "completed" for r in rows) else 1
        if args.command == "sweep":
            from taichi_mps.apps.sweep import parse_params, sweep
            res = sweep(args.case, parse_params(args.param), Path(args.out), workers=args.workers,
                        scheduler=args.scheduler, threads=args.threads, arch=args.arch,
                        end_time=args.end_time, no_frames=args.no_frames, fixed=args.set,
                        checkpoint_every=args.checkpoint_every)
            bad = [r for r in res if r["status"] != "completed"]
            print(f"sweep: {len(res) - len(bad)} of {len(res)} runs completed")
            for r in bad:
                print(f"  failed {r['name']}: {r.get('error', '')}", file=sys.stderr)
            return 1 if bad else 0
        if args.command == "run":
            out = Path(args.out)
            refuse_overwrite(out, args.force, directory=True)
            case = start_backend(args.arch, args.threads, case)
            from taichi_mps.apps.runner import run_case
            return _finish(run_case(case, out, end_time=args.end_time, frames_every=args.frames_every,
                                    force=args.force, render=not args.no_frames,
                                    checkpoint_every=args.checkpoint_every), out)
        if args.command == "bench":
            case = start_backend(args.arch, args.threads, case)
            if args.roofline:
                from taichi_mps.apps.roofline import print_roofline, roofline
                res = roofline(case, steps=args.steps, warmup=args.warmup, threads=args.threads)
                print_roofline(res)
            else:
                from taichi_mps.apps.bench import bench, print_bench
                res = bench(case, steps=args.steps, warmup=args.warmup, threads=args.threads)
                print_bench(res)
            if args.json:
                import json
                from taichi_mps.io.files import atomic_write_text
                atomic_write_text(Path(args.json), json.dumps(res, indent=2))
            return 0
    except CaseError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except BackendError as e:
        print(f"error: {e}", file=sys.stderr)
        return 3
    except Exception as e:  # noqa: BLE001 - runner refusals are user errors, not crashes
        from taichi_mps.io.files import OutputExistsError
        if isinstance(e, OutputExistsError):
            print(f"error: {e}", file=sys.stderr)
            return 2
        raise
    return 0


if __name__ == "__main__":
    sys.exit(main())
