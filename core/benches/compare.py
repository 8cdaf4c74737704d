#!/usr/bin/env python3
"""Core benchmarks: ours against public-library baselines, side by side in one run.

Run from the repository root with the project venv (see core/fixtures/requirements.txt):

    .venv/bin/python core/benches/compare.py            # all cases, 3 alternating rounds
    .venv/bin/python core/benches/compare.py --quick    # smaller sizes, for a smoke test

Ours is the release bench binary `core/benches/core.rs` (it times itself and prints JSON);
baselines run in this process. Rounds alternate ours / baseline so machine noise hits both;
each side reports its median. Every baseline runs on the same inputs where that is possible
(our candidates and collected states are dumped to a temporary folder), and the picks / sums
are compared so a fast wrong answer cannot pass.
"""

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np


def bench_binary():
    out = subprocess.run(
        ["cargo", "bench", "-p", "mulligan-core", "--bench", "core", "--no-run", "--message-format=json"],
        check=True, capture_output=True, text=True,
    ).stdout
    for line in out.splitlines():
        msg = json.loads(line)
        if msg.get("reason") == "compiler-artifact" and msg.get("executable") and msg["target"]["name"] == "core":
            return msg["executable"]
    sys.exit("could not find the bench executable")


def ours(binary, *args):
    res = subprocess.run([binary, *map(str, args)], check=True, capture_output=True, text=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def timed(f, reps=1):
    best = []
    out = None
    for _ in range(reps):
        t = time.perf_counter()
        out = f()
        best.append(time.perf_counter() - t)
    return float(np.median(best)), out


def fps_numpy(cand, collected, m):
    """Exact farthest-point selection the plain way: cKDTree for the initial distances, then
    one vectorized numpy pass over all candidates per pick (first maximum = lowest index)."""
    from scipy.spatial import cKDTree

    d = cand.shape[1]
    cols = [np.ascontiguousarray(cand[:, k]) for k in range(d)]
    if len(collected):
        _, idx = cKDTree(collected).query(cand, k=1, workers=1)
        diff = cand - collected[idx]
        dmin = np.einsum("ij,ij->i", diff, diff)
    else:
        dmin = np.full(len(cand), np.inf)
    acc = np.empty(len(cand))
    tmp = np.empty(len(cand))
    picks = []
    for _ in range(m):
        i = int(np.argmax(dmin))
        picks.append(i)
        c = cand[i]
        np.subtract(cols[0], c[0], out=acc)
        np.multiply(acc, acc, out=acc)
        for k in range(1, d):
            np.subtract(cols[k], c[k], out=tmp)
            np.multiply(tmp, tmp, out=tmp)
            np.add(acc, tmp, out=acc)
        np.minimum(dmin, acc, out=dmin)
        dmin[i] = -1.0
    return picks


def scipy_sobol(n, d, seed=0):
    from scipy.stats import qmc

    return qmc.Sobol(d=d, scramble=True, seed=seed).random_base2(int(np.log2(n)))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small sizes (smoke test)")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    import scipy
    import fpsample

    C = 100_000 if args.quick else 1_000_000
    N_SOBOL = 1 << (16 if args.quick else 20)
    N_LAMBDA = 100_000 if args.quick else 1_000_000
    binary = bench_binary()
    tmp = tempfile.mkdtemp(prefix="mulligan-bench-")
    rows = []
    cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), platform.processor())
    print(f"# {time.strftime('%Y-%m-%d')} · {cpu} · {os.cpu_count()} cores · Python {platform.python_version()} · "
          f"numpy {np.__version__} · scipy {scipy.__version__} · fpsample {fpsample.__version__ if hasattr(fpsample, '__version__') else '1.0.2'}")

    def alternate(ours_args, base_fn):
        o, b, last_o, last_b = [], [], None, None
        for _ in range(args.rounds):
            last_o = ours(binary, *ours_args)
            o.append(last_o["median_s"])
            t, last_b = timed(base_fn)
            b.append(t)
        return float(np.median(o)), float(np.median(b)), last_o, last_b

    # 1. Alg. 2 coverage fill, P collected, M = 100, C candidates, d = 5.
    for p in (1000, 10000):
        d, m = 5, 100
        ours(binary, "select", p, m, C, d, 1, tmp)  # dump the candidates and collected states
        cand = np.fromfile(os.path.join(tmp, "candidates.f64")).reshape(-1, d)
        coll = np.fromfile(os.path.join(tmp, "collected.f64")).reshape(-1, d)
        o, b, jo, jb = alternate(("select", p, m, C, d, 3), lambda: fps_numpy(cand, coll, m))
        agree = sum(x == y for x, y in zip(jo["picks"], jb))
        rows.append((f"select P={p} M={m} C={C:.0e} d={d}", o, b, "cKDTree + numpy FPS (same candidates)", "≥ 20×", f"{agree}/{m} picks identical"))
        _, b2, _, _ = alternate(("select", p, m, C, d, 1), lambda: (scipy_sobol(1 << int(np.ceil(np.log2(C))), d), fps_numpy(cand, coll, m)))
        rows.append((f"  same, baseline also generating its Sobol candidates", o, b2, "qmc.Sobol + cKDTree + numpy FPS", "", ""))

    # 2. Plain farthest-point selection (P = 0) against fpsample's fastest method.
    d, m = 5, 100
    ours(binary, "select", 0, m, C, d, 1, tmp)
    cand = np.fromfile(os.path.join(tmp, "candidates.f64")).reshape(-1, d)
    o, b, jo, jb = alternate(("select", 0, m, C, d, 3), lambda: fpsample.bucket_fps_kdline_sampling(cand, m, h=9, start_idx=0))
    same = len(set(jo["picks"]) & set(int(i) for i in jb))
    rows.append((f"plain FPS P=0 M={m} C={C:.0e} d={d}", o, b, "fpsample.bucket_fps_kdline_sampling(h=9), its fastest", "≥ 2×", f"{same}/{m} picks in common (it is not the exact sequence from index 0)"))
    o, b, jo, jb = alternate(("select", 0, m, C, d, 3), lambda: fpsample.fps_sampling(cand, m, start_idx=0))
    agree = sum(x == int(y) for x, y in zip(jo["picks"], jb))
    rows.append((f"  same vs fpsample's exact method", o, b, "fpsample.fps_sampling", "", f"{agree}/{m} picks identical"))

    # 3. 2^20 scrambled Sobol points in d = 5.
    o, b, jo, jb = alternate(("sobol", N_SOBOL, 5, 3), lambda: scipy_sobol(N_SOBOL, 5))
    rows.append((f"Sobol {N_SOBOL} points d=5", o, b, "scipy.stats.qmc.Sobol(scramble=True)", "> 1×", f"means {jo['mean']:.4f} / {float(jb.mean()):.4f}"))

    # 4. λ-returns over N steps (same inputs: the bench binary's generator is SplitMix64, replayed here).
    r, disc, v = splitmix_inputs(N_LAMBDA)
    import jax

    jax.config.update("jax_enable_x64", True)
    import rlax

    f = jax.jit(lambda r, d, v: rlax.lambda_returns(r, d, v, 0.95, stop_target_gradients=False))
    rj, dj, vj = jax.numpy.asarray(r), jax.numpy.asarray(disc), jax.numpy.asarray(v)
    f(rj, dj, vj).block_until_ready()  # compile outside the timing
    o, b, jo, jb = alternate(("lambda", N_LAMBDA, 5), lambda: f(rj, dj, vj).block_until_ready())
    rows.append((f"λ-returns {N_LAMBDA} steps", o, b, "rlax.lambda_returns under jax.jit (x64)", "", f"sums {jo['checksum']:.6f} / {float(np.sum(jb)):.6f}"))
    rows.append((f"  same, ours writing into a caller's buffer", jo["median_into_s"], b, "(rlax allocates its output)", "", ""))
    # The physical limit: the recursion reads three N-long f64 arrays and writes one, so it can
    # be no faster than one pass over those bytes; the bench binary times that pass alternating
    # with ours (into a buffer). Goal: ours ≤ 1.3× the pass, i.e. speed ≥ 1/1.3 of it.
    rows.append((f"  same vs a same-bytes memory pass (read 3, write 1)", jo["median_into_s"], jo["median_memory_pass_s"], "out = a + b·c in the bench binary, same run", "≥ 0.77×", "ours ≤ 1.3× the pass"))

    def numpy_loop():
        g = np.empty_like(r)
        acc = r[-1] + disc[-1] * v[-1]
        g[-1] = acc
        for t in range(len(r) - 2, -1, -1):
            acc = r[t] + disc[t] * ((1 - 0.95) * v[t] + 0.95 * acc)
            g[t] = acc
        return g

    o2, b2, _, jb2 = alternate(("lambda", N_LAMBDA, 5), numpy_loop)
    rows.append((f"  same vs a numpy loop", o2, b2, "Python loop over numpy arrays", "≥ 10×", f"sum {float(np.sum(jb2)):.6f}"))

    # 5. Peak memory of the C = 1e6 select (our process alone, measured by the kernel).
    mem = ours(binary, "memory", 1000, 100, C, 5)
    print()
    print(f"{'case':58} {'ours':>10} {'baseline':>10} {'ratio':>8}  {'goal':8} {'met':4} baseline / check")
    for name, o, b, base, goal, check in rows:
        print(f"{name:58} {o*1e3:8.1f}ms {b*1e3:8.1f}ms {b/o:7.2f}×  {goal:8} {met(goal, b / o):4} {base}; {check}")
    print(f"{'peak memory, select P=1000 M=100 C=%.0e d=5' % C:58} {mem['peak_rss_mb']:8.1f}MB {'':>10} {'':>8}  {'≤ 100MB':8} {'yes' if mem['peak_rss_mb'] <= 100 else 'NO':4} whole process (VmHWM)")
    print(f"(this driver's own peak RSS, numpy + scipy + jax loaded: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB)")


def met(goal, speedup):
    """Whether `speedup` (baseline time / ours) meets `goal` ("≥ 20×", "> 1×"; "" for none)."""
    if not goal:
        return ""
    op, value = goal.split()[0], float(goal.split()[1].rstrip("×"))
    return "yes" if (speedup >= value if op == "≥" else speedup > value) else "NO"


def splitmix_inputs(n):
    """The inputs `core.rs lambda` builds: SplitMix64(5), 1% rewards, 0.2% dones, γ = 0.99."""
    mask = (1 << 64) - 1
    state = 5

    def nxt():
        nonlocal state
        state = (state + 0x9E3779B97F4A7C15) & mask
        z = state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & mask
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & mask
        return ((z ^ (z >> 31)) >> 11) * (1.0 / (1 << 53))

    r = np.array([1.0 if nxt() < 0.01 else 0.0 for _ in range(n)])
    d = np.array([0.0 if nxt() < 0.002 else 0.99 for _ in range(n)])
    v = np.array([nxt() for _ in range(n)])
    return r, d, v


if __name__ == "__main__":
    main()
