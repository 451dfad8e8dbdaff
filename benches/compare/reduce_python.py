"""The peer of `cmws reduce benches/compare/hmws6-reduce.toml` in plain Python: astropy reads
the cube, and per frame: the offset from the 8 px border strip, the zeroth order's centre of
mass within 4 lambda/D of the frame's centre, photutils exact circular apertures of
1.22 lambda/D at the 12 copies (carriers of 12 lambda/D at 15 + 30 k degrees, 4 px per
lambda/D) moved with the centroid, the type-B metric (I+ - I-)/(I+ + I-), and the peak
Strehl against the unaberrated peak fraction the simulation wrote (PEAKFRAC). No mask-jitter
analysis: the cmws pipeline also does that, so the ratio favours this script.

    pip install astropy photutils
    python3 benches/compare/reduce_python.py CUBE.fits
"""
import argparse
import time
import numpy as np
from astropy.io import fits
from photutils.aperture import CircularAperture, aperture_photometry

Q, R, RAD, BORDER = 4.0, 12.0, 1.22, 8


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("cube")
    a = ap.parse_args()
    t0 = time.perf_counter()
    with fits.open(a.cube, memmap=False) as hdul:
        data = hdul[0].data
        peak_fraction = hdul[0].header["PEAKFRAC"]
        n, ny, nx = data.shape
        angles = np.deg2rad(15) + np.pi * np.arange(6) / 6
        offsets = []
        for t in angles:
            u = np.array([np.cos(t), np.sin(t)]) * R * Q
            offsets += [u, -u]
        offsets = np.array(offsets)
        yy, xx = np.mgrid[0:ny, 0:nx]
        cx0, cy0 = nx / 2, ny / 2
        window = np.hypot(xx - cx0, yy - cy0) <= 4 * Q
        border = np.ones((ny, nx), bool)
        border[BORDER:-BORDER, BORDER:-BORDER] = False
        metrics = np.empty((n, 6))
        strehl = np.empty(n)
        for i in range(n):
            img = data[i].astype(np.float64)
            img -= np.median(img[border])
            w = img * window
            cx, cy = (w * xx).sum() / w.sum(), (w * yy).sum() / w.sum()
            aps = CircularAperture(offsets + [cx, cy], r=RAD * Q)
            f = np.asarray(aperture_photometry(img, aps, method="exact")["aperture_sum"])
            metrics[i] = (f[0::2] - f[1::2]) / (f[0::2] + f[1::2])
            iy, ix = int(round(cy)), int(round(cx))
            strehl[i] = img[iy - 2:iy + 3, ix - 2:ix + 3].max() / img.sum() / peak_fraction
    dt = time.perf_counter() - t0
    print(f"python (astropy + photutils): {n} frames in {dt:.2f} s, {n / dt:.0f} frames/s "
          f"(median Strehl {np.median(strehl):.3f}, metric RMS {metrics.std():.3f})")


if __name__ == "__main__":
    main()
