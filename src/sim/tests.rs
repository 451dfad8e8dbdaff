//! The paper's closed-loop claims on the shipped sensors A and B (Sec. 3, Figs. 5-6).

use super::closed_loop::{equal_amplitudes, run};
use crate::sensing::ResponseMatrix;
use crate::sensing::Sensor;

use crate::test_support::{sensor_a, sensor_b};

fn assert_converges(name: &str, (s, rm): &(Sensor, ResponseMatrix), a: f64, signs: &[f64]) {
    let r = run(s, rm, &equal_amplitudes(a, signs), 0.8, 20);
    assert!(
        r.converged_at.is_some(),
        "sensor {name}, a = {a}, signs {signs:?}: final {}",
        r.final_residual()
    );
    // converged means diffraction-limited: Strehl within 1e-3 of the unaberrated sensor
    assert!(r.steps.last().unwrap().strehl > 0.999, "sensor {name}");
}

const MIXED: [f64; 6] = [1.0, -1.0, 1.0, 1.0, -1.0, -1.0];

#[test]
fn sensor_a_converges_from_one_radian_rms_per_mode_at_gain_0_8() {
    for signs in [[1.0; 6], MIXED] {
        assert_converges("A", sensor_a(), 1.0, &signs);
    }
}

#[test]
fn sensor_b_converges_from_the_papers_one_radian_fourier_amplitude_at_gain_0_8() {
    // The paper writes its Fourier modes as cos(n.x + c), unit amplitude: a_k = 1.0 there is
    // 1/sqrt(2) rad RMS in cmws's unit-RMS basis. (At 1.0 rad RMS sensor B does not
    // converge: the + copy's core nears the J0 zero at sqrt(2) (a + b) = 2.4 rad; see the
    // paper index.)
    for signs in [[1.0; 6], MIXED] {
        assert_converges("B", sensor_b(), std::f64::consts::FRAC_1_SQRT_2, &signs);
    }
}

#[test]
fn sensor_a_converges_within_seven_iterations_at_unit_gain_up_to_0_8_rad() {
    let (s, rm) = sensor_a();
    for a in [0.2, 0.4, 0.6, 0.8] {
        let r = run(s, rm, &equal_amplitudes(a, &[1.0; 6]), 1.0, 20);
        let at = r.converged_at.unwrap_or(usize::MAX);
        assert!(
            at <= 7,
            "a = {a}: converged at {:?}, final {}",
            r.converged_at,
            r.final_residual()
        );
    }
}
