"""The one job launcher: every command that runs other processes (sweep, ensemble, the studies and the
bench) starts them here, on local worker threads or on a Dask cluster."""
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path


def python_command(*args, python=None):
    """[python, -m, taichi_mps, *args]: a job is always a fresh process of this package."""
    return [python or sys.executable, "-m", "taichi_mps", *map(str, args)]


def _env(extra=None):
    env = dict(os.environ)
    env.setdefault("PYTHONUNBUFFERED", "1")       # a job's log follows it as it runs
    env.update(extra or {})
    return env


def run_logged(cmd, log_path, *, header=True, env=None) -> int:
    """Run cmd with its output (stdout and stderr) in log_path; returns its exit code."""
    with open(Path(log_path), "w") as log:
        if header:
            log.write(" ".join(map(str, cmd)) + "\n")
            log.flush()
        return subprocess.call(list(map(str, cmd)), stdout=log, stderr=subprocess.STDOUT, env=_env(env))


def run_captured(cmd, *, env=None):
    """Run cmd and capture its output (the bench, whose timings need a quiet parent)."""
    return subprocess.run(list(map(str, cmd)), capture_output=True, text=True, env=_env(env) if env is None else env)


def each_completed(work, items, *, workers=1, scheduler=None, keys=None, on_error=None):
    """Yield (item, work(item)) in the order the jobs finish.

    Local: `workers` threads, each waiting on its own process. With `scheduler` (an address or a
    distributed.Client), the items go to that Dask cluster; a job lost with its worker yields
    on_error(item, exception) instead of stopping the others."""
    items = list(items)
    if not items:
        return
    if scheduler is None:
        with ThreadPoolExecutor(max_workers=max(1, workers)) as ex:
            futs = {ex.submit(work, it): it for it in items}
            for f in as_completed(futs):
                yield futs[f], f.result()
        return
    from distributed import Client, as_completed as dask_completed
    client = scheduler if not isinstance(scheduler, str) else Client(scheduler)
    try:
        futs = client.map(work, items, pure=False, key=keys)
        index = {f.key: k for k, f in enumerate(futs)}
        for f in dask_completed(futs):
            it = items[index[f.key]]
            try:
                res = f.result()
            except Exception as e:  # noqa: BLE001 - a lost worker is a failed job, not a failed launch
                if on_error is None:
                    raise
                res = on_error(it, e)
            yield it, res
    finally:
        if isinstance(scheduler, str):
            client.close()
