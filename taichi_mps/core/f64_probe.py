"""Does a Taichi backend do what the solver needs of f64? Run as a script in a child process:

    python f64_probe.py ARCH      # exit 0 and 'f64 ok', or non-zero and the reason

The kernel uses f64 arithmetic, an f64 kernel argument and the f64 atomic add, max and min the
solver's reductions use. It runs in a child process because a backend without them may not just
raise: Taichi 1.7's OpenGL backend aborts the whole process (the GLSL of its emulated f64 atomic
add does not compile on Mesa), and Vulkan or Metal without f64 fail when a kernel is compiled.
"""
import math
import sys


def main(arch):
    import taichi as ti
    ti.init(arch=getattr(ti, arch), default_fp=ti.f64, enable_fallback=False, log_level=ti.ERROR,
            offline_cache=False)
    n = 1000
    acc = ti.field(ti.f64, 4)

    @ti.kernel
    def probe(step: ti.f64):
        acc[0] = 0.0
        acc[1] = 0.0
        acc[2] = 10.0
        acc[3] = ti.sqrt(2.0)
        for i in range(n):
            x = 1.0 + ti.cast(i, ti.f64) * step     # 1 + 1e-12 i: 1.0 in f32
            ti.atomic_add(acc[0], x)
            ti.atomic_max(acc[1], x)
            ti.atomic_min(acc[2], x)

    probe(1e-12)
    got = acc.to_numpy()
    want = [n + 1e-12 * n * (n - 1) / 2, 1.0 + (n - 1) * 1e-12, 1.0, math.sqrt(2.0)]
    names = ["atomic add", "atomic max", "atomic min", "arithmetic"]
    bad = [f"{k} gave {g!r}, expected {w!r}" for k, g, w in zip(names, got, want) if abs(g - w) > 1e-10 * abs(w)]
    if bad:
        print("f64 " + "; ".join(bad))
        return 1
    print("f64 ok")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
