//! The wings of aberrated copies and of the aberrated zeroth order, measured on the design's
//! own PSFs and fitted as power laws of distance: the annealing screen's separation penalty.
//!
//! A closed loop starts from large aberrations, and there a copy's halo (and the far brighter
//! zeroth order's) reaches the neighbouring apertures long before the unaberrated Airy wings
//! do: the loop's capture range falls when copies are drawn together or brought near the
//! zeroth order, although the grating's terms are cleared. So the screen weighs a copy at
//! distance `d` from another copy, or from the zeroth order, by the halo that source throws
//! there when every sensed mode is aberrated by `amplitude_rad` (all signs positive, the
//! loop's hardest start), relative to a copy's unaberrated peak: the unit of the terms'
//! strengths, so that the two costs add.
//!
//! A copy of mode `i` is the pupil field with phase `phi + b_i Z_i` sent to its carrier, the
//! zeroth order the field with phase `phi` at the axis (scaled by the zeroth order's peak
//! over a copy's, measured on the hologram), so both halos are PSFs of the pupil, evaluated
//! point by point on rings about their centre and averaged over angle.

use super::FarField;
use crate::design::{ConfigError, Design};
use ndarray::Array2;

/// A halo's mean intensity at distance `d`: `level * (d / reference_lod)^-slope`, relative
/// to a copy's unaberrated peak.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Halo {
    pub level: f64,
    pub reference_lod: f64,
    pub slope: f64,
}

impl Halo {
    /// The halo's intensity at distance `d` (lambda0/D).
    pub fn at(&self, d: f64) -> f64 {
        self.level * (self.reference_lod / d.max(1e-6)).powf(self.slope)
    }

    /// The least-squares power law through `(d, intensity)` samples in log-log, its level
    /// quoted at `reference_lod`.
    fn fit(samples: &[(f64, f64)], reference_lod: f64) -> Self {
        let pts: Vec<(f64, f64)> = samples
            .iter()
            .filter(|s| s.1 > 0.0)
            .map(|&(d, i)| ((d / reference_lod).ln(), i.ln()))
            .collect();
        let n = pts.len() as f64;
        let (mx, my) = (
            pts.iter().map(|p| p.0).sum::<f64>() / n,
            pts.iter().map(|p| p.1).sum::<f64>() / n,
        );
        let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
        let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
        let slope = -sxy / sxx;
        Self {
            level: (my + slope * mx).exp(),
            reference_lod,
            slope,
        }
    }
}

/// The screen's separation penalty: the halos of an aberrated copy and of the aberrated
/// zeroth order, times `weight`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wings {
    pub copy: Halo,
    pub zeroth: Halo,
    /// The aberration per mode they were measured at (radians; 0 for the Airy default).
    pub amplitude_rad: f64,
    pub weight: f64,
}

impl Wings {
    /// The unaberrated Airy envelope, `level` at `reference_lod` falling as `d^-3`, for a
    /// pair of copies (each one's halo half of it) and for a copy and the zeroth order alike:
    /// the screen's penalty before the halos were measured.
    pub fn airy(level: f64, reference_lod: f64) -> Self {
        let halo = |level| Halo {
            level,
            reference_lod,
            slope: 3.0,
        };
        Self {
            copy: halo(0.5 * level),
            zeroth: halo(level),
            amplitude_rad: 0.0,
            weight: 1.0,
        }
    }

    /// The cost of two copies `d` apart: each one's halo on the other's aperture.
    pub fn between_copies(&self, d: f64) -> f64 {
        2.0 * self.weight * self.copy.at(d)
    }

    /// The cost of a copy `d` from the zeroth order: the zeroth order's halo on it.
    pub fn zeroth_on_copy(&self, d: f64) -> f64 {
        self.weight * self.zeroth.at(d)
    }

    /// The halos of `design` with its `+` carriers at `carriers`, every mode aberrated by
    /// `amplitude_rad`, fitted over `from_lod`-`to_lod` (see the module's docs).
    pub fn measure(
        design: &Design,
        carriers: &[(f64, f64)],
        amplitude_rad: f64,
        (from_lod, to_lod): (f64, f64),
    ) -> Result<Self, ConfigError> {
        let pupil = crate::design::pupil::Pupil::of(design)?;
        let maps = pupil.basis.maps();
        let aberration = maps
            .iter()
            .fold(Array2::<f64>::zeros(pupil.aperture.dim()), |acc, m| {
                acc + m * amplitude_rad
            });
        // the zeroth order's peak over the copies' mean peak, on the unaberrated hologram
        let hologram_field =
            FarField::of_hologram(design, &pupil, carriers, &design.biases_rad, maps);
        let zeroth_over_copy =
            hologram_field.intensity((0.0, 0.0)) / hologram_field.mean_copy_peak(carriers);
        let radii: Vec<f64> = (0..16)
            .map(|k| from_lod * (to_lod / from_lod).powf(k as f64 / 15.0))
            .collect();
        let ring_mean = |f: &FarField, d: f64| {
            (0..12)
                .map(|k| {
                    let t = std::f64::consts::TAU * (k as f64 + 0.5) / 12.0;
                    f.intensity((d * t.cos(), d * t.sin()))
                })
                .sum::<f64>()
                / 12.0
        };
        let zeroth_psf = FarField::new(&pupil.grid, &pupil.aperture, &aberration);
        let zeroth: Vec<(f64, f64)> = radii
            .iter()
            .map(|&d| (d, zeroth_over_copy * ring_mean(&zeroth_psf, d)))
            .collect();
        let mut copy = Vec::new();
        for (m, &b) in design.biases_rad.iter().enumerate() {
            let biased = |extra: f64| &maps[m] * b + &aberration * extra;
            let peak =
                FarField::new(&pupil.grid, &pupil.aperture, &biased(0.0)).intensity((0.0, 0.0));
            let halo = FarField::new(&pupil.grid, &pupil.aperture, &biased(1.0));
            copy.extend(radii.iter().map(|&d| (d, ring_mean(&halo, d) / peak)));
        }
        Ok(Self {
            copy: Halo::fit(&copy, from_lod),
            zeroth: Halo::fit(&zeroth, from_lod),
            amplitude_rad,
            weight: 1.0,
        })
    }
}

/// [`Wings`] tabulated every 1/64 lambda/D for the annealing's inner loop (a power law's
/// `powf` per copy pair per move was most of a 14-mode run), linearly interpolated: the
/// halos' curvature over a 1/64 step leaves relative errors below 1e-4 from 3 lambda/D on
/// (`h^2 p (p + 1) / 8 d^2` for slope `p` below 4), nearer than any two copies may be.
pub struct WingTable {
    copy: Vec<f64>,
    zeroth: Vec<f64>,
    wings: Wings,
}

/// The table's step (lambda0/D).
const TABLE_STEP_LOD: f64 = 1.0 / 64.0;

impl WingTable {
    /// The table of `wings` out to `reach_lod`; beyond it the power laws are evaluated.
    pub fn new(wings: Wings, reach_lod: f64) -> Self {
        let n = (reach_lod / TABLE_STEP_LOD).ceil() as usize + 2;
        let at = |f: &dyn Fn(f64) -> f64| (0..n).map(|k| f(k as f64 * TABLE_STEP_LOD)).collect();
        Self {
            copy: at(&|d| wings.between_copies(d)),
            zeroth: at(&|d| wings.zeroth_on_copy(d)),
            wings,
        }
    }

    fn lookup(table: &[f64], d: f64) -> Option<f64> {
        let x = d / TABLE_STEP_LOD;
        let k = x as usize;
        let (a, b) = (table.get(k)?, table.get(k + 1)?);
        Some(a + (b - a) * (x - k as f64))
    }

    /// [`Wings::between_copies`], tabulated.
    pub fn between_copies(&self, d: f64) -> f64 {
        Self::lookup(&self.copy, d).unwrap_or_else(|| self.wings.between_copies(d))
    }

    /// [`Wings::zeroth_on_copy`], tabulated.
    pub fn zeroth_on_copy(&self, d: f64) -> f64 {
        Self::lookup(&self.zeroth, d).unwrap_or_else(|| self.wings.zeroth_on_copy(d))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_power_law_is_fitted_back_and_larger_aberrations_throw_brighter_halos() {
        let truth = Halo {
            level: 0.02,
            reference_lod: 5.0,
            slope: 2.5,
        };
        let samples: Vec<(f64, f64)> = [5.0, 7.0, 11.0, 20.0]
            .iter()
            .map(|&d| (d, truth.at(d)))
            .collect();
        let fit = Halo::fit(&samples, 5.0);
        // exact samples of a power law: the fit is exact to rounding
        assert!((fit.slope - 2.5).abs() < 1e-12 && (fit.level - 0.02).abs() < 1e-14);

        let d = crate::test_support::design("hmws-zernike6.toml");
        let u = crate::design::layout::carrier_positions(&d.layout, 6);
        let small = Wings::measure(&d, &u, 0.2, (5.0, 24.0)).unwrap();
        let large = Wings::measure(&d, &u, 0.7, (5.0, 24.0)).unwrap();
        // the zeroth order carries about half the light, a copy a few per cent: its halo is
        // the brighter at every distance
        assert!(large.zeroth.at(6.0) > 3.0 * large.copy.at(6.0), "{large:?}");
        // more aberration scatters more light out of the core, at every distance looked at
        for r in [5.0, 8.0, 12.0] {
            assert!(
                large.copy.at(r) > small.copy.at(r),
                "{r}: {small:?} {large:?}"
            );
            assert!(large.zeroth.at(r) > small.zeroth.at(r), "{r}");
        }
        // halos fall with distance
        assert!(
            large.copy.slope > 0.5 && large.zeroth.slope > 0.5,
            "{large:?}"
        );
        // the table the annealing reads agrees with the power laws (interpolation error of a
        // 1/64 lambda/D step on d^-4: below 1e-4 relative from 3 lambda/D on), and beyond
        // its reach it evaluates them
        let table = WingTable::new(large, 30.0);
        for d in [3.0078, 5.013, 7.77, 12.5, 29.99, 45.0] {
            let (exact, got) = (large.between_copies(d), table.between_copies(d));
            assert!((got / exact - 1.0).abs() < 1e-4, "{d}: {got} vs {exact}");
            let (exact, got) = (large.zeroth_on_copy(d), table.zeroth_on_copy(d));
            assert!((got / exact - 1.0).abs() < 1e-4, "{d}: {got} vs {exact}");
        }
    }
}
