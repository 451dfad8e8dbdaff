//! Response-matrix calibration (Eq. 9) and reconstruction (Eqs. 10, 13).
//!
//! `G_ij` is the least-squares slope of `I_i` against known amplitudes of mode `j` (the
//! unaberrated reference point included). It is inverted through its SVD: the plain inverse
//! when the condition number is below the limit, else a Moore-Penrose pseudo-inverse with the
//! singular values below `sigma_max / limit` dropped.

use crate::design::config::ReferenceKind;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use serde::Serialize;

/// A calibrated, inverted response matrix with its reference terms.
#[derive(Debug, Clone, Serialize)]
pub struct ResponseMatrix {
    /// `G[i][j] = dI_i / da_j` (per radian RMS).
    pub g: Vec<Vec<f64>>,
    #[serde(skip)]
    inverse: DMatrix<f64>,
    pub condition_number: f64,
    pub singular_values: Vec<f64>,
    /// Whether singular values were dropped (pseudo-inverse) or not (plain inverse).
    pub pseudo_inverse: bool,
    /// Metric of the unaberrated sensor (`I_ref`).
    pub reference_metric: Vec<f64>,
    /// Coefficients of the static (coronagraph) phase on the sensed modes (`a_c`).
    pub a_c: Vec<f64>,
    pub reference: ReferenceKind,
}

/// Runs a simulated calibration: `measure(coeffs)` returns the metric vector for an
/// aberration with the given modal coefficients.
pub struct Calibrator<'a> {
    pub n_modes: usize,
    pub amplitudes_rad: &'a [f64],
    pub condition_limit: f64,
    pub reference: ReferenceKind,
    pub a_c: Vec<f64>,
}

impl Calibrator<'_> {
    /// The `n_modes * amplitudes + 1` propagations, run in parallel; results do not depend
    /// on the thread count (each is independent and collected in order).
    pub fn run(&self, measure: impl Fn(&[f64]) -> Vec<f64> + Sync) -> ResponseMatrix {
        let n = self.n_modes;
        let jobs: Vec<(usize, f64)> = (0..n)
            .flat_map(|j| self.amplitudes_rad.iter().map(move |&a| (j, a)))
            .collect();
        let (reference_metric, pokes) = rayon::join(
            || measure(&vec![0.0; n]),
            || {
                jobs.par_iter()
                    .map(|&(j, a)| {
                        let mut c = vec![0.0; n];
                        c[j] = a;
                        measure(&c)
                    })
                    .collect::<Vec<_>>()
            },
        );
        let points: Vec<(usize, f64, Vec<f64>)> = jobs
            .iter()
            .zip(pokes)
            .map(|(&(j, a), m)| (j, a, m))
            .collect();
        self.fit(reference_metric, &points)
    }

    /// `G` from measured metrics: `points` are `(mode, amplitude, metric)`, any number per
    /// mode (repeated settings, or frames); `G_ij` is the least-squares slope of `I_i` over
    /// mode `j`'s points with the unaberrated `reference_metric` at zero.
    pub fn fit(
        &self,
        reference_metric: Vec<f64>,
        points: &[(usize, f64, Vec<f64>)],
    ) -> ResponseMatrix {
        let n = self.n_modes;
        let g = DMatrix::from_fn(n, n, |i, j| {
            let mut pts: Vec<(f64, f64)> = vec![(0.0, reference_metric[i])];
            pts.extend(points.iter().filter(|p| p.0 == j).map(|p| (p.1, p.2[i])));
            slope(&pts)
        });
        self.invert(g, reference_metric)
    }

    /// A response matrix from a known `G` (e.g. a stored empirical calibration).
    pub fn from_g(&self, g: &[Vec<f64>], reference_metric: Vec<f64>) -> ResponseMatrix {
        let n = self.n_modes;
        self.invert(DMatrix::from_fn(n, n, |i, j| g[i][j]), reference_metric)
    }

    fn invert(&self, g: DMatrix<f64>, reference_metric: Vec<f64>) -> ResponseMatrix {
        let svd = g.clone().svd(true, true);
        let sv: Vec<f64> = svd.singular_values.iter().copied().collect();
        let max = sv.iter().copied().fold(0.0, f64::max);
        let min = sv.iter().copied().fold(f64::INFINITY, f64::min);
        let condition_number = if min > 0.0 { max / min } else { f64::INFINITY };
        let pseudo_inverse = condition_number > self.condition_limit;
        let eps = if pseudo_inverse {
            max / self.condition_limit
        } else {
            0.0
        };
        let inverse = svd.pseudo_inverse(eps).expect("SVD computed with U and V");
        ResponseMatrix {
            g: (0..g.nrows())
                .map(|i| g.row(i).iter().copied().collect())
                .collect(),
            inverse,
            condition_number,
            singular_values: sv,
            pseudo_inverse,
            reference_metric,
            a_c: self.a_c.clone(),
            reference: self.reference,
        }
    }
}

/// Least-squares slope of `y` against `x`.
fn slope(pts: &[(f64, f64)]) -> f64 {
    let n = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    sxy / sxx
}

impl ResponseMatrix {
    /// What the projection reference (`a = G+ I - a_c`) reads on the unaberrated sensor:
    /// zero only if the static phase `a_c` lies in the linear range.
    pub fn projection_zero_point(&self, a_c: &[f64]) -> Vec<f64> {
        let i = DVector::from_column_slice(&self.reference_metric);
        (&self.inverse * i)
            .iter()
            .zip(a_c)
            .map(|(a, c)| a - c)
            .collect()
    }

    /// Modal coefficients (radians RMS) from a metric vector, with the configured reference.
    pub fn reconstruct(&self, metric: &[f64]) -> Vec<f64> {
        let i = DVector::from_column_slice(metric);
        match self.reference {
            ReferenceKind::Offset => {
                let d = i - DVector::from_column_slice(&self.reference_metric);
                (&self.inverse * d).iter().copied().collect()
            }
            ReferenceKind::Projection => (&self.inverse * i)
                .iter()
                .zip(&self.a_c)
                .map(|(a, c)| a - c)
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn calibrator(amplitudes: &[f64], limit: f64) -> Calibrator<'_> {
        Calibrator {
            n_modes: 2,
            amplitudes_rad: amplitudes,
            condition_limit: limit,
            reference: ReferenceKind::Offset,
            a_c: vec![0.0; 2],
        }
    }

    #[test]
    fn a_linear_sensor_is_calibrated_and_inverted_exactly() {
        // I = M a + c with a known M: the calibration must return M and invert it.
        let m = [[0.8, 0.1], [-0.2, 1.3]];
        let c = [0.05, -0.02];
        let amps = [-0.1, 0.1];
        let rm = calibrator(&amps, 1e6).run(|a| {
            (0..2)
                .map(|i| m[i][0] * a[0] + m[i][1] * a[1] + c[i])
                .collect()
        });
        for (row, want) in rm.g.iter().zip(&m) {
            for (g, w) in row.iter().zip(want) {
                assert!((g - w).abs() < 1e-12);
            }
        }
        assert!(!rm.pseudo_inverse);
        let truth = [0.3, -0.2];
        let metric: Vec<f64> = (0..2)
            .map(|i| m[i][0] * truth[0] + m[i][1] * truth[1] + c[i])
            .collect();
        let back = rm.reconstruct(&metric);
        assert!((back[0] - truth[0]).abs() < 1e-12 && (back[1] - truth[1]).abs() < 1e-12);
    }

    #[test]
    fn a_degenerate_sensor_falls_back_to_the_pseudo_inverse() {
        let amps = [-0.1, 0.1];
        // both modes give the same signal: rank one
        let rm = calibrator(&amps, 1e6).run(|a| vec![a[0] + a[1], 2.0 * (a[0] + a[1])]);
        assert!(rm.pseudo_inverse);
        assert!(rm.condition_number > 1e6);
        let back = rm.reconstruct(&[0.2, 0.4]);
        // minimum-norm solution splits the signal equally
        assert!((back[0] - 0.1).abs() < 1e-12 && (back[1] - 0.1).abs() < 1e-12);
    }
}
