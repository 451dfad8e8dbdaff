//! `coadd.fits`: a reduction's registered co-add (every accepted frame of the stacks moved by
//! its whole-pixel shift, the background off, averaged), with the header an astronomer's
//! tools read: `BUNIT`, `NCOMBINE`, a linear WCS in lambda0/D about the star (`CRPIX`,
//! `CDELT`, the geometry's rotation as `PC`), the design and the pipeline's fingerprint.

use crate::io::fits::{write_image, Key};
use crate::io::IoError;
use crate::reduce::analysis::stacks::Coadd;
use crate::reduce::stages::register::geometry::Geometry;
use std::path::Path;

/// What the co-add's header says it came from.
pub struct Provenance<'a> {
    pub design: &'a str,
    pub wavelength_nm: f64,
    pub pipeline_file: &'a str,
    /// The reduction's fingerprint (`manifest.json`), 64 hex digits.
    pub fingerprint: &'a str,
}

/// The co-add's header: pixel `p` (1-based) is at `u = CDELT PC (p - CRPIX)` lambda0/D from
/// the star, `PC` undoing the geometry's rotation (`pixel = offset + scale R(rotation) u`).
pub fn header(c: &Coadd, g: &Geometry, from: &Provenance) -> Vec<Key> {
    let (sin, cos) = g.rotation_rad.sin_cos();
    let k = 1.0 / g.scale_px_per_lod;
    vec![
        Key::Str(
            "BUNIT",
            "ADU".into(),
            "mean registered frame above the background",
        ),
        Key::Int("NCOMBINE", c.frames as i64, "frames co-added"),
        Key::Str("DESIGN", from.design.into(), "cmws sensor design"),
        Key::Float("LAMBDA0", from.wavelength_nm, "design wavelength (nm)"),
        Key::Str("PIPELINE", from.pipeline_file.into(), "cmws pipeline file"),
        Key::Str(
            "PIPEFP",
            from.fingerprint.into(),
            "the reduction's fingerprint",
        ),
        Key::Str("CMWSVER", crate::VERSION.to_string(), "cmws version"),
        Key::Str("WCSNAME", "LAMBDA0/D".into(), "offsets from the star"),
        Key::Str("CTYPE1", "U_LOD".into(), "focal u in lambda0/D"),
        Key::Str("CTYPE2", "V_LOD".into(), "focal v in lambda0/D"),
        Key::Float("CRPIX1", c.star_px.0 + 1.0, "the star (1-based pixel)"),
        Key::Float("CRPIX2", c.star_px.1 + 1.0, "the star (1-based pixel)"),
        Key::Float("CRVAL1", 0.0, "the star"),
        Key::Float("CRVAL2", 0.0, "the star"),
        Key::Float("CDELT1", k, "lambda0/D per pixel"),
        Key::Float("CDELT2", k, "lambda0/D per pixel"),
        Key::Float("PC1_1", cos, "the geometry's rotation undone"),
        Key::Float("PC1_2", sin, "the geometry's rotation undone"),
        Key::Float("PC2_1", -sin, "the geometry's rotation undone"),
        Key::Float("PC2_2", cos, "the geometry's rotation undone"),
    ]
}

/// Writes `coadd.fits` at `path`.
pub fn write(c: &Coadd, g: &Geometry, from: &Provenance, path: &Path) -> Result<(), IoError> {
    write_image(path, &c.image, &header(c, g, from))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;

    fn key_f64(keys: &[Key], name: &str) -> f64 {
        keys.iter()
            .find_map(|k| match k {
                Key::Float(n, v, _) if *n == name => Some(*v),
                _ => None,
            })
            .unwrap()
    }

    #[test]
    fn the_wcs_takes_a_copys_pixel_back_to_its_focal_position() {
        let g = Geometry {
            scale_px_per_lod: 4.1,
            rotation_rad: 0.3,
            offset_px: (127.6, 130.2),
        };
        let c = Coadd {
            image: Array2::zeros((256, 256)),
            frames: 10,
            star_px: (127.9, 130.0),
        };
        let from = Provenance {
            design: "d",
            wavelength_nm: 650.0,
            pipeline_file: "p.toml",
            fingerprint: "f",
        };
        let keys = header(&c, &g, &from);
        let u = (8.0, -3.5);
        // the geometry's pixel of `u`, moved as the co-add's star moved
        let p = g.to_pixel(u);
        let p = (
            p.0 + c.star_px.0 - g.offset_px.0,
            p.1 + c.star_px.1 - g.offset_px.1,
        );
        // FITS: u_i = CDELT_i sum_j PC_ij (p_j + 1 - CRPIX_j), p 0-based
        let d = (
            p.0 + 1.0 - key_f64(&keys, "CRPIX1"),
            p.1 + 1.0 - key_f64(&keys, "CRPIX2"),
        );
        let w = |i: usize| {
            key_f64(&keys, &format!("CDELT{i}"))
                * (key_f64(&keys, &format!("PC{i}_1")) * d.0
                    + key_f64(&keys, &format!("PC{i}_2")) * d.1)
        };
        // rounding of a few products of numbers near 100
        assert!((w(1) - u.0).abs() < 1e-12 && (w(2) - u.1).abs() < 1e-12);
    }
}
