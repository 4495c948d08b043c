"""Files of a run: atomic writes (a file is whole or absent), the run directory, summary.json as
strict JSON (NaN and inf as null) and CSV text."""
import csv
import io
import json
import math
import os
from pathlib import Path

import numpy as np


class OutputExistsError(RuntimeError):
    """The output directory is not empty and --force was not given."""


def refuse_overwrite(path, force: bool, directory: bool) -> None:
    """Stop before any work where writing ``path`` would lose what is there: a directory that holds
    files, or an existing file, unless ``force``; and always where ``path`` is of the other kind (a
    file where a directory is wanted, or a directory where a file is)."""
    path = Path(path)
    if not path.exists():
        return
    if path.is_dir() != directory:
        raise OutputExistsError(f"{path}: is {'a file' if directory else 'a directory'}; "
                                f"expected {'a directory' if directory else 'a file'}")
    if (any(path.iterdir()) if directory else True) and not force:
        raise OutputExistsError(f"{path}: {'directory is not empty' if directory else 'file exists'}; "
                                f"use --force to overwrite")


def prepare_out_dir(out: Path, force: bool) -> None:
    out = Path(out)
    refuse_overwrite(out, force, directory=True)
    if out.exists():
        for sub in ("snapshots", "frames", "vtk"):
            d = out / sub
            if d.is_dir():
                for f in d.iterdir():
                    f.unlink()
    out.mkdir(parents=True, exist_ok=True)
    output_subdirs(out)


def output_subdirs(out: Path) -> None:
    """The run directory's folders for snapshots and frames (a resumed run may have lost them: a
    checkpoint and its case copied into a fresh directory)."""
    (Path(out) / "snapshots").mkdir(exist_ok=True)
    (Path(out) / "frames").mkdir(exist_ok=True)


def atomic_write_text(path: Path, text: str) -> None:
    """Write to a temporary file in the same folder, then rename: the file is whole or absent."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def atomic_savez(path: Path, **arrays) -> None:
    path = Path(path)
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)


def remove_stale_temporaries(out: Path) -> int:
    """Delete temporary files left by a run that was killed while writing one."""
    n = 0
    for p in Path(out).rglob("*.tmp*"):
        if p.is_file():
            p.unlink()
            n += 1
    return n


def nan_to_null(o):
    """NaN and inf (e.g. the arrival at a probe never reached) as JSON null: summary.json is strict JSON."""
    if isinstance(o, dict):
        return {k: nan_to_null(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [nan_to_null(v) for v in o]
    if isinstance(o, (float, np.floating)) and not math.isfinite(float(o)):
        return None
    return o


def null_to_nan(o):
    if isinstance(o, dict):
        return {k: null_to_nan(v) for k, v in o.items()}
    if isinstance(o, list):
        return [null_to_nan(v) for v in o]
    return math.nan if o is None else o


def load_summary(path) -> dict:
    """A run's summary.json, its nulls (measures a run never reached) read back as NaN."""
    return null_to_nan(json.loads(Path(path).read_text()))


def csv_text(header, rows):
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue()
