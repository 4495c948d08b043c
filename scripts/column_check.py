"""Pressure check on a dam break of any size: a column H high and (L/H) H long at the left end of a
closed tank L + 3H long, released at t = 0, one probe on the far wall at 0.1 H.

    python scripts/column_check.py H L/H l0 END_TIME ['{"model.key": value, ...}']

Prints, every 0.01 s, the fluid's pressure range (and its 1st/99th percentiles) in rho g H, the
median pressure of the reservoir's floor row, the front and the CG iterations; at the end the far-wall
probe's range and its rms about a 10 ms centred mean for t sqrt(g/H) >= 4. SPIKE=1 also prints where
the largest pressure is; DENSE=T prints every step from t = T s on."""
import sys, json, time, math, os
DENSE=float(os.environ.get('DENSE','1e9'))
import numpy as np
from taichi_mps.core.backend import init_taichi
from taichi_mps.case import case_from_dict
from taichi_mps.core.kinds import FLUID

def make(H, LH, l0, over):
    L = LH * H
    T = L + 3 * H
    T = round(T / l0) * l0
    d = {"name": "col", "domain": {"dim": 2, "l0": l0, "tank_length": T, "tank_height": max(2 * H, 0.2)},
         "time": {"dt": 1e-4, "end_time": 10.0}, "water": [{"min": [0.0, 0.0], "max": [L, H]}],
         "probes": [{"name": "P", "position": [T, 0.1 * H]}]}
    for k, v in over.items():
        a, b = k.split(".")
        d.setdefault(a, {})[b] = v
    return case_from_dict(d), T

def main():
    H, LH, l0, tend = float(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
    over = json.loads(sys.argv[5]) if len(sys.argv) > 5 else {}
    init_taichi("cpu", threads=1, precision="f64")
    from taichi_mps.core.solver import MPSSolver, SimulationError
    case, Ltank = make(H, LH, l0, over)
    s = MPSSolver(case)
    rgh = 1000 * 9.81 * H
    tau = math.sqrt(9.81 / H)
    kind = s.kind.to_numpy()
    fl = kind == FLUID
    nxt = 0.0
    t0 = time.time()
    probe = []
    arrived = None
    try:
        while s.t < tend - 1e-12:
            o = s.step()
            s.adapt_dt(o)
            probe.append((s.t, o["probe_p"][0] / rgh))
            if s.t >= nxt - 1e-12:
                x = s.x.to_numpy(); p = s.p.to_numpy(); act = s.active.to_numpy().astype(bool)
                f = fl & act
                front = x[f, 0].max()
                flo = f & (x[:, 0] < 0.5 * LH * H) & (x[:, 1] < 2 * l0)
                pf = np.median(p[flo]) / rgh if flo.any() else float('nan')
                print(f"t={s.t:.3f} t*={s.t*tau:.2f} p/rgH [{p[f].min()/rgh:+.2f},{p[f].max()/rgh:+.2f}] "
                      f"p99 [{np.percentile(p[f],1)/rgh:+.2f},{np.percentile(p[f],99)/rgh:+.2f}] floor_med {pf:.2f} "
                      f"front {front:.3f}/{Ltank:.3f} umax {o['umax']:.2f} cg {o['cg_iters']} nd {o['nd_mean']:.3f} "
                      f"wall {time.time()-t0:.0f}s", flush=True)
 
                if os.environ.get('SPIKE'):
                    im = np.where(f)[0][np.argmax(p[f])]
                    nd = s.nd.to_numpy(); sf = s.surf.to_numpy(); v = s.v.to_numpy()
                    print(f"   spike x=({x[im,0]:.3f},{x[im,1]:.4f}) n/n0={nd[im]/s.const.n0:.2f} surf={sf[im]} v=({v[im,0]:.2f},{v[im,1]:.2f})")
                nxt += (0.0001 if s.t > DENSE else 0.01) if tend < 1 else 0.05
    except SimulationError as e:
        print("STOP", s.t, e)
    pr = np.array(probe)
    late = pr[pr[:, 0] * tau >= 4]
    if len(late):
        from taichi_mps.analysis.signals import moving_average_t
        m = moving_average_t(late[:, 0], late[:, 1], 0.01)
        print(f"late probe range [{late[:,1].min():.2f},{late[:,1].max():.2f}] rms(raw-10ms) {np.sqrt(np.mean((late[:,1]-m)**2)):.3f}")
main()
