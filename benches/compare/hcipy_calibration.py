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

from hcipy_hmws6 import hmws6

aperture, modes, phi_h, prop, masks = hmws6(17)


def metric(phase):
    wf = hc.Wavefront(aperture * np.exp(1j * (phi_h + phase)))
    img = prop(wf).power
    f = masks @ np.asarray(img)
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
