//! Normalised intensity differences per mode: Booth's (2003) type B, and type C with an
//! unbiased reference flux.

use super::photometry::Fluxes;
use crate::design::config::MetricKind;

/// `I_k` for every mode. For type C, `unbiased` is the flux an unbiased copy would have (the
/// zeroth-order core scaled to copy brightness).
pub fn normalised_difference(f: &Fluxes, kind: MetricKind, unbiased: f64) -> Vec<f64> {
    f.plus
        .iter()
        .zip(&f.minus)
        .map(|(&p, &m)| match kind {
            MetricKind::TypeB => (p - m) / (p + m),
            MetricKind::TypeC { gamma } => (p - m) / (p + gamma * unbiased + m),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_b_and_type_c_differ_by_the_reference_term() {
        let f = Fluxes {
            plus: vec![3.0, 1.0],
            minus: vec![1.0, 1.0],
            zeroth: 10.0,
            zeroth_peak: 1.0,
        };
        assert_eq!(
            normalised_difference(&f, MetricKind::TypeB, 0.0),
            vec![0.5, 0.0]
        );
        let c = normalised_difference(&f, MetricKind::TypeC { gamma: 0.5 }, 2.0);
        assert_eq!(c, vec![2.0 / 5.0, 0.0]);
    }
}
