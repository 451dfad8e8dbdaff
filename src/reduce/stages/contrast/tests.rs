//! The stage against the design model: on noise-free frames of sensor A, plain and with its
//! APP re-optimised through the hologram, the stage's contrast is `design build`'s
//! `dark_hole_mean_contrast_cmws` (and `_compensated`); the mask turned with the detector,
//! scaled with the wavelength, a background taken off, ghosts and zones.

use super::*;
use crate::optics::focal::FocalGrid;
use crate::reduce::stage::Origin;
use crate::sensing::Optics;
use crate::test_support::{sensor_a, sensor_a_compensated};

/// A noise-free 256 x 256 frame of `sensor` at 4 px per lambda0/D, the star on pixel
/// `(128, 128)` moved by `shift` px, read by the stage.
fn contrast_of(sensor: &Sensor, shift: (f64, f64)) -> DarkHole {
    contrast_with(sensor, shift, "", |_| {})
}

/// The same frame changed by `change` (in units of its unaberrated peak), read by the stage
/// of `params` (a pipeline file's stage table).
fn contrast_with(
    sensor: &Sensor,
    shift: (f64, f64),
    params: &str,
    change: impl Fn(&mut Array2<f64>),
) -> DarkHole {
    let mut f = frame_of(sensor, 4.0, shift);
    f.img /= f.top;
    change(&mut f.img);
    f.img *= f.top;
    read(sensor, &f, 0.0, params, 0.0)
}

/// A noise-free frame and what the stage is told about it.
struct Noiseless {
    img: Array2<f64>,
    q: f64,
    shift: (f64, f64),
    /// Its light, and the unaberrated PSF's on the detector with the star at the offset.
    flux: f64,
    total: f64,
    /// The on-axis intensity of the unaberrated PSF in the frame's units.
    top: f64,
}

/// `sensor`'s unaberrated PSF on a 256 x 256 detector at `q` px per lambda0/D, the star on
/// pixel `(128, 128)` moved by `shift` px, scaled to 1e6 of incident light.
fn frame_of(sensor: &Sensor, q: f64, shift: (f64, f64)) -> Noiseless {
    let g = geometry(q, 0.0);
    let frame = FocalGrid {
        q,
        x0: -128 - shift.0 as i64,
        y0: -128 - shift.1 as i64,
        nx: 256,
        ny: 256,
    };
    let img = sensor.psf(None, &frame, Optics::Full) * 1e6;
    Noiseless {
        flux: img.sum(),
        total: crate::reduce::stages::detector_psf(sensor, &g, (256, 256)).sum(),
        top: 1e6 * sensor.psf(None, &FocalGrid::centred(q, 0.0), Optics::Full)[[0, 0]],
        img,
        q,
        shift,
    }
}

fn geometry(q: f64, rotation_deg: f64) -> Geometry {
    Geometry {
        scale_px_per_lod: q,
        rotation_rad: rotation_deg.to_radians(),
        offset_px: (128.0, 128.0),
    }
}

/// `f` read by the stage of `params` at `rotation_deg`, `background` ADU already in it.
fn read(
    sensor: &Sensor,
    f: &Noiseless,
    rotation_deg: f64,
    params: &str,
    background: f64,
) -> DarkHole {
    let origin = Origin {
        file: "a.fits".into(),
        frame: 0,
        time_s: 0.0,
        group: None,
    };
    let mut r = FrameRecord::new(origin, f.img.clone());
    r.background = background;
    r.put(crate::reduce::stages::register::Shift(f.shift.0, f.shift.1));
    r.put(crate::reduce::stages::detrend::Flux(f.flux));
    let p: ContrastParams = toml::from_str(params).unwrap();
    Contrast::new("contrast", sensor, geometry(f.q, rotation_deg), &p, f.total)
        .unwrap()
        .run(&mut r)
        .unwrap();
    *r.get::<DarkHole>().unwrap()
}

#[test]
fn the_frames_dark_hole_is_the_designs_plain_and_compensated() {
    let plain = &sensor_a().0;
    let spec = plain.design.app.clone().unwrap();
    let design = crate::sensing::dark_hole::measure(plain, &spec, None).mean_cmws;
    let frame = contrast_of(plain, (0.0, 0.0));
    // the design's mean is over its picture grid about the star, normalised to the PSF at
    // the star; the frame's over the pixels the registered mask finds, less the copies'
    // apertures (none in this hole), over the unaberrated on-axis intensity at the frame's
    // flux. Both sample at 4 px per lambda/D with the star on a pixel: the same numbers to
    // rounding (measured equal to 4 digits); 1 %, a tenth of the 10 %, catches a
    // normalisation or mask that drifts apart
    assert!(
        (frame.contrast / design - 1.0).abs() < 0.01,
        "frame {:.3e}, design {design:.3e}",
        frame.contrast
    );
    // half the 180-degree hole from 2.7 to 6 lambda/D at 16 px per (lambda/D)^2
    let area = 0.5 * std::f64::consts::PI * (6.0f64.powi(2) - 2.7f64.powi(2)) * 16.0;
    assert!(
        (frame.pixels as f64 / area - 1.0).abs() < 0.05,
        "{}",
        frame.pixels
    );
    // the mask follows the star: a frame moved by whole pixels reads the same, but for the
    // share of the PSF's wings that leaves the 256-px detector as the star moves 3 px and so
    // lowers the frame's flux, the normalisation (printed: well under 1e-3)
    let moved = contrast_of(plain, (3.0, -2.0));
    println!("moved / centred: {}", moved.contrast / frame.contrast);
    assert!((moved.contrast / frame.contrast - 1.0).abs() < 1e-3);

    let (compensated, d) = sensor_a_compensated();
    let design_c =
        crate::sensing::dark_hole::measure(compensated, d.app.as_ref().unwrap(), None).mean_cmws;
    let frame_c = contrast_of(compensated, (0.0, 0.0));
    assert!(
        (frame_c.contrast / design_c - 1.0).abs() < 0.01,
        "frame {:.3e}, design {design_c:.3e}",
        frame_c.contrast
    );
    assert!(frame_c.contrast < 0.1 * frame.contrast);
    println!(
        "plain: frame {:.3e}, design {design:.3e}; compensated: frame {:.3e}, design {design_c:.3e}",
        frame.contrast, frame_c.contrast
    );
}

#[test]
fn a_design_without_an_app_has_no_dark_hole_to_measure() {
    let d = crate::test_support::design("hmws-zernike6.toml");
    let s = Sensor::build(&d).unwrap();
    let g = Geometry {
        scale_px_per_lod: 4.0,
        rotation_rad: 0.0,
        offset_px: (128.0, 128.0),
    };
    let p: ContrastParams = toml::from_str("").unwrap();
    let e = Contrast::new("contrast", &s, g, &p, 1.0).err().unwrap();
    assert!(
        e.value.contains("hmws-zernike6") && e.reason.contains("no APP"),
        "{e:?}"
    );
}

#[test]
fn a_zone_reads_the_mean_of_the_holes_pixels_inside_it() {
    let (s, _) = sensor_a_compensated();
    let zone = "zone = { centre_lod = [0.0, 4.0], radius_lod = 0.5 }";
    let plain = contrast_with(s, (0.0, 0.0), zone, |_| {});
    // a speckle of 1e-4 of the peak over the zone's pixels (counted independently: within
    // 2 px, 0.5 lambda/D at 4 px per lambda/D, of pixel (128, 144)) and none elsewhere; the
    // flux is the plain frame's, so the normalisation is unchanged
    let inside = |x: usize, y: usize| (x as f64 - 128.0).hypot(y as f64 - 144.0) <= 2.0;
    let lit = contrast_with(s, (0.0, 0.0), zone, |img| {
        for ((y, x), v) in img.indexed_iter_mut() {
            if inside(x, y) {
                *v += 1e-4;
            }
        }
    });
    let (z0, z1) = (plain.zone.unwrap(), lit.zone.unwrap());
    // the zone rises by the speckle to rounding; the hole by its share of the hole's pixels
    assert!((z1 - z0 - 1e-4).abs() < 1e-9, "{z0:.3e} -> {z1:.3e}");
    let n = (0..256 * 256).filter(|i| inside(i % 256, i / 256)).count() as f64;
    let share = 1e-4 * n / plain.pixels as f64;
    assert!(
        (lit.contrast - plain.contrast - share).abs() < 1e-9,
        "{} vs {share}",
        lit.contrast - plain.contrast
    );
    // the noise-free zone sits on the design's floor (2.7e-6 for this hole at (0, 4))
    assert!(z0 > 0.0 && z0 < 1e-5, "{z0:.3e}");
    assert!(contrast_of(s, (0.0, 0.0)).zone.is_none());
    // a zone outside the hole is refused, naming the key and value
    let p: ContrastParams =
        toml::from_str("zone = { centre_lod = [0.0, -4.0], radius_lod = 0.5 }").unwrap();
    let g = Geometry {
        scale_px_per_lod: 4.0,
        rotation_rad: 0.0,
        offset_px: (128.0, 128.0),
    };
    let e = Contrast::new("contrast", s, g, &p, 1.0).err().unwrap();
    assert!(
        e.key == "zone.centre_lod" && e.value.contains("-4.0") && e.reason.contains("outside"),
        "{e:?}"
    );
}

#[test]
fn the_mask_turns_with_the_detector_scales_with_the_wavelength_and_ignores_the_background() {
    let s = &sensor_a().0;
    let plain = frame_of(s, 4.0, (0.0, 0.0));
    let at = read(s, &plain, 0.0, "", 0.0);
    let close = |a: f64, b: f64, tol: f64| (a / b - 1.0).abs() < tol;
    // the detector turned 90 degrees: pixel (x, y) about the star holds what the sky puts
    // at focal (y, -x), the stage's convention (focal u = cos x + sin y, v = -sin x + cos y)
    let mut turned = Noiseless {
        img: Array2::zeros((256, 256)),
        ..frame_of(s, 4.0, (0.0, 0.0))
    };
    for ((y, x), v) in turned.img.indexed_iter_mut() {
        let (dx, dy) = (x as i64 - 128, y as i64 - 128);
        let (sy, sx) = (128 - dx, 128 + dy);
        if (0..256).contains(&sy) && (0..256).contains(&sx) {
            *v = plain.img[[sy as usize, sx as usize]];
        }
    }
    turned.flux = turned.img.sum();
    let right = read(s, &turned, 90.0, "", 0.0);
    // the same pixels (but for the one edge row that left the detector, 1e-9 of the light,
    // and pixels on the hole's edges that sin(pi/2)'s rounding may move): 0.1 %
    assert!(
        close(right.contrast, at.contrast, 1e-3),
        "{right:?} vs {at:?}"
    );
    // turned the wrong way, the mask lands on the APP's bright side: far brighter
    let wrong = read(s, &turned, -90.0, "", 0.0);
    assert!(wrong.contrast > 10.0 * at.contrast, "{wrong:?}");

    // 25 % redder: the PSF is the same in lambda/D, so 3.2 px per lambda0/D samples it as
    // 4 px per lambda0/D did at the design wavelength; the hole's radii scale with it
    let red = s.clone().observed_at(1.25 * s.design.wavelength_nm);
    let redder = read(&red, &frame_of(&red, 3.2, (0.0, 0.0)), 0.0, "", 0.0);
    assert_eq!(redder.pixels, at.pixels);
    assert!(
        close(redder.contrast, at.contrast, 1e-6),
        "{redder:?} vs {at:?}"
    );

    // a background the detrend stage measured is taken off every pixel
    let mut lifted = frame_of(s, 4.0, (0.0, 0.0));
    lifted.img += 7.5;
    let off = read(s, &lifted, 0.0, "", 7.5);
    assert!(close(off.contrast, at.contrast, 1e-9), "{off:?} vs {at:?}");
    let kept = read(s, &lifted, 0.0, "", 0.0);
    assert!(kept.contrast > at.contrast + 0.5 * 7.5 / plain.top * plain.total / plain.flux);
}

#[test]
fn a_ghost_in_the_hole_counts_unless_it_is_left_out() {
    let s = &sensor_a().0;
    // a ghost of 1e-3 of the peak over a disc of 3 px (0.75 lambda/D) at (0, 4.5) lambda/D,
    // pixel (128, 146); its pixels counted here, independently of the stage
    let ghost = |x: usize, y: usize| (x as f64 - 128.0).hypot(y as f64 - 146.0) <= 3.0;
    let lit = |img: &mut Array2<f64>| {
        for ((y, x), v) in img.indexed_iter_mut() {
            if ghost(x, y) {
                *v += 1e-3;
            }
        }
    };
    let n = (0..256 * 256).filter(|i| ghost(i % 256, i / 256)).count() as f64;
    let (plain, ghosted) = (
        contrast_with(s, (0.0, 0.0), "", |_| {}),
        contrast_with(s, (0.0, 0.0), "", lit),
    );
    let share = 1e-3 * n / plain.pixels as f64;
    assert!(
        ((ghosted.contrast - plain.contrast) / share - 1.0).abs() < 1e-6,
        "{} vs {share}",
        ghosted.contrast - plain.contrast
    );
    // left out by `exclude_lod` (the copies' apertures go through the same test): the hole
    // reads as if there were no ghost, less the disc's pixels (pi 4^2 = 50 of them)
    let out = "exclude_lod = [[0.0, 4.5]]\nexclude_radius_lod = 1.0";
    let (plain_out, ghosted_out) = (
        contrast_with(s, (0.0, 0.0), out, |_| {}),
        contrast_with(s, (0.0, 0.0), out, lit),
    );
    assert_eq!(ghosted_out, plain_out);
    let gone = plain.pixels - plain_out.pixels;
    assert!((45..=55).contains(&gone), "{gone}");
}
