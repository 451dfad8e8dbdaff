//! Registration on frames made by the project's own optics: a design propagated onto a
//! detector grid whose scale and rotation differ from nominal.

use super::*;
use crate::design::config::LayoutSpec;
use crate::design::Design;
use crate::optics::focal::FocalGrid;
use crate::sensing::{Optics, Sensor};
use std::path::PathBuf;

fn design() -> Design {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/designs/hmws-zernike6.toml");
    Design::from_file(&p).unwrap()
}

/// A 192 x 192 detector image of `d` at `q` px per lambda/D, zeroth order at (96, 96).
fn image(d: &Design, q: f64) -> Array2<f64> {
    let s = Sensor::build(d).unwrap();
    let grid = FocalGrid {
        q,
        x0: -96,
        y0: -96,
        nx: 192,
        ny: 192,
    };
    s.psf(None, &grid, Optics::Full)
}

#[test]
fn the_geometry_solution_recovers_an_injected_rotation_and_scale() {
    let nominal = design();
    let LayoutSpec::Circular {
        radius_lod,
        start_angle_deg,
    } = nominal.layout.clone()
    else {
        panic!()
    };
    // the instrument rotates the focal plane by 2.5 degrees and samples 4.3 px per lambda/D
    let mut rotated = nominal.clone();
    rotated.layout = LayoutSpec::Circular {
        radius_lod,
        start_angle_deg: start_angle_deg + 2.5,
    };
    let img = image(&rotated, 4.3);
    let s = Sensor::build(&nominal).unwrap();
    let copies = reference_centroids(&s, 4.0);
    let g = solve_geometry(&img, &copies, 4.0, None).unwrap();
    // fitted to the design's own copy centroids: left are the pixelation of the centroid
    // windows and the small differences between the rotated and nominal holograms
    assert!(
        (g.rotation_rad.to_degrees() - 2.5).abs() < 0.05,
        "{}",
        g.rotation_rad.to_degrees()
    );
    assert!(
        (g.scale_px_per_lod / 4.3 - 1.0).abs() < 0.002,
        "{}",
        g.scale_px_per_lod
    );
    assert!(
        (g.offset_px.0 - 96.0).abs() < 0.05 && (g.offset_px.1 - 96.0).abs() < 0.05,
        "{:?}",
        g.offset_px
    );
}

#[test]
fn an_injected_subpixel_shift_is_recovered() {
    let d = design();
    let s = Sensor::build(&d).unwrap();
    let q = 4.0;
    let reference = Geometry {
        scale_px_per_lod: q,
        rotation_rad: 0.0,
        offset_px: (96.0, 96.0),
    };
    for (dx, dy) in [(0.3, -0.2), (-0.45, 0.15), (1.25, 0.7)] {
        // a tilt in the pupil moves the image by (dx, dy) pixels = (dx, dy)/q lambda/D
        let tilt =
            crate::optics::modes::ModeBasis::zernike(&s.grid, &[2, 3]).orthonormalised(&s.aperture);
        // Noll tip of 1 rad RMS moves the image by 2/pi lambda/D
        let k = std::f64::consts::PI / 2.0 / q;
        let phase = tilt.phase(&[dx * k, dy * k]);
        let grid = FocalGrid {
            q,
            x0: -96,
            y0: -96,
            nx: 192,
            ny: 192,
        };
        let frame = s.psf(Some(&phase), &grid, Optics::Full);
        let (mx, my) = frame_shift(&frame, &reference, 1.5, 0.0).unwrap();
        // a noiseless Airy core centroided within 1.5 lambda/D: biased by the truncated
        // wings by a few hundredths of a pixel at most
        assert!(
            (mx - dx).abs() < 0.05 && (my - dy).abs() < 0.05,
            "injected ({dx}, {dy}), got ({mx:.3}, {my:.3})"
        );
    }
}

#[test]
fn injected_shifts_in_noisy_frames_come_back_to_a_twentieth_of_a_pixel() {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Poisson};
    let d = design();
    let s = Sensor::build(&d).unwrap();
    let q = 4.0;
    let grid = FocalGrid {
        q,
        x0: -48,
        y0: -48,
        nx: 96,
        ny: 96,
    };
    let geometry = Geometry {
        scale_px_per_lod: q,
        rotation_rad: 0.0,
        offset_px: (48.0, 48.0),
    };
    let tilt =
        crate::optics::modes::ModeBasis::zernike(&s.grid, &[2, 3]).orthonormalised(&s.aperture);
    let k = std::f64::consts::FRAC_PI_2 / q;
    let reference = s.psf(None, &grid, Optics::Full);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    // 2e6 photons in the frame (a bright star in 20 ms) and a 20-count background
    let photons = 2e6 / reference.sum();
    let (mut sq_c, mut sq_x, mut n) = (0.0, 0.0, 0.0);
    for i in 0..12 {
        let (dx, dy) = ((i as f64 * 0.37).sin() * 1.7, (i as f64 * 0.61).cos() * 1.3);
        let clean = s.psf(Some(&tilt.phase(&[dx * k, dy * k])), &grid, Optics::Full);
        let noisy = clean.mapv(|v| {
            let mean = v * photons + 20.0;
            Poisson::new(mean).unwrap().sample(&mut rng)
        });
        let (cx, cy) = frame_shift(&noisy, &geometry, 1.5, 20.0).unwrap();
        let reference_counts = reference.mapv(|v| v * photons);
        let (xx, xy) = xcorr_shift(
            &noisy,
            &reference_counts,
            geometry.offset_px,
            12,
            (cx, cy),
            2,
            20.0,
        )
        .unwrap();
        sq_c += (cx - dx).powi(2) + (cy - dy).powi(2);
        sq_x += (xx - dx).powi(2) + (xy - dy).powi(2);
        n += 2.0;
    }
    let (rms_c, rms_x) = ((sq_c / n).sqrt(), (sq_x / n).sqrt());
    // the target of the reduction: 0.05 px RMS at high SNR. Photon noise alone on a 2e6
    // photon core is ~1e-3 px; what remains is the window truncation (centroid) and the
    // parabola's bias between integer lags (cross-correlation)
    assert!(rms_c < 0.05, "centroid RMS error {rms_c:.4} px");
    assert!(rms_x < 0.05, "cross-correlation RMS error {rms_x:.4} px");
}

#[test]
fn a_ghost_beside_the_star_is_left_out_of_the_centroid() {
    let q = 4.0;
    let star = image(&design(), q);
    // a reflection of a tenth of the light, 3 lambda/D (12 px) to the right of the star,
    // inside a 4 lambda/D window
    let mut frame = star.clone();
    let shifted = &star.slice(ndarray::s![.., ..180]) * 0.1;
    frame
        .slice_mut(ndarray::s![.., 12..])
        .zip_mut_with(&shifted, |f, g| *f += g);
    let geometry = Geometry {
        scale_px_per_lod: q,
        rotation_rad: 0.0,
        offset_px: (96.0, 96.0),
    };
    let plain = |img| frame_shift(img, &geometry, 4.0, 0.0).unwrap();
    let window = Window::about_star(&geometry, 4.0, &[(3.0, 0.0)], 1.5);
    let holed = |img| frame_shift_in(img, &geometry, &window, 0.0).unwrap();
    let (alone, ghosted) = (plain(&star), plain(&frame));
    // about a tenth of 12 px: measured 1.04 px
    assert!(ghosted.0 - alone.0 > 0.5, "{ghosted:?} against {alone:?}");
    // with the ghost's disc and its mirror image left out, what is left is the ghost's own
    // rings beyond 1.5 lambda/D of it (about 1 % of the star's light): measured 0.04 px
    let (alone_holed, ghosted_holed) = (holed(&star), holed(&frame));
    assert!(
        (ghosted_holed.0 - alone_holed.0).abs() < 0.1
            && (ghosted_holed.1 - alone_holed.1).abs() < 0.01,
        "{ghosted_holed:?} against {alone_holed:?}"
    );
    // the holes come in point-symmetric pairs, so the star alone hardly moves (its core is
    // not quite symmetric on the pixels: measured 0.01 px)
    assert!(
        (alone_holed.0 - alone.0).hypot(alone_holed.1 - alone.1) < 0.05,
        "{alone_holed:?} against {alone:?}"
    );
}
