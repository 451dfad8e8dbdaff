//! Tables as polars data frames, written to Parquet and CSV atomically.

use super::IoError;
use polars::prelude::*;
use std::path::Path;

/// Column-wise table builder.
#[derive(Default)]
pub struct Table {
    columns: Vec<Column>,
}

impl Table {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn f64(mut self, name: &str, values: Vec<f64>) -> Self {
        self.columns.push(Column::new(name.into(), values));
        self
    }

    pub fn i64(mut self, name: &str, values: Vec<i64>) -> Self {
        self.columns.push(Column::new(name.into(), values));
        self
    }

    pub fn bool(mut self, name: &str, values: Vec<bool>) -> Self {
        self.columns.push(Column::new(name.into(), values));
        self
    }

    pub fn str(mut self, name: &str, values: Vec<String>) -> Self {
        self.columns.push(Column::new(name.into(), values));
        self
    }

    pub fn frame(self) -> DataFrame {
        let height = self.columns.first().map_or(0, |c| c.len());
        DataFrame::new(height, self.columns).expect("columns of one length")
    }
}

fn table_err(path: &Path, e: impl std::fmt::Display) -> IoError {
    IoError::Table {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// Writes `df` as CSV (header row, full float precision).
pub fn write_csv(df: &mut DataFrame, path: &Path) -> Result<(), IoError> {
    let mut buf = Vec::new();
    CsvWriter::new(&mut buf)
        .finish(df)
        .map_err(|e| table_err(path, e))?;
    super::atomic::write_file(path, &buf)
}

/// Writes `df` as Parquet.
pub fn write_parquet(df: &mut DataFrame, path: &Path) -> Result<(), IoError> {
    write_parquet_with(df, path, Vec::new())
}

/// The file-metadata key under which [`write_parquet_with_units`] stores the columns' units.
pub const UNITS_KEY: &str = "cmws.units";

/// Writes `df` as Parquet with each column's unit from `unit_of` (columns without one are
/// left out) as a JSON object `{"column": "unit"}` under [`UNITS_KEY`] in the file's
/// key-value metadata (`pyarrow.parquet.read_metadata(path).metadata[b"cmws.units"]`).
pub fn write_parquet_with_units(
    df: &mut DataFrame,
    path: &Path,
    unit_of: impl Fn(&str) -> &'static str,
) -> Result<(), IoError> {
    let units: serde_json::Map<String, serde_json::Value> = df
        .get_column_names()
        .iter()
        .map(|c| (c.to_string(), unit_of(c)))
        .filter(|(_, u)| !u.is_empty())
        .map(|(c, u)| (c, serde_json::Value::from(u)))
        .collect();
    let units = serde_json::Value::Object(units).to_string();
    write_parquet_with(df, path, vec![(UNITS_KEY.to_string(), units)])
}

/// The units [`write_parquet_with_units`] stored in the Parquet file at `path` (empty for
/// a file without them).
pub fn read_units(path: &Path) -> Result<std::collections::BTreeMap<String, String>, IoError> {
    let f = std::fs::File::open(path).map_err(|e| IoError::file(path, e))?;
    let mut reader = ParquetReader::new(f);
    let meta = reader.get_metadata().map_err(|e| table_err(path, e))?;
    let text = meta
        .key_value_metadata()
        .as_ref()
        .and_then(|kv| kv.iter().find(|k| k.key == UNITS_KEY))
        .and_then(|k| k.value.clone());
    match text {
        None => Ok(Default::default()),
        Some(t) => serde_json::from_str(&t).map_err(|e| table_err(path, e)),
    }
}

fn write_parquet_with(
    df: &mut DataFrame,
    path: &Path,
    metadata: Vec<(String, String)>,
) -> Result<(), IoError> {
    let mut buf = Vec::new();
    let kv = (!metadata.is_empty()).then(|| KeyValueMetadata::from_static(metadata));
    ParquetWriter::new(&mut buf)
        .with_row_group_size(one_group(df.height()))
        .with_key_value_metadata(kv)
        .finish(df)
        .map_err(|e| table_err(path, e))?;
    super::atomic::write_file(path, &buf)
}

/// Rows of a row group when polars is left to choose.
const DEFAULT_GROUP_ROWS: usize = 512 * 512;

/// The row-group size for a table of `rows`: one group of them all where polars would
/// write one anyway (telling it so spares it gathering the single group from its chunks),
/// its own default otherwise.
fn one_group(rows: usize) -> Option<usize> {
    (rows > 0 && rows < DEFAULT_GROUP_ROWS).then_some(rows)
}

/// How many rows of the boolean `column` of `df` are true (0 for a table without rows).
pub fn true_count(df: &DataFrame, column: &str) -> PolarsResult<usize> {
    if df.height() == 0 {
        return Ok(0);
    }
    Ok(df.column(column)?.bool()?.sum().unwrap_or(0) as usize)
}

/// Reads a Parquet table.
pub fn read_parquet(path: &Path) -> Result<DataFrame, IoError> {
    let f = std::fs::File::open(path).map_err(|e| IoError::file(path, e))?;
    ParquetReader::new(f)
        .finish()
        .map_err(|e| table_err(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parquet_and_csv_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let mut df = Table::new()
            .i64("mode", vec![4, 4])
            .f64("x_lod", vec![1.5, -1.5])
            .str("name", vec!["Z4+".into(), "Z4-".into()])
            .frame();
        let p = dir.path().join("t.parquet");
        write_parquet(&mut df, &p).unwrap();
        let back = read_parquet(&p).unwrap();
        assert!(back.equals(&df));
        let c = dir.path().join("t.csv");
        write_csv(&mut df, &c).unwrap();
        let text = std::fs::read_to_string(c).unwrap();
        assert!(text.starts_with("mode,x_lod,name\n4,1.5,Z4+\n"), "{text}");
    }
}
