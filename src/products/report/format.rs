//! Numbers as a report shows them: a measurement to the precision its error carries, other
//! values to four significant figures, settings as written, and table headers with the
//! units their stages give.

/// `v` to `digits` significant figures, in plain notation from 1e-3 to 1e5 and in
/// scientific notation outside; `-` for NaN.
pub fn sig(v: f64, digits: usize) -> String {
    if v.is_nan() {
        return "-".into();
    }
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let magnitude = v.abs().log10().floor() as i32;
    if !(-3..5).contains(&magnitude) {
        return format!("{:.*e}", digits.saturating_sub(1), v);
    }
    let decimals = (digits as i32 - 1 - magnitude).max(0) as usize;
    format!("{v:.decimals$}")
}

/// `v ± e` with the error to two significant figures and the value to the same decimal
/// place; `v` to four figures without a finite error.
pub fn with_error(v: f64, e: f64) -> String {
    if v.is_nan() {
        return "-".into();
    }
    if !(e.is_finite() && e > 0.0) {
        return sig(v, 4);
    }
    let top = v.abs().max(e);
    let magnitude = top.log10().floor() as i32;
    // the error's second significant figure, relative to the larger of the two
    let place = e.log10().floor() as i32 - 1;
    if (-3..5).contains(&magnitude) {
        let decimals = (-place).max(0) as usize;
        return format!("{v:.decimals$} ± {e:.decimals$}");
    }
    // small or large: a common power of ten
    let scale = 10f64.powi(magnitude);
    let decimals = (magnitude - place).max(0) as usize;
    format!(
        "({:.decimals$} ± {:.decimals$})e{magnitude}",
        v / scale,
        e / scale
    )
}

/// A setting as written in its file: the shortest form that reads back as `v`.
pub fn setting(v: f64) -> String {
    format!("{v}")
}

/// A column's header: its name and, where it has one, its unit.
pub fn header(column: &str) -> String {
    match crate::reduce::stages::unit_of(column) {
        "" => column.to_string(),
        u => format!("{column} ({u})"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_carry_the_precision_of_their_errors() {
        assert_eq!(with_error(27.7231, 0.314), "27.72 ± 0.31");
        assert_eq!(with_error(2.00412, 0.0061), "2.0041 ± 0.0061");
        assert_eq!(with_error(-0.5, f64::NAN), "-0.5000");
        assert_eq!(with_error(1.301e-5, 9.4e-7), "(1.301 ± 0.094)e-5");
        assert_eq!(with_error(3.0e5, 2.5e3), "(3.000 ± 0.025)e5");
        assert_eq!(sig(162_300.0, 4), "1.623e5");
        assert_eq!(sig(0.118_12, 4), "0.1181");
        assert_eq!(sig(3.0e-6, 3), "3.00e-6");
        assert_eq!(setting(20.0), "20");
        assert_eq!(header("a_4"), "a_4 (rad RMS)");
        assert_eq!(header("frame"), "frame");
        assert_eq!(header("shift_x_px"), "shift_x_px (px)");
    }
}
