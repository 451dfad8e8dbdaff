//! Fixtures shared by the unit tests, each built once per test binary: the shipped designs'
//! sensors (an APP design costs seconds of Gerchberg-Saxton iterations in the test profile).

use crate::design::Design;
use crate::sensing::ResponseMatrix;
use crate::sensing::Sensor;
use std::path::PathBuf;
use std::sync::OnceLock;

/// The shipped design file `name` (in `data/designs/`).
pub fn design(name: &str) -> Design {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("data/designs")
        .join(name);
    Design::from_file(&p).unwrap()
}

fn built(d: &Design) -> (Sensor, ResponseMatrix) {
    let s = Sensor::build(d).unwrap();
    let rm = s.calibrate();
    (s, rm)
}

/// Sensor A (`cmws-zernike6-app180`) with its simulated response.
pub fn sensor_a() -> &'static (Sensor, ResponseMatrix) {
    static A: OnceLock<(Sensor, ResponseMatrix)> = OnceLock::new();
    A.get_or_init(|| built(&design("cmws-zernike6-app180.toml")))
}

/// Sensor B (`cmws-fourier6-app90`) with its simulated response.
pub fn sensor_b() -> &'static (Sensor, ResponseMatrix) {
    static B: OnceLock<(Sensor, ResponseMatrix)> = OnceLock::new();
    B.get_or_init(|| built(&design("cmws-fourier6-app90.toml")))
}

/// Iterations sensor A's APP is re-optimised through its hologram in the tests.
pub const COMPENSATE_ITERATIONS: usize = 100;

/// Sensor A with its APP re-optimised through the hologram ([`COMPENSATE_ITERATIONS`]), and
/// its design.
pub fn sensor_a_compensated() -> &'static (Sensor, Design) {
    static C: OnceLock<(Sensor, Design)> = OnceLock::new();
    C.get_or_init(|| {
        let mut d = design("cmws-zernike6-app180.toml");
        d.app.as_mut().unwrap().compensate_iterations = COMPENSATE_ITERATIONS;
        (Sensor::build(&d).unwrap(), d)
    })
}

/// `f` run on a rayon pool of `threads` threads: for the tests that the results do not
/// depend on the thread count.
pub fn on_threads<R: Send>(threads: usize, f: impl FnOnce() -> R + Send) -> R {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("a thread pool")
        .install(f)
}
