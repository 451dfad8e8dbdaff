"""The peer of `cmws convergence-map data/designs/hmws-zernike6.toml --amplitudes 0.1:1.5:15
--gains 0.1:1:10 --iterations 20` in HCIPy: the same design (128 px pupil, Noll 4-9
orthonormalised on the aperture, b = 0.7, s = pi/2, copies on a circle of 12 lambda/D,
apertures of 1.22 lambda/D at 4 px per lambda/D), calibrated with +-0.1 rad pokes, then 150
closed loops of 20 iterations (a perfect DM in the sensed modes, as cmws's closed loop), each
iteration one propagation onto a focal grid of +-14 lambda/D (112 x 112 px: the smallest square
holding every aperture) read for the copies' fluxes and the peak (Strehl). Whole script timed,
set-up included, as the cmws command is.

    pip install hcipy && python3 benches/compare/hcipy_convergence_map.py
"""
import time
t0 = time.perf_counter()
import numpy as np  # noqa: E402
import hcipy as hc  # noqa: E402

from hcipy_hmws6 import hmws6  # noqa: E402

aperture, modes, phi_h, prop, masks = hmws6(14)


def measure(coeffs):
    wf = hc.Wavefront(aperture * np.exp(1j * (phi_h + coeffs @ modes)))
    img = np.asarray(prop(wf).power)
    f = masks @ img
    return (f[0::2] - f[1::2]) / (f[0::2] + f[1::2]), img.max()


eye = np.eye(6)
G = np.array([(measure(0.1 * e)[0] - measure(-0.1 * e)[0]) / 0.2 for e in eye]).T
offset = measure(np.zeros(6))[0]
rec = np.linalg.pinv(G)
peak0 = measure(np.zeros(6))[1]
signs = np.ones(6)  # all positive, as cmws without --seed
converged = 0
for a in np.linspace(0.1, 1.5, 15):
    for g in np.linspace(0.1, 1.0, 10):
        res = a * signs
        done = False
        for it in range(21):  # every iteration is run, as cmws runs them
            metric, peak = measure(res)
            strehl = peak / peak0
            done = done or np.sqrt(np.sum(res ** 2)) < 1e-2
            res = res - g * (rec @ (metric - offset))
        converged += done
print(f"hcipy {hc.__version__}: convergence map 15 x 10 x 20, {converged} of 150 converged, "
      f"whole script {time.perf_counter() - t0:.2f} s")
