"""The still tank row by row: python scripts/rest_layers.py ['{overrides}'] [T1,T2,...]

cases/hydrostatic_2d.toml at l0 = 0.008 (the stability study's rest_10s). At each time it prints
the largest speed, the surface count, the mean n*/n0 of the bulk (initial rows 4 and deeper) and of
the particles within 2.5 l0 of a side wall, and for the top four initial rows (L0 = the top) their
mean n*/n0 and mean height away from the side walls; then where the fastest particle is."""
import sys, json, numpy as np
from pathlib import Path
from taichi_mps.core.backend import init_taichi
from taichi_mps.case import load_case
init_taichi("cpu", threads=1, precision="f64")
from taichi_mps.core.solver import MPSSolver
over = json.loads(sys.argv[1]) if len(sys.argv) > 1 else {}
over["domain.l0"] = 0.008
c = load_case(Path(__file__).resolve().parents[1] / "cases" / "hydrostatic_2d.toml", over)
s = MPSSolver(c)
l0 = 0.008
kind = s.kind.to_numpy(); fl = kind == 0
x0 = s.x.to_numpy()[fl]
H = c.water[0].max[1]; Lx = c.water[0].max[0]
layer = np.round((H - l0/2 - x0[:, 1]) / l0).astype(int)      # 0 = top layer
nearwall = (x0[:, 0] < 2.5*l0) | (x0[:, 0] > Lx - 2.5*l0)
for T in [float(a) for a in (sys.argv[2].split(",") if len(sys.argv) > 2 else "0.5,2,3,4,4.5,5,5.5,6".split(","))]:
    while s.t < T - 1e-9:
        o = s.step(); s.adapt_dt(o)
    nd = s.nd.to_numpy()[fl] / s.const.n0; sf = s.surf.to_numpy()[fl]; y = s.x.to_numpy()[fl][:, 1]
    v = s.v.to_numpy()[fl]; sp = np.linalg.norm(v, axis=1)
    msg = " ".join(f"L{k}:{nd[(layer==k)&~nearwall].mean():.3f}/{(y[(layer==k)&~nearwall]).mean()*1000:.1f}mm" for k in range(4))
    print(f"t={s.t:.2f} umax={o['umax']:.4f} surf={sf.sum()} bulk n/n0={nd[(layer>=4)&~nearwall].mean():.4f} wall-adj n/n0={nd[nearwall&(layer>=4)].mean():.4f} {msg} fastest at layer {layer[np.argmax(sp)]} x={s.x.to_numpy()[fl][np.argmax(sp),0]:.3f} y={s.x.to_numpy()[fl][np.argmax(sp),1]:.3f} v={v[np.argmax(sp)]} top5 x={np.sort(s.x.to_numpy()[fl][np.argsort(-sp)[:5],0])}", flush=True)
