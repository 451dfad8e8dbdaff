"""Sensor A's frames to modal coefficients, as a notebook would do it.

    python python/examples/coefficients_in_time.py ARCHIVE_DIR [PLOT.png]

ARCHIVE_DIR is an archive of the ideal loop scenario (`cmws simulate
data/scenarios/ncpa-ideal.toml --frames 50 --out ARCHIVE_DIR`). The script builds the
sensor's design and prints its response, reads the frames into numpy, reconstructs every
frame through the scenario's pipeline, and prints (or, with matplotlib and a PLOT path,
plots) each mode's coefficient against time, beside the aberration the scenario put in.
"""

import sys
from pathlib import Path

import numpy as np

import cmws

ROOT = Path(__file__).resolve().parents[2]
# the scenario's quasi-static aberration (data/scenarios/ncpa-ideal.toml), rad RMS
INJECTED = {"4": 0.25, "5": -0.2, "6": 0.15, "7": 0.1, "8": -0.3, "9": 0.2}


def main(archive: Path, plot: "Path | None") -> None:
    design = cmws.Design.load(ROOT / "data/designs/cmws-zernike6-app180-compensated.toml")
    sensor = design.build()
    print(f"{sensor.name}: modes {sensor.modes}, condition number {sensor.condition_number:.2f}")
    print(f"dark-hole mean raw contrast of its APP: {sensor.mean_contrast:.2e}")

    frames = cmws.read_cube(archive / "seeing.fits")  # (n, 256, 256) uint16
    pipeline = cmws.Pipeline.load(ROOT / "pipelines/ncpa-ideal.toml")
    coeffs, flags = pipeline.reconstruct(frames, flags=True)  # (n, 6) rad RMS
    used = [f is None for f in flags]
    time_s = np.arange(len(frames)) / 50.0  # the scenario's 50 Hz
    print(f"{sum(used)} of {len(frames)} frames used")
    for k, mode in enumerate(sensor.modes):
        mean = np.nanmean(coeffs[:, k])
        print(f"Z{mode}: {mean:+.3f} rad RMS (injected {INJECTED[mode]:+.2f})")

    if plot is not None:
        import matplotlib  # type: ignore[import-not-found, unused-ignore]

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt  # type: ignore[import-not-found, unused-ignore]

        fig, ax = plt.subplots(figsize=(7, 4))
        for k, mode in enumerate(sensor.modes):
            ax.plot(time_s, coeffs[:, k], label=f"Z{mode}")
            ax.axhline(INJECTED[mode], ls=":", lw=0.8, color=ax.lines[-1].get_color())
        ax.set_xlabel("time (s)")
        ax.set_ylabel("coefficient (rad RMS)")
        ax.legend(ncol=3)
        fig.savefig(plot, dpi=120)
        print(f"-> {plot}")


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]) if len(sys.argv) > 2 else None)
