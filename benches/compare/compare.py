"""`make compare`: each peer and the matching cmws command, run side by side in one go, whole
commands timed (medians of --runs), and the ratios printed.

1. Reduction: the 2,000-frame uint16 cube of simulate_hmws6.py (made once, in --dir, /dev/shm by
   default) read by `cat` (the bytes read once: the limit for any reduction), reduced by
   `cmws reduce benches/compare/hmws6-reduce.toml` and by reduce_python.py (astropy + photutils).
2. Closed loop: `cmws convergence-map` 15 x 10 x 20 on hmws-zernike6 and
   hcipy_convergence_map.py.

    python3 benches/compare/compare.py [--cmws target/release/cmws] [--dir /dev/shm/cmws-compare]
"""
import argparse
import os
import platform
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))


def timed(cmd, runs, **kw):
    """Median wall-clock seconds of `runs` runs of `cmd` (output discarded)."""
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, **kw)
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times


def cpu_name():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cmws", default=os.path.join(ROOT, "target/release/cmws"))
    ap.add_argument("--dir", default="/dev/shm/cmws-compare")
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--runs", type=int, default=5, help="runs of each fast command")
    ap.add_argument("--peer-runs", type=int, default=3, help="runs of each Python peer")
    a = ap.parse_args()
    os.makedirs(a.dir, exist_ok=True)
    cube = os.path.join(a.dir, f"hmws6-{a.frames}.fits")
    if not os.path.exists(cube):
        subprocess.run([sys.executable, os.path.join(HERE, "simulate_hmws6.py"), cube,
                        "--frames", str(a.frames)], check=True)
    py = sys.executable
    print(f"machine: {cpu_name()}, {os.cpu_count()} cores; cube {cube} "
          f"({os.path.getsize(cube) / 1e6:.0f} MB)")
    rows = []
    with open(os.devnull, "wb") as null:
        t_cat, _ = timed(["cat", cube], a.runs, stderr=null)
    rows.append(("cat of the cube", t_cat, a.frames / t_cat))
    out = os.path.join(a.dir, "reduced")
    t_red, _ = timed([a.cmws, "--quiet", "reduce", os.path.join(HERE, "hmws6-reduce.toml"),
                      "--input", cube, "--out", out, "--force"], a.runs)
    rows.append(("cmws reduce (whole command)", t_red, a.frames / t_red))
    t_py, _ = timed([py, os.path.join(HERE, "reduce_python.py"), cube], a.peer_runs)
    rows.append(("python: astropy + photutils", t_py, a.frames / t_py))
    print(f"\n{'reduction of ' + str(a.frames) + ' frames':<34} {'median s':>9} {'frames/s':>10}")
    for name, t, rate in rows:
        print(f"{name:<34} {t:>9.3f} {rate:>10.0f}")
    print(f"cmws / cat rate: {t_cat / t_red:.3f}    cmws / python: {t_py / t_red:.1f}x")

    design = os.path.join(ROOT, "data/designs/hmws-zernike6.toml")
    t_map, _ = timed([a.cmws, "--quiet", "convergence-map", design, "--amplitudes", "0.1:1.5:15",
                      "--gains", "0.1:1:10", "--iterations", "20",
                      "--out", os.path.join(a.dir, "map")], a.runs)
    t_hc, _ = timed([py, "-W", "ignore", os.path.join(HERE, "hcipy_convergence_map.py")],
                    a.peer_runs)
    print(f"\n{'convergence map 15 x 10 x 20':<34} {'median s':>9}")
    print(f"{'cmws convergence-map':<34} {t_map:>9.3f}")
    print(f"{'hcipy 0.7 (MFT, numpy)':<34} {t_hc:>9.3f}")
    print(f"hcipy / cmws: {t_hc / t_map:.1f}x")


if __name__ == "__main__":
    main()
