//! Aperture functions on a pupil grid: circular, centrally obscured, with spiders, and an
//! off-axis circular sub-aperture (stop) of a larger telescope.
//!
//! A mask is 0/1 at pixel centres. The grid always spans the optic that defines D: the
//! telescope for a full pupil, the stop for a sub-aperture.

use super::grid::PupilGrid;
use ndarray::Array2;

/// A telescope pupil in metres: primary diameter, central obscuration and spiders.
#[derive(Debug, Clone, PartialEq)]
pub struct Telescope {
    pub diameter_m: f64,
    pub obscuration_m: f64,
    pub spider_count: usize,
    pub spider_width_m: f64,
    pub spider_angle_deg: f64,
}

impl Telescope {
    /// An unobscured circular telescope of the given diameter.
    pub fn circular(diameter_m: f64) -> Self {
        Self {
            diameter_m,
            obscuration_m: 0.0,
            spider_count: 0,
            spider_width_m: 0.0,
            spider_angle_deg: 0.0,
        }
    }

    /// The William Herschel Telescope: 4.2 m primary, 1.2 m central obscuration.
    pub fn wht() -> Self {
        Self {
            obscuration_m: 1.2,
            ..Self::circular(4.2)
        }
    }

    /// Whether the point `(x, y)` (metres from the telescope axis) transmits light.
    pub fn transmits(&self, x: f64, y: f64) -> bool {
        let r = x.hypot(y);
        if r > 0.5 * self.diameter_m || r < 0.5 * self.obscuration_m {
            return false;
        }
        let half_width = 0.5 * self.spider_width_m;
        (0..self.spider_count).all(|k| {
            let theta = self.spider_angle_deg.to_radians()
                + std::f64::consts::TAU * k as f64 / self.spider_count as f64;
            let (s, c) = theta.sin_cos();
            let along = x * c + y * s;
            let across = -x * s + y * c;
            along < 0.0 || across.abs() > half_width
        })
    }
}

/// A circular stop of `diameter_m` whose centre sits at `offset_m` from the telescope axis.
#[derive(Debug, Clone, PartialEq)]
pub struct Stop {
    pub diameter_m: f64,
    pub offset_m: (f64, f64),
}

/// The unobscured circular aperture inscribed in the grid.
pub fn circular(grid: &PupilGrid) -> Array2<f64> {
    grid.map(|x, y| f64::from(x.hypot(y) <= 0.5))
}

/// The full telescope pupil, the grid spanning its primary diameter.
pub fn telescope(grid: &PupilGrid, tel: &Telescope) -> Array2<f64> {
    let d = tel.diameter_m;
    grid.map(|x, y| f64::from(tel.transmits(x * d, y * d)))
}

/// A circular sub-aperture of the telescope, the grid spanning the stop diameter. Parts of the
/// obscuration or spiders that fall inside the stop are masked.
pub fn sub_aperture(grid: &PupilGrid, tel: &Telescope, stop: &Stop) -> Array2<f64> {
    let d = stop.diameter_m;
    let (ox, oy) = stop.offset_m;
    grid.map(|x, y| f64::from(x.hypot(y) <= 0.5 && tel.transmits(ox + x * d, oy + y * d)))
}

/// Number of transmitting pixels (the sum of the mask).
pub fn area_px(mask: &Array2<f64>) -> f64 {
    mask.sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn circular_area_approaches_pi_over_four() {
        let g = PupilGrid::new(256);
        let frac = area_px(&circular(&g)) / (256.0 * 256.0);
        // pixelation error of a digitised disc ~ perimeter/area ~ 1/N
        assert!(
            (frac - std::f64::consts::FRAC_PI_4).abs() < 2.0 / 256.0,
            "{frac}"
        );
    }

    #[test]
    fn wht_obscuration_removes_its_area_share() {
        let g = PupilGrid::new(256);
        let full = area_px(&circular(&g));
        let wht = area_px(&telescope(&g, &Telescope::wht()));
        let expected = 1.0 - (1.2f64 / 4.2).powi(2);
        assert!((wht / full - expected).abs() < 0.01, "{}", wht / full);
    }

    #[test]
    fn spiders_block_a_strip_of_their_width() {
        let g = PupilGrid::new(400);
        let tel = Telescope {
            spider_count: 4,
            spider_width_m: 0.1,
            ..Telescope::circular(4.0)
        };
        let open = area_px(&telescope(&g, &Telescope::circular(4.0)));
        let blocked = open - area_px(&telescope(&g, &tel));
        // four vanes of 2 m length and 0.1 m width; in pixels of (4 m / 400)^2
        let expected = 4.0 * 2.0 * 0.1 / (0.01 * 0.01);
        assert!(
            (blocked / expected - 1.0).abs() < 0.05,
            "{blocked} vs {expected}"
        );
    }

    #[test]
    fn off_axis_stop_avoids_the_obscuration_when_placed_clear() {
        let g = PupilGrid::new(128);
        let stop = Stop {
            diameter_m: 0.423,
            offset_m: (1.4, 0.0),
        };
        let sub = sub_aperture(&g, &Telescope::wht(), &stop);
        assert_eq!(area_px(&sub), area_px(&circular(&g)));
        let straddling = Stop {
            diameter_m: 0.423,
            offset_m: (0.6, 0.0),
        };
        assert!(area_px(&sub_aperture(&g, &Telescope::wht(), &straddling)) < area_px(&sub));
    }
}
