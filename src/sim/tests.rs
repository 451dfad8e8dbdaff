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

/// The shipped scenario `name`'s static aberrations on `s`'s pupil: their Noll modes
/// (orthonormalised on the aperture) and coefficients.
fn static_ncpa(name: &str, s: &Sensor) -> (crate::optics::modes::ModeBasis, Vec<(usize, f64)>) {
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let file = root.join(format!("data/scenarios/{name}.toml"));
    let sc = super::scenario::Scenario::from_file(&file, false).unwrap();
    let ids: Vec<usize> = sc.static_aberrations.iter().map(|(j, _)| *j).collect();
    let basis =
        crate::optics::modes::ModeBasis::zernike(&s.grid, &ids).orthonormalised(&s.aperture);
    (basis, sc.static_aberrations)
}

/// The realistic scenario's NCPA on sensor A's compensated pupil, noise-free: the dark hole's
/// light above the design's floor from each radial order alone, and what perfect corrections
/// of Noll 4-9 and 4-17 leave. The hole (2.7-6 lambda/D) is fed by 2.7-6 cycles per pupil,
/// radial orders of about 5 and up; the sensed orders 2-3 reach it only through their wings.
#[test]
fn the_realistic_holes_light_comes_from_the_orders_no_zernike_sensor_senses() {
    use crate::optics::zernike::noll_to_nm;
    let s = &crate::test_support::sensor_a_compensated().0;
    let app = s.design.app.clone().unwrap();
    let (basis, ncpa) = static_ncpa("ncpa-realistic", s);
    let hole = |keep: &dyn Fn(usize) -> bool| {
        let c: Vec<f64> = ncpa
            .iter()
            .map(|&(j, a)| if keep(j) { a } else { 0.0 })
            .collect();
        crate::sensing::dark_hole::measure(s, &app, Some(&basis.phase(&c))).mean_cmws
    };
    let floor = hole(&|_| false);
    let all = hole(&|_| true);
    let mut by_order = Vec::new();
    for n in 2..=12 {
        let excess = hole(&|j| noll_to_nm(j).0 == n) - floor;
        by_order.push((n, excess));
    }
    let low = by_order
        .iter()
        .filter(|(n, _)| *n <= 3)
        .map(|x| x.1)
        .sum::<f64>();
    let total = by_order.iter().map(|x| x.1).sum::<f64>();
    let without_4_9 = hole(&|j| j > 9);
    let without_4_17 = hole(&|j| j > 17);
    println!(
        "floor {floor:.3e}, all {all:.3e}; perfect Noll 4-9 {:.3}x, 4-17 {:.3}x; excess by radial order {:?}; orders 2-3 {:.1} % of the orders' sum",
        all / without_4_9,
        all / without_4_17,
        by_order.iter().map(|(n, e)| format!("{n}: {e:.2e}")).collect::<Vec<_>>(),
        100.0 * low / total
    );
    // the hole's excess light (the orders' sum, their cross terms aside) comes mostly from
    // the orders a 6- or 14-mode sensor does not sense, so their perfect correction buys
    // little: under 1.2x for Noll 4-9, while correcting everything returns the floor
    assert!(low < 0.25 * total, "orders 2-3: {low:.3e} of {total:.3e}");
    assert!(all / without_4_9 < 1.2, "{}", all / without_4_9);
    assert!(all > 10.0 * floor);
}

/// The Fourier-zone design `d` under the realistic NCPA, noise-free, in the design model:
/// what its estimates make of the unsensed modes (its crosstalk, per sensed mode), and the
/// zone's mean contrast (radius 0.5 lambda/D about (0, 4) lambda/D) open, with the sensed
/// modes removed (the oracle), and where a loop that nulls its estimates leaves it (the
/// sensed modes at minus the crosstalk). Also the crosstalk of half the unsensed aberration.
struct ZoneModel {
    crosstalk: Vec<f64>,
    half: Vec<f64>,
    open: f64,
    oracle: f64,
    nulled: f64,
}

impl ZoneModel {
    fn of(d: &crate::design::Design) -> Self {
        use crate::optics::focal::FocalGrid;
        use crate::sensing::Optics;
        let s = Sensor::build(d).unwrap();
        let rm = s.calibrate();
        let (noll, ncpa) = static_ncpa("ncpa-realistic-fourier", &s);
        let c: Vec<f64> = ncpa.iter().map(|x| x.1).collect();
        let phi = noll.phase(&c);
        let unsensed = &phi - &s.basis.phase(&s.basis.project(&phi, &s.aperture));
        let crosstalk = |opd: &ndarray::Array2<f64>| rm.reconstruct(&s.metric(Some(opd)));
        let x = crosstalk(&unsensed);
        let half = crosstalk(&(&unsensed * 0.5));
        let closed = &unsensed - &s.basis.phase(&x);
        let grid = FocalGrid::centred(4.0, 7.0);
        let peak = s.psf(None, &FocalGrid::centred(4.0, 0.0), Optics::Full)[[0, 0]];
        let zone = |opd: &ndarray::Array2<f64>| {
            let psf = s.psf(Some(opd), &grid, Optics::Full);
            let (mut sum, mut n) = (0.0, 0);
            for ((j, i), v) in psf.indexed_iter() {
                if grid.u(i).hypot(grid.v(j) - 4.0) <= 0.5 {
                    sum += v / peak;
                    n += 1;
                }
            }
            sum / n as f64
        };
        Self {
            open: zone(&phi),
            oracle: zone(&unsensed),
            nulled: zone(&closed),
            crosstalk: x,
            half,
        }
    }

    fn rms(&self) -> f64 {
        self.crosstalk.iter().map(|v| v * v).sum::<f64>().sqrt()
    }

    fn say(&self, name: &str) {
        println!(
            "{name}: crosstalk {:.4?} (RMS {:.4} rad); zone open {:.2e}, oracle {:.2e} ({:.1}x), nulled {:.2e} ({:.1}x)",
            self.crosstalk,
            self.rms(),
            self.open,
            self.oracle,
            self.open / self.oracle,
            self.nulled,
            self.open / self.nulled
        );
    }
}

/// The shipped Fourier-zone sensor's loop is held by its linear crosstalk.
#[test]
fn the_fourier_zone_sensors_loop_is_held_by_its_linear_crosstalk() {
    let m = ZoneModel::of(&crate::test_support::design(
        "cmws-fourier-zone-app180-compensated.toml",
    ));
    m.say("shipped");
    let rms = m.rms();
    // linear: half the unsensed aberration, half the misreading, to its second-order terms
    // (a few % at 0.12 rad)
    for (a, h) in m.crosstalk.iter().zip(&m.half) {
        assert!((2.0 * h - a).abs() < 0.1 * rms, "{a} vs 2 x {h}");
    }
    // large enough to matter: 0.02 rad in all (printed), against the sensed modes' own
    // 0.04 rad of this NCPA
    assert!(rms > 0.01, "{rms}");
    // the oracle clears the zone 35x, the nulled loop 10x (the `cmws ncpa` loop without
    // turbulence measures both: reports/VALIDATION.md); the crosstalk costs the most of the gap
    let (open, oracle, nulled) = (m.open, m.oracle, m.nulled);
    assert!(open / oracle > 10.0, "oracle {}", open / oracle);
    assert!(
        open / nulled > 5.0 && nulled > 2.0 * oracle,
        "nulled {nulled:.2e}, oracle {oracle:.2e}"
    );
}

/// Sensing more of the zone's neighbouring frequencies does not buy back the crosstalk on a
/// 64 lambda/D detector: the 3 x 3 grid of frequencies about (0, 4) lambda/D (eighteen
/// modes) needs 36 copies, which fit 5 lambda/D apart only on a 30 lambda/D circle, and there
/// the aberrated copies' wings misread the unsensed NCPA more than the ten modes on 26 do.
#[test]
fn eighteen_fourier_modes_misread_the_unsensed_ncpa_more_than_the_shipped_ten() {
    let shipped = crate::test_support::design("cmws-fourier-zone-app180-compensated.toml");
    let text = std::fs::read_to_string(&shipped.source).unwrap();
    let points = [
        (0, 4),
        (1, 4),
        (-1, 4),
        (0, 5),
        (0, 3),
        (1, 5),
        (-1, 5),
        (1, 3),
        (-1, 3),
    ];
    let sensed: Vec<String> = (1..=points.len())
        .flat_map(|p| [format!("\"F{p}S\""), format!("\"F{p}C\"")])
        .collect();
    let listed: Vec<String> = points
        .iter()
        .map(|(x, y)| format!("[{x}.0, {y}.0]"))
        .collect();
    let grid9: String = text
        .lines()
        .map(|l| match l.split(" =").next() {
            Some("sensed") => format!("sensed = [{}]", sensed.join(", ")),
            Some("fourier_points_lod") => format!("fourier_points_lod = [{}]", listed.join(", ")),
            Some("radius_lod") => "radius_lod = 30.0".into(),
            _ => l.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n");
    let d = crate::design::Design::from_toml(&grid9, "grid9.toml").unwrap();
    assert_eq!(d.modes.len(), 18);
    let (ten, eighteen) = (ZoneModel::of(&shipped), ZoneModel::of(&d));
    ten.say("ten modes, 26 lambda/D");
    eighteen.say("eighteen modes, 30 lambda/D");
    // measured: 0.022 and 0.085 rad, the nulled zone 10.0x and 0.5x against oracles of 34.6x
    // and 26.4x; the bound leaves room for the APP's re-optimisation and the layout's details
    assert!(
        eighteen.rms() > 2.0 * ten.rms(),
        "{} vs {}",
        eighteen.rms(),
        ten.rms()
    );
    assert!(
        eighteen.oracle / eighteen.nulled < 0.5 * (ten.oracle / ten.nulled),
        "the nulled zone over the oracle's: {:.2} vs {:.2}",
        eighteen.oracle / eighteen.nulled,
        ten.oracle / ten.nulled
    );
}

/// The 14-mode Zernike sensor under the realistic NCPA, noise-free and without turbulence:
/// a loop at gain 0.5 on the design model. On the paper's 24 lambda/D circle (copies 5.4
/// lambda/D apart) the unsensed Noll 18-91 are misread by more than the sensed modes hold and
/// the loop runs away, as `cmws ncpa` measured it did; on the shipped 30 lambda/D circle it
/// converges below the open loop's residual.
#[test]
fn the_14_mode_loop_runs_away_on_the_papers_circle_and_converges_on_the_shipped_one() {
    use crate::design::config::LayoutSpec;
    let shipped = crate::test_support::design("cmws-zernike14-app180-compensated.toml");
    let mut papers = shipped.clone();
    if let LayoutSpec::Circular { radius_lod, .. } = &mut papers.layout {
        *radius_lod = 24.0;
    }
    let rms = |v: &[f64]| v.iter().map(|v| v * v).sum::<f64>().sqrt();
    let run = |d: &crate::design::Design| {
        let s = Sensor::build(d).unwrap();
        let rm = s.calibrate();
        let (noll, ncpa) = static_ncpa("ncpa-realistic-14", &s);
        let phi = noll.phase(&ncpa.iter().map(|x| x.1).collect::<Vec<_>>());
        let truth = s.basis.project(&phi, &s.aperture);
        let unsensed = &phi - &s.basis.phase(&truth);
        let crosstalk = rms(&rm.reconstruct(&s.metric(Some(&unsensed))));
        let mut command = vec![0.0; truth.len()];
        let mut residual = Vec::new();
        for _ in 0..30 {
            let e = rm.reconstruct(&s.metric(Some(&(&phi - &s.basis.phase(&command)))));
            command.iter_mut().zip(&e).for_each(|(c, e)| *c += 0.5 * e);
            let r: Vec<f64> = truth.iter().zip(&command).map(|(t, c)| t - c).collect();
            residual.push(rms(&r));
        }
        (rms(&truth), crosstalk, residual)
    };
    let (open, x24, r24) = run(&papers);
    let (_, x30, r30) = run(&shipped);
    println!("sensed {open:.3} rad; 24 lambda/D: crosstalk {x24:.3}, residual {r24:.3?}; 30 lambda/D: crosstalk {x30:.3}, residual {r30:.3?}");
    // measured: 0.18 rad of crosstalk against 0.075 in the sensed modes, the residual past
    // 0.8 rad within 15 iterations; at 30 lambda/D 0.048 rad, settling at 0.048 (the last
    // five iterations within 1e-3 of each other)
    assert!(x24 > open && r24.iter().any(|r| *r > 5.0 * open), "{r24:?}");
    assert!(x30 < open, "{x30}");
    let tail = &r30[25..];
    assert!(
        tail.iter().all(|r| *r < open && (r - tail[0]).abs() < 0.01),
        "{r30:?}"
    );
}
