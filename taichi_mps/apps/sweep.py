"""Parameter sweeps: one ``taichi-mps run`` process per parameter value.

Each run is its own process (Taichi is initialised once per process) writing its own run
directory exactly as ``taichi-mps run`` does. A run that fails is reported with its error while
the others go on; running the sweep again skips the runs that finished and resumes those
that stopped with a checkpoint (``--checkpoint-every``). Runs go to local
processes by default, or to an existing Dask distributed cluster (``--scheduler ADDRESS``).
"""
import itertools
import json
import sys
import time
from pathlib import Path

from taichi_mps.case import CaseError, load_case
from taichi_mps.apps.jobs import each_completed, python_command, run_logged

LOG_TAIL = 2000


def parse_params(items):
    """``["dam.T=0,0.2", "fluid.nu=1e-6"]`` -> ``[("dam.T", ["0", "0.2"]), ...]`` (values kept as text)."""
    out = []
    for item in items:
        if "=" not in item:
            raise CaseError(f"--param {item!r}: expected TABLE.KEY=V1,V2,...")
        k, v = item.split("=", 1)
        k = k.strip()
        vals = [s.strip() for s in v.split(",") if s.strip()]
        if "." not in k or not vals:
            raise CaseError(f"--param {item!r}: expected TABLE.KEY=V1,V2,... with at least one value")
        out.append((k, vals))
    return out


def run_name(assign):
    """Directory name of one run: ``dam.T=0.2`` (several parameters joined by ``,``)."""
    return ",".join(f"{k}={v}" for k, v in assign)


def plan(case_path, params, out, fixed=()):
    """The runs of a sweep, each a dict with its name, overrides and directory; every combination
    is validated against the case schema before anything runs."""
    from taichi_mps.case import parse_overrides
    runs = []
    keys = [k for k, _ in params]
    for combo in itertools.product(*[vals for _, vals in params]):
        assign = list(zip(keys, combo))
        sets = list(fixed) + [f"{k}={v}" for k, v in assign]
        load_case(case_path, parse_overrides(sets))      # raises CaseError naming key and value
        name = run_name(assign)
        runs.append(dict(name=name, sets=sets, dir=str(Path(out) / name), values=dict(assign)))
    return runs


def is_finished(run_dir):
    s = Path(run_dir) / "summary.json"
    if not s.is_file():
        return False
    try:
        return json.loads(s.read_text()).get("status") == "completed"
    except (OSError, ValueError):
        return False


def case_difference(run_dir, spec):
    """None if the run directory's case.toml is the case this sweep member asks for, else a line
    naming the first setting that differs. The two are compared as loaded cases, so a case.toml
    written before a setting existed matches when that setting is at its default, and one that spells
    out a derived value (model.re_grad = 2.3 in 2D) matches the 0 that stands for it."""
    from taichi_mps.case import case_to_toml
    from taichi_mps.case import parse_overrides
    want = load_case(spec["case"], parse_overrides(spec["sets"]))     # raises CaseError if it does not load
    try:
        have = load_case(Path(run_dir) / "case.toml")
    except (OSError, CaseError) as e:
        return f"its case.toml does not load ({e})"
    have, want = have.resolved(), want.resolved()
    if have == want:
        return None
    a, b = case_to_toml(have).splitlines(), case_to_toml(want).splitlines()
    table = ""
    for x, y in zip(a, b):
        if x.startswith("["):
            table = x
        if x != y:
            return f"{table} {x.strip()!r} there, {y.strip()!r} asked for"
    return "a setting differs"


def run_one(spec):
    """Run one sweep member in a fresh process; never raises: returns a result dict."""
    run_dir = Path(spec["dir"])
    log_path = run_dir.parent / f"{run_dir.name}.log"
    py = spec.get("python") or sys.executable
    common = ["--threads", str(spec.get("threads", 1)), "--arch", spec.get("arch", "cpu")]
    if spec.get("end_time") is not None:
        common += ["--end-time", str(spec["end_time"])]
    if spec.get("checkpoint_every"):
        common += ["--checkpoint-every", str(spec["checkpoint_every"])]
    if (run_dir / "checkpoint.npz").is_file():
        try:
            diff = case_difference(run_dir, spec)
        except (OSError, CaseError) as e:
            diff, why = e, f"the sweep's case does not load: {e}"
        else:
            # never overwrite a checkpointed run of another case: the user moves it or picks another --out
            why = (f"{run_dir} holds a checkpoint of another case ({diff}); it is kept: move it away or choose "
                   f"another --out to start this run afresh")
        if diff is not None:
            return dict(name=spec["name"], values=spec["values"], dir=str(run_dir), returncode=2, wall_time_s=0.0,
                        status="failed", log=str(log_path), error=f"error: {why}")
        cmd = python_command("resume", run_dir, *common, python=py)    # continue an unfinished run
    else:
        cmd = python_command("run", spec["case"], "--out", run_dir, *common, python=py)
        if spec.get("no_frames"):
            cmd.append("--no-frames")
        for s in spec["sets"]:
            cmd += ["--set", s]
        if run_dir.exists() and any(run_dir.iterdir()):
            cmd.append("--force")           # a failed earlier attempt without a checkpoint
    t0 = time.perf_counter()
    rc = run_logged(cmd, log_path)
    wall = time.perf_counter() - t0
    tail = log_path.read_text()[-LOG_TAIL:]
    res = dict(name=spec["name"], values=spec["values"], dir=str(run_dir), returncode=rc, wall_time_s=wall,
               status="completed" if rc == 0 and is_finished(run_dir) else "failed", log=str(log_path))
    if res["status"] != "completed":
        lines = [ln for ln in tail.splitlines() if ln.strip()]
        err = [ln for ln in lines if ln.startswith("error:")]
        res["error"] = (err[-1] if err else (lines[-1] if lines else f"exit code {rc}"))
    return res


def sweep(case_path, params, out, *, workers=1, scheduler=None, threads=1, arch="cpu", end_time=None,
          no_frames=False, fixed=(), checkpoint_every=None, log=print):
    """Run every combination of ``params``; returns the list of result dicts (also in sweep.json)."""
    out = Path(out)
    runs = plan(case_path, params, out, fixed)
    out.mkdir(parents=True, exist_ok=True)
    todo, results = [], []
    for r in runs:       # nothing runs before this loop ends, so a refusal below comes before any work
        if is_finished(r["dir"]):
            diff = case_difference(r["dir"], dict(r, case=str(Path(case_path).resolve())))
            if diff is not None:
                # a finished run of another case (other settings, or older defaults) is neither reused nor overwritten
                raise CaseError(f"{r['dir']} holds a finished run of another case ({diff}); it is kept: move it "
                                f"away or choose another --out")
            log(f"skip {r['name']}: finished")
            results.append(dict(name=r["name"], values=r["values"], dir=r["dir"], status="completed",
                                returncode=0, skipped=True))
        else:
            todo.append(dict(r, case=str(Path(case_path).resolve()), threads=threads, arch=arch,
                             end_time=end_time, no_frames=no_frames, checkpoint_every=checkpoint_every))
    log(f"sweep: {len(runs)} runs, {len(todo)} to do, "
        + (f"on the Dask cluster at {scheduler}" if scheduler else f"{workers} local worker(s)"))

    def report(res):
        if res["status"] == "completed":
            log(f"done {res['name']} in {res['wall_time_s']:.0f} s")
        else:
            log(f"FAILED {res['name']}: {res.get('error', '')} (log: {res['log']})")
        results.append(res)
        _write_index(out, runs, results)

    t0 = time.perf_counter()
    if todo and scheduler:
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise CaseError("--scheduler needs Dask distributed: pip install 'taichi-mps[cluster]'") from None

    def lost(spec, e):
        return dict(name=spec["name"], values=spec["values"], dir=spec["dir"], status="failed",
                    returncode=-1, error=f"{type(e).__name__}: {e}", log="")

    for _, res in each_completed(run_one, todo, workers=workers, scheduler=scheduler,
                                 keys=[f"taichi-mps-{t['name']}" for t in todo], on_error=lost):
        report(res)
    _write_index(out, runs, results, wall=time.perf_counter() - t0)
    return sorted(results, key=lambda r: [x["name"] for x in runs].index(r["name"]))


def _write_index(out, runs, results, wall=None):
    order = [r["name"] for r in runs]
    res = sorted(results, key=lambda r: order.index(r["name"]))
    doc = dict(runs=res)
    if wall is not None:
        doc["wall_time_s"] = wall
    tmp = Path(out) / "sweep.json.tmp"
    tmp.write_text(json.dumps(doc, indent=2))
    tmp.replace(Path(out) / "sweep.json")
