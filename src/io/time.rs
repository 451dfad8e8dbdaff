//! UTC dates as FITS headers carry them (`DATE-OBS = 'YYYY-MM-DDThh:mm:ss[.fff]'`, no zone),
//! read and written through `jiff`, so an impossible date (month 13, 30 February, an hour
//! of 25, or a word) is refused rather than turned into a number.

use jiff::{SignedDuration, Timestamp};

fn parse(date: &str) -> Option<Timestamp> {
    let date = date.trim();
    let zoned = if date.ends_with('Z') {
        date.to_string()
    } else {
        format!("{date}Z")
    };
    zoned.parse::<Timestamp>().ok()
}

/// Seconds since 1970-01-01T00:00:00 UTC of an ISO 8601 date, or `None` if it is not one.
pub fn epoch_seconds(date: &str) -> Option<f64> {
    parse(date).map(|t| t.as_duration().as_secs_f64())
}

/// `date` plus `seconds`, written `YYYY-MM-DDThh:mm:ss.fff`, or `None` if `date` is not an
/// ISO 8601 date.
pub fn add_seconds(date: &str, seconds: f64) -> Option<String> {
    let t = parse(date)?
        .checked_add(SignedDuration::try_from_secs_f64(seconds).ok()?)
        .ok()?;
    let t = t.round(jiff::Unit::Millisecond).ok()?;
    Some(t.strftime("%Y-%m-%dT%H:%M:%S%.3f").to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates_advance_across_midnight_and_month_ends() {
        for (date, plus, then) in [
            ("2016-07-21T23:59:50", 15.5, "2016-07-22T00:00:05.500"),
            ("2016-02-28T12:00:00", 86400.0, "2016-02-29T12:00:00.000"),
            ("2015-12-31T23:00:00", 3600.0, "2016-01-01T00:00:00.000"),
            ("2016-07-21T22:05:13.250", 0.02, "2016-07-21T22:05:13.270"),
        ] {
            assert_eq!(
                add_seconds(date, plus).as_deref(),
                Some(then),
                "{date} + {plus}"
            );
        }
        assert_eq!(add_seconds("yesterday", 1.0), None);
    }

    #[test]
    fn epoch_seconds_are_utc_and_impossible_dates_are_refused() {
        assert_eq!(epoch_seconds("1970-01-02T00:00:00"), Some(86400.0));
        assert_eq!(
            epoch_seconds("2016-07-21T22:05:13.5"),
            Some(1_469_138_713.5)
        );
        for bad in [
            "yesterday",
            "2016-13-01T00:00:00",
            "2015-02-29T00:00:00",
            "2016-07-21T25:00:00",
            "2016-07-21",
        ] {
            assert_eq!(epoch_seconds(bad), None, "{bad}");
        }
    }
}
