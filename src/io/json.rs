//! JSON products: pretty text with keys in sorted order (every product has been written so,
//! whatever the order of a struct's fields), and the serde helpers that read back numbers a
//! product writes as `null` (serde_json writes a NaN or an infinity as `null`).

use serde::{Deserialize, Deserializer, Serialize};

/// Pretty JSON of `value`, keys sorted.
pub fn to_text<T: Serialize>(value: &T) -> String {
    let v = serde_json::to_value(value).expect("product structs serialise");
    serde_json::to_string_pretty(&v).expect("JSON values serialise")
}

/// Reads `text` as a `T`, naming what went wrong.
pub fn from_text<T: for<'de> Deserialize<'de>>(text: &str) -> Result<T, String> {
    serde_json::from_str(text).map_err(|e| e.to_string())
}

/// A number that may have been written as `null` (NaN).
pub fn nan_from_null<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// A list of numbers, any of which may have been written as `null` (NaN).
pub fn nans_from_nulls<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    Ok(Vec::<Option<f64>>::deserialize(d)?
        .into_iter()
        .map(|v| v.unwrap_or(f64::NAN))
        .collect())
}

/// An optional list of numbers, any of which may have been written as `null` (NaN).
pub fn opt_nans_from_nulls<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Vec<f64>>, D::Error> {
    Ok(Option::<Vec<Option<f64>>>::deserialize(d)?
        .map(|v| v.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect()))
}

/// Rows of numbers, any of which may have been written as `null` (NaN).
pub fn nan_rows_from_nulls<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Vec<f64>>, D::Error> {
    Ok(Vec::<Vec<Option<f64>>>::deserialize(d)?
        .into_iter()
        .map(|r| r.into_iter().map(|v| v.unwrap_or(f64::NAN)).collect())
        .collect())
}

/// Pairs of numbers, any of which may have been written as `null` (NaN).
pub fn nan_pairs_from_nulls<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<(f64, f64)>, D::Error> {
    Ok(Vec::<(Option<f64>, Option<f64>)>::deserialize(d)?
        .into_iter()
        .map(|(a, b)| (a.unwrap_or(f64::NAN), b.unwrap_or(f64::NAN)))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Serialize, Deserialize)]
    struct Probe {
        z: f64,
        #[serde(deserialize_with = "nan_from_null")]
        a: f64,
        #[serde(deserialize_with = "nans_from_nulls")]
        m: Vec<f64>,
        #[serde(default, deserialize_with = "opt_nans_from_nulls")]
        o: Option<Vec<f64>>,
    }

    #[test]
    fn keys_come_out_sorted_and_nans_survive_the_round_trip() {
        let text = to_text(&Probe {
            z: 1.5,
            a: f64::NAN,
            m: vec![2.0, f64::INFINITY],
            o: Some(vec![f64::NAN]),
        });
        assert_eq!(
            text,
            "{\n  \"a\": null,\n  \"m\": [\n    2.0,\n    null\n  ],\n  \"o\": [\n    null\n  ],\n  \"z\": 1.5\n}"
        );
        let back: Probe = from_text(&text).unwrap();
        assert!(back.a.is_nan() && back.m[1].is_nan() && back.z == 1.5);
        assert!(back.o.unwrap()[0].is_nan());
        let absent: Probe = from_text("{\"z\": 1.0, \"a\": 1.0, \"m\": []}").unwrap();
        assert_eq!(absent.o, None);
        assert!(from_text::<Probe>("{\"z\": \"x\"}").is_err());
    }
}
