"""The 6-mode HMWS of data/designs/hmws-zernike6.toml built in HCIPy, shared by the HCIPy peers:
128 px pupil, Noll 4-9 Gram-Schmidt orthonormalised on the aperture, b = 0.7, s = pi/2, copies
on a circle of 12 lambda/D at 15 + 30 k degrees, apertures of 1.22 lambda/D, 4 px per lambda/D.
"""
import numpy as np
import hcipy as hc

N, Q, R, B, S = 128, 4, 12.0, 0.7, np.pi / 2


def hmws6(focal_airy):
    """(aperture, modes, hologram phase, propagator, aperture masks [+, -] per mode) onto a
    focal grid of +-focal_airy lambda/D."""
    pupil_grid = hc.make_pupil_grid(N, 1.0)
    aperture = hc.evaluate_supersampled(hc.make_circular_aperture(1.0), pupil_grid, 1) > 0
    modes = []
    for m in hc.make_zernike_basis(6, 1.0, pupil_grid, starting_mode=4):
        m = np.asarray(m) * aperture
        for o in modes:
            m = m - np.mean(m[aperture] * o[aperture]) * o
        modes.append(m / np.sqrt(np.mean(m[aperture] ** 2)))
    modes = np.array(modes)
    x, y = pupil_grid.x, pupil_grid.y
    angles = np.deg2rad(15) + np.pi * np.arange(6) / 6
    carriers = [(R * np.cos(t), R * np.sin(t)) for t in angles]
    H = sum(2 * np.cos(2 * np.pi * (ux * x + uy * y) + B * m)
            for (ux, uy), m in zip(carriers, modes))
    phi_h = np.where((H < 0) & aperture, S, 0.0)
    focal_grid = hc.make_focal_grid(Q, focal_airy)
    prop = hc.FraunhoferPropagator(pupil_grid, focal_grid)
    masks = np.array([hc.make_circular_aperture(2 * 1.22, (sg * ux, sg * uy))(focal_grid)
                      for ux, uy in carriers for sg in (1, -1)])
    return aperture, modes, phi_h, prop, masks
