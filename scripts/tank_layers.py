"""The 3D still tank layer by layer: python scripts/tank_layers.py L0 END ['{overrides}'].

Every 0.1 s: the fastest fluid particle (speed, place in units of l0, surface flag) and, for the
four top layers (by floor(y / l0)), their particle count, surface-flag count, and mean |v_y| and
mean horizontal speed."""
import json
import sys
from pathlib import Path

import numpy as np

from taichi_mps.core.backend import init_taichi

init_taichi("cpu", threads=1, precision="f64")
from taichi_mps.case import load_case  # noqa: E402
from taichi_mps.core.solver import MPSSolver  # noqa: E402

CASES = Path(__file__).resolve().parents[1] / "cases"
l0, tend = float(sys.argv[1]), float(sys.argv[2])
over = json.loads(sys.argv[3]) if len(sys.argv) > 3 else {}
over["domain.l0"] = l0
s = MPSSolver(load_case(CASES / "hydrostatic_3d.toml", over))
nxt = 0.1
while s.t < tend - 1e-12:
    o = s.step()
    s.adapt_dt(o)
    if s.t >= nxt - 1e-9:
        nxt += 0.1
        x, v, surf = s.x.to_numpy(), s.v.to_numpy(), s.surf.to_numpy()
        fl = s.kind.to_numpy() == 0
        sp = np.linalg.norm(v, axis=1)
        i = int(np.argmax(np.where(fl, sp, 0.0)))
        layer = np.floor(x[fl, 1] / l0).astype(int)
        cols = []
        for k in range(layer.max() - 3, layer.max() + 1):
            m = layer == k
            vh = np.linalg.norm(v[fl][m][:, [0, 2]], axis=1).mean()
            cols.append(f"L{k}: n {m.sum()} surf {int(surf[fl][m].sum())} |vy| {np.abs(v[fl][m, 1]).mean():.4f} "
                        f"vh {vh:.4f}")
        print(f"t={s.t:.2f} umax={sp[i]:.4f} at {np.round(x[i] / l0, 1)} surf={surf[i]} | " + " | ".join(cols),
              flush=True)
