use super::*;
use crate::optics::aperture;
use crate::optics::fft::FftCache;
use crate::optics::grid::PupilGrid;
use crate::optics::mft::Mft;
use crate::optics::modes::ModeBasis;
use crate::optics::propagate::{Band, Propagator, PupilPhase, Wavelength};

fn airy_propagator(n: usize, q: f64, half: f64, band: Band) -> (FocalGrid, Propagator) {
    let grid = PupilGrid::new(n);
    let focal = FocalGrid::centred(q, half);
    let p = Propagator::new(
        grid,
        aperture::circular(&grid),
        std::slice::from_ref(&focal),
        band,
    );
    (focal, p)
}

#[test]
fn airy_core_holds_83_8_percent_within_1_22_lambda_over_d() {
    let (focal, p) = airy_propagator(128, 8.0, 2.0, Band::monochromatic());
    let psf = &p.intensity(PupilPhase::default())[0];
    // Strehl units: the unaberrated pupil peaks at exactly 1 on axis
    assert!((strehl_at(psf, &focal, (0.0, 0.0)).unwrap() - 1.0).abs() < 1e-12);
    let ee = encircled_energy(psf, &focal, (0.0, 0.0), 1.22, p.total_flux());
    // Airy: 1 - J0^2 - J1^2 at the first null = 0.8378. Sampling error: midpoint quadrature
    // at q = 8 with 16x16 sub-pixel edge weights (< 1e-3) plus the 128 px digitised disc,
    // whose effect is second order because EE is stationary at the null (< 1e-3).
    assert!((ee - 0.838).abs() < 0.003, "EE(1.22) = {ee}");
}

#[test]
fn fft_and_mft_agree_on_the_same_grid() {
    let grid = PupilGrid::new(64);
    let amp = aperture::circular(&grid);
    let basis = ModeBasis::zernike(&grid, &[4, 7, 11]);
    let phase = basis.phase(&[0.4, -0.3, 0.2]);
    let focal = FocalGrid::fft_layout(2.0, 128);
    let p = Propagator::new(
        grid,
        amp,
        std::slice::from_ref(&focal),
        Band::monochromatic(),
    );
    let field = p.pupil_field(
        PupilPhase {
            geometric: None,
            opd_rad: Some(&phase),
        },
        1.0,
    );
    let (fgrid, fft_field) = FftCache::default().focal_field(&field, 2);
    assert_eq!(fgrid, focal);
    let mft_field = &Mft::new(&grid, &[focal], 1.0).forward(&field)[0];
    let peak = fft_field.iter().map(|c| c.norm_sqr()).fold(0.0, f64::max);
    let worst = fft_field
        .iter()
        .zip(mft_field.iter())
        .map(|(a, b)| (a.norm_sqr() - b.norm_sqr()).abs())
        .fold(0.0, f64::max);
    // same discrete sums evaluated two ways: only rounding separates them
    assert!(worst / peak < 1e-10, "{}", worst / peak);
}

#[test]
fn focal_scale_grows_with_wavelength() {
    let band = Band {
        wavelengths: vec![Wavelength {
            ratio: 2.0,
            weight: 1.0,
        }],
    };
    let (focal, p) = airy_propagator(128, 4.0, 4.0, band);
    let psf = &p.intensity(PupilPhase::default())[0];
    let ee = encircled_energy(psf, &focal, (0.0, 0.0), 2.44, p.total_flux());
    // the first null moves to 1.22 lambda/D = 2.44 lambda0/D; same quadrature error as above
    assert!((ee - 0.838).abs() < 0.003, "{ee}");
    assert!((strehl_at(psf, &focal, (0.0, 0.0)).unwrap() - 1.0).abs() < 1e-12);
}

#[test]
fn opd_phase_scales_with_inverse_wavelength_and_geometric_phase_does_not() {
    let grid = PupilGrid::new(64);
    let amp = aperture::circular(&grid);
    let defocus = ModeBasis::zernike(&grid, &[4])
        .orthonormalised(&amp)
        .phase(&[0.6]);
    let half_defocus = defocus.mapv(|v| 0.5 * v);
    let focal = FocalGrid::centred(4.0, 0.5);
    let strehl = |ratio: f64, phase: PupilPhase<'_>| {
        let band = Band {
            wavelengths: vec![Wavelength { ratio, weight: 1.0 }],
        };
        let p = Propagator::new(grid, amp.clone(), std::slice::from_ref(&focal), band);
        strehl_at(&p.intensity(phase)[0], &focal, (0.0, 0.0)).unwrap()
    };
    let opd = |m| PupilPhase {
        geometric: None,
        opd_rad: Some(m),
    };
    let geo = |m| PupilPhase {
        geometric: Some(m),
        opd_rad: None,
    };
    // OPD: 0.6 rad at lambda0 is 0.3 rad at 2 lambda0 (exact identity of the discrete sums)
    assert!((strehl(2.0, opd(&defocus)) - strehl(1.0, opd(&half_defocus))).abs() < 1e-12);
    // geometric: the same 0.6 rad at every wavelength
    assert!((strehl(2.0, geo(&defocus)) - strehl(1.0, geo(&defocus))).abs() < 1e-12);
    // and Marechal holds for this small error: S ~ exp(-sigma^2) to second order
    let s = strehl(1.0, opd(&half_defocus));
    assert!((s - (-0.09f64).exp()).abs() < 0.01, "{s}");
}

#[test]
fn radial_profile_of_the_airy_pattern_has_its_first_minimum_near_1_22() {
    let (focal, p) = airy_propagator(128, 8.0, 3.0, Band::monochromatic());
    let psf = &p.intensity(PupilPhase::default())[0];
    let prof = radial_profile(psf, &focal, (0.0, 0.0), 0.125, None);
    let first_min = prof
        .windows(3)
        .find(|w| w[1].mean < w[0].mean && w[1].mean < w[2].mean)
        .map(|w| w[1].radius_lod)
        .unwrap();
    // bins of 0.125 lambda/D: the minimum bin centre lies within one bin of 1.22
    assert!((first_min - 1.22).abs() <= 0.125, "{first_min}");
}
