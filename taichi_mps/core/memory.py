"""Memory of a solver, computed from its field layout (``taichi-mps memory CASE``).

Every Taichi field the solver holds (its own, the neighbour grid's and the PCG's) is found by
walking the objects' attributes; its size is the product of its shape, its components and its
element size. Fields sized by the particle count N or by the possible PPE rows (fluid and wall
particles; dummies get none), with or without the neighbour capacity, divided by N give the
bytes per particle of the scene's mix of particle kinds; the rest (grid cells, scalars, per-probe entries) is the remainder.
The largest scene that fits a memory budget is budget / bytes-per-particle, leaving the
remainder and Taichi's own runtime aside (stated with the figure).
"""
from taichi.lang.field import Field

_SIZES = {"f64": 8, "i64": 8, "u64": 8, "f32": 4, "i32": 4, "u32": 4, "f16": 2, "i16": 2, "u16": 2,
          "i8": 1, "u8": 1}
GIB = 1024 ** 3


def field_bytes(f) -> int:
    """Bytes of one Taichi field: prod(shape) x components x element size."""
    n = 1
    for s in f.shape:
        n *= int(s)
    comps = int(getattr(f, "n", 1) or 1) * int(getattr(f, "m", 1) or 1)
    return n * comps * _SIZES[str(f.dtype)]


def solver_fields(solver):
    """[(name, field)] of every Taichi field reachable from the solver's attributes (depth 2)."""
    seen, out = set(), []

    def walk(obj, prefix, depth):
        for k, v in sorted(vars(obj).items()):
            if isinstance(v, Field):
                if id(v) not in seen:
                    seen.add(id(v))
                    out.append((prefix + k, v))
            elif depth > 0 and hasattr(v, "__dict__") and type(v).__module__.startswith("taichi_mps"):
                walk(v, prefix + k + ".", depth - 1)
    walk(solver, "", 2)
    return out


def memory_report(solver):
    """dict: total bytes, bytes per particle (fields whose first axis is sized by the particle
    count N or the PPE rows, times the neighbour capacity or not, over N), the remainder, the per-field list, and the particles that fit in 24 and 80 GiB."""
    n = solver.n
    sizes = {n, solver.pcg.n_max}          # particles, and possible PPE rows (fluid + wall)
    per, rest, rows = 0, 0, []
    for name, f in solver_fields(solver):
        b = field_bytes(f)
        lead = int(f.shape[0]) if f.shape else 0
        scaled = any(lead >= k and lead % k == 0 for k in sizes)
        rows.append((name, tuple(int(s) for s in f.shape), str(f.dtype), b, scaled))
        if scaled:
            per += b
        else:
            rest += b
    bpp = per / n
    return dict(n=n, total_bytes=per + rest, bytes_per_particle=bpp, other_bytes=rest, fields=rows,
                fit_24gib=int(24 * GIB / bpp), fit_80gib=int(80 * GIB / bpp))


def format_report(case, r):
    L = [f"{case.name}: {r['n']} particles, {case.domain.dim}D, {case.solver.precision}",
         f"  fields: {r['total_bytes'] / 1e6:.1f} MB in all; {r['bytes_per_particle']:.0f} bytes per particle, "
         f"{r['other_bytes'] / 1e6:.2f} MB not sized by the particle count (grid cells, scalars)",
         f"  largest scene by the field layout: {r['fit_24gib'] / 1e6:.1f} M particles in 24 GiB (CPU), "
         f"{r['fit_80gib'] / 1e6:.1f} M in 80 GiB (GPU), before Taichi's runtime and the host copies",
         "  largest fields:"]
    for name, shape, dt, b, scaled in sorted(r["fields"], key=lambda x: -x[3])[:8]:
        L.append(f"    {name:<22} {str(shape):<18} {dt:<4} {b / r['n']:8.1f} B/particle")
    return "\n".join(L)
