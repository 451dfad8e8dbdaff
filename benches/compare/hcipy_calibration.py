"""The 6-mode HMWS calibration (13 propagations: +-0.1 rad per mode and the reference) done
with HCIPy's matrix Fourier transform on the full focal region holding every copy, as a
reference point for cmws's `calibration/13_propagations` bench. Same design as
data/designs/hmws-zernike6.toml: 128 px pupil, Noll 4-9, b = 0.7, s = pi/2, copies on a
circle of 12 lambda/D, 4 px per lambda/D, apertures of 1.22 lambda/D.

    pip install hcipy && python3 benches/compare/hcipy_calibration.py
"""
import time
import numpy as np
import hcipy as hc

N, Q, R, B, S = 128, 4, 12.0, 0.7, np.pi / 2
pupil_grid = hc.make_pupil_grid(N, 1.0)
aperture = hc.evaluate_supersampled(hc.circular_aperture(1.0), pupil_grid, 1) > 0
modes = hc.make_zernike_basis(6, 1.0, pupil_grid, starting_mode=4)
modes = [m * aperture / np.sqrt(np.mean(m[aperture] ** 2)) for m in modes]
x, y = pupil_grid.x, pupil_grid.y
angles = np.deg2rad(15) + np.pi * np.arange(6) / 6
carriers = [(R * np.cos(t), R * np.sin(t)) for t in angles]
H = sum(2 * np.cos(2 * np.pi * (ux * x + uy * y) + B * m) for (ux, uy), m in zip(carriers, modes))
phi_h = np.where((H < 0) & aperture, S, 0.0)
focal_grid = hc.make_focal_grid(Q, 17)
prop = hc.FraunhoferPropagator(pupil_grid, focal_grid)
masks = []
for ux, uy in carriers:
    for sgn in (1, -1):
        masks.append(hc.circular_aperture(2 * 1.22, (sgn * ux, sgn * uy))(focal_grid))


def metric(phase):
    wf = hc.Wavefront(aperture * np.exp(1j * (phi_h + phase)))
    img = prop(wf).power
    f = np.array([np.sum(img * m) for m in masks])
    return (f[0::2] - f[1::2]) / (f[0::2] + f[1::2])


def calibrate():
    ref = metric(0)
    pokes = [[metric(a * m) for a in (-0.1, 0.1)] for m in modes]
    return np.array([(p[1] - p[0]) / 0.2 for p in pokes]).T, ref


calibrate()
runs = []
for _ in range(5):
    t0 = time.perf_counter()
    calibrate()
    runs.append(time.perf_counter() - t0)
print(f"hcipy {hc.__version__}: 6-mode calibration (13 propagations), median of 5: {np.median(runs) * 1e3:.1f} ms")
