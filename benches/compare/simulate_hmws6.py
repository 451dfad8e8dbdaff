"""An independent simulation of the 6-mode HMWS (data/designs/hmws-zernike6.toml) written as
one FITS cube by astropy: the peer data the side-by-side reduction comparison reads. numpy
only, no cmws code: Noll 4-9 Zernikes on a 128 px pupil (Gram-Schmidt on the pixelated
aperture), the binary hologram of b = 0.7 rad, s = pi/2, carriers on a circle of 12 lambda/D
at 15 + 30 k degrees, an FFT padded to 4 px per lambda/D, 256 x 256 px frames.

Each frame has its own random aberration (0.1 rad RMS per mode) and tip-tilt jitter, Poisson
photon noise, a bias of 100 ADU and Gaussian read noise of 3 ADU, stored as uint16 (BITPIX 16,
BZERO 32768) with SAMPLING, CADENCE, EXPTIME and DATE-OBS in the header.

    python3 benches/compare/simulate_hmws6.py OUT.fits [--frames 2000] [--seed 1]
"""
import argparse
import time
import numpy as np
from astropy.io import fits
from math import factorial

N, Q, R, B, S = 128, 4, 12.0, 0.7, np.pi / 2
NOLL = [4, 5, 6, 7, 8, 9]
FRAME = 256


def noll_nm(j):
    n = 0
    while (n + 1) * (n + 2) // 2 < j:
        n += 1
    k = j - n * (n + 1) // 2 - 1
    ms = [m for m in range(n % 2, n + 1, 2) for _ in ((0,) if m == 0 else (0, 1))]
    m = ms[k]
    # Noll: even j carries cos (m > 0), odd j sin (m < 0)
    return n, (m if j % 2 == 0 or m == 0 else -m)


def zernike(j, rho, theta):
    n, m = noll_nm(j)
    am = abs(m)
    radial = sum(
        (-1) ** s * factorial(n - s) / (factorial(s) * factorial((n + am) // 2 - s)
                                        * factorial((n - am) // 2 - s)) * rho ** (n - 2 * s)
        for s in range((n - am) // 2 + 1))
    if m > 0:
        return radial * np.cos(am * theta)
    if m < 0:
        return radial * np.sin(am * theta)
    return radial


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    rng = np.random.default_rng(a.seed)
    c = (np.arange(N) - (N - 1) / 2) / (N / 2)
    x, y = np.meshgrid(c, c)
    rho, theta = np.hypot(x, y), np.arctan2(y, x)
    ap_mask = rho <= 1.0
    # Gram-Schmidt on the pixelated aperture, unit RMS there
    modes = []
    for j in NOLL:
        z = np.where(ap_mask, zernike(j, rho, theta), 0.0)
        for m in modes:
            z = z - np.mean(z[ap_mask] * m[ap_mask]) * m
        modes.append(z / np.sqrt(np.mean(z[ap_mask] ** 2)))
    angles = np.deg2rad(15) + np.pi * np.arange(6) / 6
    # pupil coordinates in units of D (x, y in [-0.5, 0.5]): a carrier u lambda/D is
    # exp(2 pi i u x)
    xd, yd = x / 2, y / 2
    H = sum(2 * np.cos(2 * np.pi * R * (np.cos(t) * xd + np.sin(t) * yd) + B * m)
            for t, m in zip(angles, modes))
    phi_h = np.where((H < 0) & ap_mask, S, 0.0)
    tip, tilt = 2 * np.pi * xd, 2 * np.pi * yd
    pad = N * Q
    lo = pad // 2 - FRAME // 2
    cube = np.empty((a.frames, FRAME, FRAME), dtype=np.uint16)
    photons = 1e6  # the brightest pixel near 23,000 ADU: no saturation
    # the unaberrated frame's peak pixel over its flux: the peer reduction's Strehl reference
    field = np.zeros((pad, pad), complex)
    field[:N, :N] = ap_mask * np.exp(1j * phi_h)
    perfect = (np.abs(np.fft.fftshift(np.fft.fft2(field))) ** 2)[lo:lo + FRAME, lo:lo + FRAME]
    peak_fraction = perfect.max() / perfect.sum()
    t0 = time.perf_counter()
    for i in range(a.frames):
        coeff = rng.normal(0.0, 0.1, len(modes))
        jit = rng.normal(0.0, 0.15, 2)  # lambda/D
        phase = phi_h + sum(cf * m for cf, m in zip(coeff, modes)) + jit[0] * tip + jit[1] * tilt
        field = np.zeros((pad, pad), complex)
        field[:N, :N] = ap_mask * np.exp(1j * phase)
        img = np.abs(np.fft.fftshift(np.fft.fft2(field))) ** 2
        img = img[lo:lo + FRAME, lo:lo + FRAME]
        img *= photons / img.sum()
        adu = rng.poisson(img) + 100.0 + rng.normal(0.0, 3.0, img.shape)
        cube[i] = np.clip(np.rint(adu), 0, 65535).astype(np.uint16)
    hdu = fits.PrimaryHDU(cube)
    hdu.header["SAMPLING"] = (float(Q), "pixels per lambda0/D")
    hdu.header["CADENCE"] = (50.0, "frames per second")
    hdu.header["EXPTIME"] = (0.02, "seconds")
    hdu.header["DATE-OBS"] = "2016-07-21T22:30:00"
    hdu.header["PEAKFRAC"] = (peak_fraction, "unaberrated peak pixel over flux")
    hdu.writeto(a.out, overwrite=True)
    print(f"{a.frames} frames of {FRAME} x {FRAME} uint16 in {time.perf_counter() - t0:.1f} s: {a.out}")


if __name__ == "__main__":
    main()
