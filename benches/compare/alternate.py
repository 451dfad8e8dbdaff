"""Two or more cmws builds reducing the compare cube in turn, each followed by `cat` of the
cube, so that every build meets the same minutes of a shared machine: medians of the whole
command's wall time and of the set-up, frame loop and products the `-v` log gives.

    python3 benches/compare/alternate.py --runs 9 OLD/cmws NEW/cmws [--dir /dev/shm/cmws-compare]

The cube is simulate_hmws6.py's (`make compare` makes it); products go to a scratch folder.
"""
import argparse
import os
import re
import shutil
import statistics
import subprocess
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
PHASES = [("set-up", r"prepared in ([0-9.]+) s"), ("loop", r"reduced in ([0-9.]+) s"),
          ("products", r"written in ([0-9.]+) s")]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("builds", nargs="+", help="cmws binaries to alternate")
    ap.add_argument("--runs", type=int, default=9)
    ap.add_argument("--dir", default="/dev/shm/cmws-compare")
    a = ap.parse_args()
    cube = os.path.join(a.dir, "hmws6-2000.fits")
    if not os.path.exists(cube):
        raise SystemExit(f"{cube} is missing: `make compare` (or simulate_hmws6.py) makes it")
    pipeline = os.path.join(HERE, "hmws6-reduce.toml")
    times = {b: {"wall": []} | {p: [] for p, _ in PHASES} for b in a.builds}
    cat = []
    scratch = tempfile.mkdtemp(prefix="cmws-alternate-")
    try:
        for _ in range(a.runs):
            for b in a.builds:
                out = os.path.join(scratch, "reduced")
                shutil.rmtree(out, ignore_errors=True)
                t = time.perf_counter()
                run = subprocess.run([b, "reduce", pipeline, "--input", cube, "--out", out, "-v"],
                                     capture_output=True, text=True)
                times[b]["wall"].append(time.perf_counter() - t)
                if run.returncode != 0:
                    raise SystemExit(f"{b} failed:\n{run.stderr}")
                for phase, pattern in PHASES:
                    m = re.search(pattern, run.stderr)
                    if m:
                        times[b][phase].append(float(m.group(1)))
            t = time.perf_counter()
            subprocess.run(["cat", cube], stdout=subprocess.DEVNULL, check=True)
            cat.append(time.perf_counter() - t)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    c = statistics.median(cat)
    print(f"cat of the cube: {c:.3f} s (medians of {a.runs} runs)")
    for b, t in times.items():
        w = statistics.median(t["wall"])
        phases = "  ".join(f"{p} {statistics.median(v):.3f}" for p, v in t.items() if p != "wall" and v)
        print(f"{b}: whole {w:.3f} s ({c / w:.3f} of cat's rate)  {phases}")


if __name__ == "__main__":
    main()
