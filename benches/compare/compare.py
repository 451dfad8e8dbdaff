"""`make compare`: each peer and the matching cmws command, run side by side in one go, whole
commands timed in rounds (each round runs the fast commands in turn, then the peer once), and
the ratios printed per round and as their medians: the machine's speed drifts, and a ratio of
runs made seconds apart is steadier than one of medians taken minutes apart.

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


def timed(cmd, **kw):
    """Wall-clock seconds of one run of `cmd` (output discarded)."""
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, **kw)
    return time.perf_counter() - t0


def rounds(commands, peer, n_rounds, per_round):
    """`n_rounds` rounds, each running the fast `commands` in turn `per_round` times and then
    the `peer` once, so that each round's ratios compare runs made within seconds of each
    other on a shared machine whose speed drifts. Returns every command's times, and per
    round the median time of each fast command and the peer's time."""
    times = {name: [] for name in list(commands) + ["peer"]}
    per = []
    for _ in range(n_rounds):
        here = {name: [] for name in commands}
        for _ in range(per_round):
            for name, (cmd, kw) in commands.items():
                here[name].append(timed(cmd, **kw))
        medians = {name: statistics.median(t) for name, t in here.items()}
        medians["peer"] = timed(peer)
        for name, t in here.items():
            times[name].extend(t)
        times["peer"].append(medians["peer"])
        per.append(medians)
    return times, per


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
    ap.add_argument("--runs", type=int, default=10,
                    help="runs of each fast command in all, spread over the rounds")
    ap.add_argument("--peer-runs", type=int, default=5,
                    help="rounds: one run of each Python peer per round")
    a = ap.parse_args()
    os.makedirs(a.dir, exist_ok=True)
    cube = os.path.join(a.dir, f"hmws6-{a.frames}.fits")
    if not os.path.exists(cube):
        subprocess.run([sys.executable, os.path.join(HERE, "simulate_hmws6.py"), cube,
                        "--frames", str(a.frames)], check=True)
    py = sys.executable
    print(f"machine: {cpu_name()}, {os.cpu_count()} cores; cube {cube} "
          f"({os.path.getsize(cube) / 1e6:.0f} MB)")
    out = os.path.join(a.dir, "reduced")
    null = open(os.devnull, "wb")
    per_round = max(1, -(-a.runs // a.peer_runs))
    fast = {
        "cat": (["cat", cube], {"stderr": null}),
        "cmws": ([a.cmws, "--quiet", "reduce", os.path.join(HERE, "hmws6-reduce.toml"),
                  "--input", cube, "--out", out, "--force"], {}),
    }
    times, per = rounds(fast, [py, os.path.join(HERE, "reduce_python.py"), cube],
                        a.peer_runs, per_round)
    rows = [("cat of the cube", "cat"), ("cmws reduce (whole command)", "cmws"),
            ("python: astropy + photutils", "peer")]
    print(f"\n{'reduction of ' + str(a.frames) + ' frames':<34} {'median s':>9} {'frames/s':>10}")
    for label, name in rows:
        t = statistics.median(times[name])
        print(f"{label:<34} {t:>9.3f} {a.frames / t:>10.0f}")
    of_cat = [r["cat"] / r["cmws"] for r in per]
    of_py = [r["peer"] / r["cmws"] for r in per]
    print("per round (cmws / cat rate, cmws / python): "
          + ", ".join(f"{c:.3f} {p:.1f}x" for c, p in zip(of_cat, of_py)))
    print(f"cmws / cat rate: {statistics.median(of_cat):.3f}    "
          f"cmws / python: {statistics.median(of_py):.1f}x (medians over rounds)")

    design = os.path.join(ROOT, "data/designs/hmws-zernike6.toml")
    fast = {"cmws": ([a.cmws, "--quiet", "convergence-map", design, "--amplitudes",
                      "0.1:1.5:15", "--gains", "0.1:1:10", "--iterations", "20",
                      "--out", os.path.join(a.dir, "map")], {})}
    times, per = rounds(fast, [py, "-W", "ignore",
                               os.path.join(HERE, "hcipy_convergence_map.py")],
                        a.peer_runs, per_round)
    print(f"\n{'convergence map 15 x 10 x 20':<34} {'median s':>9}")
    print(f"{'cmws convergence-map':<34} {statistics.median(times['cmws']):>9.3f}")
    print(f"{'hcipy 0.7 (MFT, numpy)':<34} {statistics.median(times['peer']):>9.3f}")
    ratios = [r["peer"] / r["cmws"] for r in per]
    print("per round: " + ", ".join(f"{x:.1f}x" for x in ratios))
    print(f"hcipy / cmws: {statistics.median(ratios):.1f}x (median over rounds)")
    null.close()


if __name__ == "__main__":
    main()
