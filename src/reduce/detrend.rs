//! Detrending a raw frame: refuse what is not an image of the sky (non-finite pixels, an
//! all-zero readout), subtract a dark (bias included) or the electronic offset, and repair
//! masked bad pixels from their good neighbours.

use ndarray::Array2;

/// Why a frame cannot be reduced at all, or `None` if it can.
pub fn unusable(image: &Array2<f64>) -> Option<String> {
    let bad = image.iter().filter(|v| !v.is_finite()).count();
    if bad > 0 {
        return Some(format!("{bad} non-finite pixels"));
    }
    if image.iter().all(|&v| v == 0.0) {
        return Some("empty frame (every pixel is zero)".into());
    }
    None
}

/// Median of the pixels within `width` of the frame's edges: the electronic offset where the
/// PSF's light has fallen to nothing (the corners of a 64 lambda/D frame).
pub fn border_level(image: &Array2<f64>, width: usize) -> f64 {
    let (ny, nx) = image.dim();
    let mut v: Vec<f64> = image
        .indexed_iter()
        .filter(|((y, x), _)| *y < width || *x < width || *y + width >= ny || *x + width >= nx)
        .map(|(_, &p)| p)
        .collect();
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    v.select_nth_unstable_by(mid, f64::total_cmp);
    v[mid]
}

/// Replaces every pixel flagged in `bad` by the median of its good 8-neighbours (left as is
/// when all of them are bad).
pub fn repair(image: &mut Array2<f64>, bad: &[(usize, usize)], mask: &Array2<bool>) {
    let (ny, nx) = image.dim();
    for &(y, x) in bad {
        let mut good: Vec<f64> = Vec::with_capacity(8);
        for dy in -1i64..=1 {
            for dx in -1i64..=1 {
                let (yy, xx) = (y as i64 + dy, x as i64 + dx);
                if (dy, dx) == (0, 0) || yy < 0 || xx < 0 || yy >= ny as i64 || xx >= nx as i64 {
                    continue;
                }
                let (yy, xx) = (yy as usize, xx as usize);
                if !mask[[yy, xx]] {
                    good.push(image[[yy, xx]]);
                }
            }
        }
        if !good.is_empty() {
            good.sort_by(f64::total_cmp);
            let n = good.len();
            image[[y, x]] = if n % 2 == 1 {
                good[n / 2]
            } else {
                0.5 * (good[n / 2 - 1] + good[n / 2])
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nan_and_empty_frames_are_named_and_good_ones_pass() {
        let mut img = Array2::from_elem((8, 8), 64.0);
        assert_eq!(unusable(&img), None);
        img[[2, 3]] = f64::NAN;
        img[[4, 4]] = f64::INFINITY;
        assert_eq!(unusable(&img).unwrap(), "2 non-finite pixels");
        assert!(unusable(&Array2::zeros((4, 4)))
            .unwrap()
            .contains("every pixel is zero"));
    }

    #[test]
    fn the_border_level_ignores_a_bright_centre_and_bad_pixels_are_repaired() {
        let mut img = Array2::from_elem((32, 32), 64.0);
        img.slice_mut(ndarray::s![4..28, 4..28]).fill(5000.0);
        assert_eq!(border_level(&img, 4), 64.0);
        let mut mask = Array2::from_elem((32, 32), false);
        img[[10, 10]] = 4095.0;
        img[[11, 10]] = 0.0;
        mask[[10, 10]] = true;
        mask[[11, 10]] = true;
        img[[9, 9]] = 4000.0;
        repair(&mut img, &[(10, 10), (11, 10)], &mask);
        // the six good neighbours of (10, 10): 4000 once, 5000 five times
        assert_eq!(img[[10, 10]], 5000.0);
        assert_eq!(img[[11, 10]], 5000.0);
    }
}
