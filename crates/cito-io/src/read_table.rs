//! Typed, tolerant reading of cito's tables: [`ReadTable`].
//!
//! cito writes counts and indices as `UInt64` and values as `Float64`, but a file
//! rewritten by pandas, polars or pyarrow comes back with `Int64` indices, perhaps
//! `Float32` values, every column nullable and missing floats as NaN. A
//! [`ReadTable`] holds every column as read and converts on request:
//! [`u64_column`](ReadTable::u64_column) accepts any integer type (refusing a
//! negative value or a null), [`f64_column`](ReadTable::f64_column) and
//! [`opt_f64_column`](ReadTable::opt_f64_column) any float or integer type,
//! [`str_column`](ReadTable::str_column) any string type (refusing a null). Every
//! error names the file and the column (and the row where one is at fault).

use std::path::{Path, PathBuf};

use arrow::array::{Array, AsArray};
use arrow::datatypes::{
    DataType, Float32Type, Float64Type, Int8Type, Int16Type, Int32Type, Int64Type, UInt8Type,
    UInt16Type, UInt32Type, UInt64Type,
};

use crate::error::IoError;
use crate::parquet_io::{footer_metadata, guard_panics, open_builder};
use crate::schema::ensemble::{self, Stats};
use crate::schema::{KIND_KEY, TableKind, meta};
use crate::table::{ColumnData, Table};

/// What [`ReadTable::u64_column`] accepts.
const INTEGER: &str = "an integer type (UInt8…UInt64 or Int8…Int64)";
/// What [`ReadTable::f64_column`] accepts.
const NUMBER: &str = "a float type (Float16, Float32, Float64) or an integer type";
/// What [`ReadTable::opt_bool_column`] accepts.
const BOOLEAN: &str = "Boolean";
/// What [`ReadTable::str_column`] accepts.
const STRING: &str = "a string type (Utf8, LargeUtf8 or Utf8View)";

/// A column's values, widened losslessly from their stored type.
#[derive(Debug, Clone)]
enum Values {
    Signed(Vec<Option<i64>>),
    Unsigned(Vec<Option<u64>>),
    Float(Vec<Option<f64>>),
    Bool(Vec<Option<bool>>),
    Str(Vec<Option<String>>),
    /// A type no accessor accepts (dates, binary, nested …): kept by name only.
    Other,
}

#[derive(Debug, Clone)]
struct ReadColumn {
    name: String,
    /// The stored (Arrow) type, for messages.
    data_type: String,
    values: Values,
}

/// A table read from a file (or wrapped from memory), with typed, converting
/// column accessors and its footer metadata.
#[derive(Debug, Clone)]
pub struct ReadTable {
    path: PathBuf,
    columns: Vec<ReadColumn>,
    rows: usize,
    metadata: Vec<(String, String)>,
}

impl ReadTable {
    /// Reads a Parquet file: every column, whatever its type (a column of a type no
    /// accessor accepts is an error only when asked for), and the footer key/value
    /// metadata in file order (without Arrow's `ARROW:schema`). A file that is not
    /// Parquet, truncated or corrupt gives an error naming it, never a panic.
    pub fn open(path: &Path) -> Result<ReadTable, IoError> {
        guard_panics(path, || open_inner(path))
    }

    /// Wraps an in-memory table, as if read from `path`, with its metadata.
    pub fn from_table(path: &Path, table: &Table, metadata: &[(String, String)]) -> ReadTable {
        let columns = table
            .columns
            .iter()
            .map(|c| {
                let (data_type, values) = match &c.data {
                    ColumnData::U64(v) => (
                        "UInt64",
                        Values::Unsigned(v.iter().map(|&x| Some(x)).collect()),
                    ),
                    ColumnData::F64(v) => ("Float64", Values::Float(v.clone())),
                    ColumnData::Bool(v) => ("Boolean", Values::Bool(v.clone())),
                    ColumnData::Str(v) => (
                        "Utf8",
                        Values::Str(v.iter().map(|x| Some(x.clone())).collect()),
                    ),
                };
                ReadColumn {
                    name: c.name.clone(),
                    data_type: data_type.to_string(),
                    values,
                }
            })
            .collect();
        ReadTable {
            path: path.to_path_buf(),
            columns,
            rows: table.num_rows(),
            metadata: metadata.to_vec(),
        }
    }

    /// The file it came from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The footer metadata, in file order.
    pub fn metadata(&self) -> &[(String, String)] {
        &self.metadata
    }

    /// The value of metadata key `key` (the first, if repeated).
    pub fn meta(&self, key: &str) -> Option<&str> {
        self.metadata
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }

    /// The `cito.kind` value.
    pub fn kind(&self) -> Option<&str> {
        self.meta(KIND_KEY)
    }

    /// Number of rows.
    pub fn num_rows(&self) -> usize {
        self.rows
    }

    /// Number of columns.
    pub fn num_columns(&self) -> usize {
        self.columns.len()
    }

    /// The column names, in file order.
    pub fn column_names(&self) -> Vec<&str> {
        self.columns.iter().map(|c| c.name.as_str()).collect()
    }

    /// Whether there is a column `name`.
    pub fn has_column(&self, name: &str) -> bool {
        self.columns.iter().any(|c| c.name == name)
    }

    /// The stored type of column `name` (Arrow's name, e.g. `Int64`).
    pub fn column_type(&self, name: &str) -> Option<&str> {
        self.find(name).map(|c| c.data_type.as_str())
    }

    fn find(&self, name: &str) -> Option<&ReadColumn> {
        self.columns.iter().find(|c| c.name == name)
    }

    fn get(&self, name: &str) -> Result<&ReadColumn, IoError> {
        self.find(name).ok_or_else(|| {
            if let Some((key, stats)) = self.omitted_by_stats(name) {
                return IoError::OmittedByStats {
                    path: self.path.clone(),
                    column: name.to_string(),
                    key,
                    stats: stats.name(),
                };
            }
            IoError::MissingColumn {
                path: self.path.clone(),
                column: name.to_string(),
                available: self.columns.iter().map(|c| c.name.clone()).collect(),
            }
        })
    }

    /// For an ensemble table of reduced statistics (`cito.stats` = `diag` or `mean`,
    /// `cito.control_stats` for the `u_cov_` columns) that leaves out the covariance
    /// column `name`: the metadata key and the level.
    pub fn omitted_by_stats(&self, name: &str) -> Option<(&'static str, Stats)> {
        if self.kind() != Some(TableKind::Ensemble.name()) || self.has_column(name) {
            return None;
        }
        let level = |key: &'static str| Some((key, Stats::from_name(self.meta(key)?)?));
        let (prefix, found) = if name.starts_with(ensemble::U_COV_PREFIX) {
            let found = level(meta::CONTROL_STATS).or_else(|| level(meta::STATS));
            (ensemble::U_COV_PREFIX, found)
        } else {
            (ensemble::COV_PREFIX, level(meta::STATS))
        };
        found.filter(|&(_, s)| s.omits(prefix, name))
    }

    fn wrong_type(&self, col: &ReadColumn, expected: &'static str) -> IoError {
        IoError::WrongType {
            path: self.path.clone(),
            column: col.name.clone(),
            data_type: col.data_type.clone(),
            expected,
        }
    }

    fn null(&self, col: &ReadColumn, row: usize) -> IoError {
        IoError::NullValue {
            path: self.path.clone(),
            column: col.name.clone(),
            row,
        }
    }

    /// Column `name` as non-negative integers: any integer type (UInt8…UInt64,
    /// Int8…Int64). A null, a negative value, or another type is an error naming
    /// the file and the column.
    pub fn u64_column(&self, name: &str) -> Result<Vec<u64>, IoError> {
        let col = self.get(name)?;
        match &col.values {
            Values::Unsigned(v) => v
                .iter()
                .enumerate()
                .map(|(row, x)| x.ok_or_else(|| self.null(col, row)))
                .collect(),
            Values::Signed(v) => v
                .iter()
                .enumerate()
                .map(|(row, x)| {
                    let x = x.ok_or_else(|| self.null(col, row))?;
                    u64::try_from(x).map_err(|_| IoError::NegativeValue {
                        path: self.path.clone(),
                        column: col.name.clone(),
                        row,
                        value: x,
                    })
                })
                .collect(),
            _ => Err(self.wrong_type(col, INTEGER)),
        }
    }

    /// Column `name` as numbers, `None` marking a missing value: a null, or a NaN
    /// (pandas writes missing floats as NaN). Accepts Float16/32/64 (widened
    /// exactly) and integer types (exact up to 2⁵³). An infinite value, or another
    /// type, is an error naming the file and the column.
    pub fn opt_f64_column(&self, name: &str) -> Result<Vec<Option<f64>>, IoError> {
        let col = self.get(name)?;
        let out: Vec<Option<f64>> = match &col.values {
            Values::Float(v) => v.iter().map(|x| x.filter(|x| !x.is_nan())).collect(),
            Values::Signed(v) => v.iter().map(|x| x.map(|x| x as f64)).collect(),
            Values::Unsigned(v) => v.iter().map(|x| x.map(|x| x as f64)).collect(),
            _ => return Err(self.wrong_type(col, NUMBER)),
        };
        if let Some((row, value)) = out
            .iter()
            .enumerate()
            .find_map(|(i, x)| x.filter(|x| x.is_infinite()).map(|x| (i, x)))
        {
            return Err(IoError::NonFinite {
                path: self.path.clone(),
                column: col.name.clone(),
                row,
                value,
            });
        }
        Ok(out)
    }

    /// Column `name` as numbers without missing values: as
    /// [`opt_f64_column`](Self::opt_f64_column), a null or NaN being an error.
    pub fn f64_column(&self, name: &str) -> Result<Vec<f64>, IoError> {
        let v = self.opt_f64_column(name)?;
        let col = self.get(name)?;
        v.into_iter()
            .enumerate()
            .map(|(row, x)| x.ok_or_else(|| self.null(col, row)))
            .collect()
    }

    /// Column `name` as flags, `None` marking a null. Only `Boolean` is accepted.
    pub fn opt_bool_column(&self, name: &str) -> Result<Vec<Option<bool>>, IoError> {
        let col = self.get(name)?;
        match &col.values {
            Values::Bool(v) => Ok(v.clone()),
            _ => Err(self.wrong_type(col, BOOLEAN)),
        }
    }

    /// Column `name` as strings: Utf8, LargeUtf8 or Utf8View. A null, or another
    /// type, is an error naming the file and the column.
    pub fn str_column(&self, name: &str) -> Result<Vec<String>, IoError> {
        let col = self.get(name)?;
        match &col.values {
            Values::Str(v) => v
                .iter()
                .enumerate()
                .map(|(row, x)| x.clone().ok_or_else(|| self.null(col, row)))
                .collect(),
            _ => Err(self.wrong_type(col, STRING)),
        }
    }
}

fn open_inner(path: &Path) -> Result<ReadTable, IoError> {
    let builder = open_builder(path)?;
    let metadata = footer_metadata(&builder);
    let schema = builder.schema().clone();
    let mut columns: Vec<ReadColumn> = schema
        .fields()
        .iter()
        .map(|f| {
            let values = match f.data_type() {
                DataType::Int8 | DataType::Int16 | DataType::Int32 | DataType::Int64 => {
                    Values::Signed(Vec::new())
                }
                DataType::UInt8 | DataType::UInt16 | DataType::UInt32 | DataType::UInt64 => {
                    Values::Unsigned(Vec::new())
                }
                DataType::Float16 | DataType::Float32 | DataType::Float64 => {
                    Values::Float(Vec::new())
                }
                DataType::Boolean => Values::Bool(Vec::new()),
                DataType::Utf8 | DataType::LargeUtf8 | DataType::Utf8View => {
                    Values::Str(Vec::new())
                }
                _ => Values::Other,
            };
            ReadColumn {
                name: f.name().clone(),
                data_type: f.data_type().to_string(),
                values,
            }
        })
        .collect();
    let reader = builder.build().map_err(IoError::parquet(path))?;
    let mut rows = 0usize;
    for batch in reader {
        let batch = batch.map_err(IoError::arrow(path))?;
        for (col, array) in columns.iter_mut().zip(batch.columns()) {
            append(array.as_ref(), &mut col.values).map_err(IoError::arrow(path))?;
        }
        rows += batch.num_rows();
    }
    Ok(ReadTable {
        path: path.to_path_buf(),
        columns,
        rows,
        metadata,
    })
}

/// Appends `array` (of the type `out` was chosen for) to `out`.
fn append(array: &dyn Array, out: &mut Values) -> Result<(), arrow::error::ArrowError> {
    macro_rules! widen {
        ($v:expr, $t:ty, $to:ty) => {
            $v.extend(
                array
                    .as_primitive::<$t>()
                    .iter()
                    .map(|x| x.map(|x| x as $to)),
            )
        };
    }
    match (out, array.data_type()) {
        (Values::Signed(v), DataType::Int8) => widen!(v, Int8Type, i64),
        (Values::Signed(v), DataType::Int16) => widen!(v, Int16Type, i64),
        (Values::Signed(v), DataType::Int32) => widen!(v, Int32Type, i64),
        (Values::Signed(v), DataType::Int64) => v.extend(array.as_primitive::<Int64Type>().iter()),
        (Values::Unsigned(v), DataType::UInt8) => widen!(v, UInt8Type, u64),
        (Values::Unsigned(v), DataType::UInt16) => widen!(v, UInt16Type, u64),
        (Values::Unsigned(v), DataType::UInt32) => widen!(v, UInt32Type, u64),
        (Values::Unsigned(v), DataType::UInt64) => {
            v.extend(array.as_primitive::<UInt64Type>().iter())
        }
        (Values::Float(v), DataType::Float16) => {
            let wide = arrow::compute::cast(array, &DataType::Float64)?;
            v.extend(wide.as_primitive::<Float64Type>().iter());
        }
        (Values::Float(v), DataType::Float32) => widen!(v, Float32Type, f64),
        (Values::Float(v), DataType::Float64) => {
            v.extend(array.as_primitive::<Float64Type>().iter())
        }
        (Values::Bool(v), DataType::Boolean) => v.extend(array.as_boolean().iter()),
        (Values::Str(v), DataType::Utf8) => v.extend(
            array
                .as_string::<i32>()
                .iter()
                .map(|x| x.map(str::to_string)),
        ),
        (Values::Str(v), DataType::LargeUtf8) => v.extend(
            array
                .as_string::<i64>()
                .iter()
                .map(|x| x.map(str::to_string)),
        ),
        (Values::Str(v), DataType::Utf8View) => {
            v.extend(array.as_string_view().iter().map(|x| x.map(str::to_string)))
        }
        _ => {}
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use arrow::array::{ArrayRef, Float32Array, Int8Array, Int64Array, StringArray, UInt16Array};
    use arrow::datatypes::{Field, Schema};
    use arrow::record_batch::RecordBatch;
    use parquet::arrow::ArrowWriter;
    use std::sync::Arc;

    /// Writes arbitrary Arrow columns (nullable, as pandas would) with plain Parquet.
    fn write(path: &Path, cols: Vec<(&str, ArrayRef)>) {
        let fields: Vec<Field> = cols
            .iter()
            .map(|(n, a)| Field::new(*n, a.data_type().clone(), true))
            .collect();
        let batch = RecordBatch::try_new(
            Arc::new(Schema::new(fields)),
            cols.into_iter().map(|c| c.1).collect(),
        )
        .unwrap();
        let file = std::fs::File::create(path).unwrap();
        let mut w = ArrowWriter::try_new(file, batch.schema(), None).unwrap();
        w.write(&batch).unwrap();
        w.close().unwrap();
    }

    fn fixture(dir: &Path) -> PathBuf {
        let p = dir.join("rewritten.parquet");
        write(
            &p,
            vec![
                (
                    "step",
                    Arc::new(Int64Array::from(vec![0, 1, 2])) as ArrayRef,
                ),
                ("small", Arc::new(Int8Array::from(vec![3, 4, 5]))),
                ("n", Arc::new(UInt16Array::from(vec![7, 8, 9]))),
                ("neg", Arc::new(Int64Array::from(vec![0, -3, 2]))),
                (
                    "gap",
                    Arc::new(Int64Array::from(vec![Some(1), None, Some(2)])),
                ),
                ("x32", Arc::new(Float32Array::from(vec![0.5, 1.25, -2.0]))),
                (
                    "x16",
                    arrow::compute::cast(
                        &Float32Array::from(vec![0.5_f32, 1.5, -2.0]),
                        &DataType::Float16,
                    )
                    .unwrap(),
                ),
                (
                    "nan",
                    Arc::new(arrow::array::Float64Array::from(vec![
                        Some(1.0),
                        Some(f64::NAN),
                        None,
                    ])),
                ),
                ("name", Arc::new(StringArray::from(vec!["a", "b", "c"]))),
            ],
        );
        p
    }

    #[test]
    fn integer_types_are_accepted_as_u64() {
        let dir = tempfile::tempdir().unwrap();
        let t = ReadTable::open(&fixture(dir.path())).unwrap();
        assert_eq!(t.num_rows(), 3);
        assert_eq!(t.column_type("step"), Some("Int64"));
        assert_eq!(t.u64_column("step").unwrap(), [0, 1, 2]);
        assert_eq!(t.u64_column("small").unwrap(), [3, 4, 5]);
        assert_eq!(t.u64_column("n").unwrap(), [7, 8, 9]);
        // Integers also read as numbers.
        assert_eq!(t.f64_column("step").unwrap(), [0.0, 1.0, 2.0]);
    }

    #[test]
    fn float_types_are_widened() {
        let dir = tempfile::tempdir().unwrap();
        let t = ReadTable::open(&fixture(dir.path())).unwrap();
        assert_eq!(t.f64_column("x32").unwrap(), [0.5, 1.25, -2.0]);
        assert_eq!(t.f64_column("x16").unwrap(), [0.5, 1.5, -2.0]);
        assert_eq!(t.opt_f64_column("nan").unwrap(), [Some(1.0), None, None]);
        let e = t.f64_column("nan").unwrap_err();
        assert!(matches!(e, IoError::NullValue { row: 1, .. }), "{e}");
    }

    #[test]
    fn negative_integer_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = fixture(dir.path());
        let t = ReadTable::open(&p).unwrap();
        let e = t.u64_column("neg").unwrap_err();
        assert!(
            matches!(
                e,
                IoError::NegativeValue {
                    row: 1,
                    value: -3,
                    ..
                }
            ),
            "{e:?}"
        );
        let msg = e.to_string();
        assert!(
            msg.contains("'neg'") && msg.contains("-3") && msg.contains("rewritten.parquet"),
            "{msg}"
        );
        let e = t.u64_column("gap").unwrap_err();
        assert!(matches!(e, IoError::NullValue { row: 1, .. }), "{e:?}");
    }

    #[test]
    fn string_and_float_columns_are_not_integers() {
        let dir = tempfile::tempdir().unwrap();
        let p = fixture(dir.path());
        let t = ReadTable::open(&p).unwrap();
        let e = t.u64_column("name").unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, IoError::WrongType { .. }), "{e:?}");
        assert!(
            msg.contains("'name'")
                && msg.contains("Utf8")
                && msg.contains("integer")
                && msg.contains("rewritten.parquet"),
            "{msg}"
        );
        assert!(matches!(
            t.u64_column("x32"),
            Err(IoError::WrongType { .. })
        ));
        assert!(matches!(
            t.f64_column("name"),
            Err(IoError::WrongType { .. })
        ));
        assert!(matches!(
            t.opt_bool_column("step"),
            Err(IoError::WrongType { .. })
        ));
        let e = t.f64_column("missing").unwrap_err();
        assert!(matches!(e, IoError::MissingColumn { .. }), "{e:?}");
    }

    #[test]
    fn a_string_step_column_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.parquet");
        write(
            &p,
            vec![
                (
                    "step",
                    Arc::new(StringArray::from(vec!["0", "1"])) as ArrayRef,
                ),
                (
                    "t",
                    Arc::new(arrow::array::Float64Array::from(vec![0.0, 0.1])),
                ),
            ],
        );
        let t = ReadTable::open(&p).unwrap();
        let e = t.u64_column("step").unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "column 'step' of {} has type Utf8, expected {INTEGER}",
                p.display()
            )
        );
        assert_eq!(t.f64_column("t").unwrap(), [0.0, 0.1]);
    }

    #[test]
    fn infinity_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("inf.parquet");
        write(
            &p,
            vec![(
                "v",
                Arc::new(Float32Array::from(vec![1.0, f32::INFINITY])) as ArrayRef,
            )],
        );
        let t = ReadTable::open(&p).unwrap();
        assert!(matches!(
            t.opt_f64_column("v"),
            Err(IoError::NonFinite { row: 1, .. })
        ));
    }

    #[test]
    fn cito_files_read_as_written() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.parquet");
        let mut t = Table::new();
        t.push_u64("step", vec![0, 1]);
        t.push_opt_f64("m", vec![None, Some(2.0)]);
        t.push_opt_bool("r", vec![Some(true), None]);
        let meta = vec![("cito.kind".to_string(), "ensemble".to_string())];
        crate::write_parquet_atomic(&p, &t, &meta).unwrap();
        let r = ReadTable::open(&p).unwrap();
        assert_eq!(r.kind(), Some("ensemble"));
        assert_eq!(r.metadata(), meta.as_slice());
        assert_eq!(r.column_names(), ["step", "m", "r"]);
        assert_eq!(r.u64_column("step").unwrap(), [0, 1]);
        assert_eq!(r.opt_f64_column("m").unwrap(), [None, Some(2.0)]);
        assert_eq!(r.opt_bool_column("r").unwrap(), [Some(true), None]);
        let m = ReadTable::from_table(&p, &t, &meta);
        assert_eq!(m.u64_column("step").unwrap(), [0, 1]);
        assert_eq!(m.opt_f64_column("m").unwrap(), [None, Some(2.0)]);
        assert_eq!(m.num_rows(), 2);
    }

    #[test]
    fn columns_left_out_by_the_stats_level_are_named_as_such() {
        let p = Path::new("e.parquet");
        let mut t = Table::new();
        t.push_opt_f64("cov_x1_x1", vec![Some(1.0)]);
        t.push_opt_f64("u_cov_a_a", vec![Some(1.0)]);
        t.push_opt_f64("u_cov_a_b", vec![Some(1.0)]);
        let m = |kv: &[(&str, &str)]| -> Vec<(String, String)> {
            kv.iter()
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .collect()
        };
        let kind = ("cito.kind", "ensemble");
        let diag = ReadTable::from_table(
            p,
            &t,
            &m(&[kind, ("cito.stats", "diag"), ("cito.control_stats", "full")]),
        );
        let e = diag.opt_f64_column("cov_x1_x2").unwrap_err();
        assert_eq!(
            e.to_string(),
            "no column 'cov_x1_x2' in e.parquet: the run kept `diag` statistics \
             (cito.stats = diag), which leave it out; rerun `cito run` with `--stats full`"
        );
        assert_eq!(e.path(), p);
        assert!(diag.f64_column("cov_x1_x1").is_ok());
        // The control columns follow cito.control_stats: a missing one is just missing.
        let e = diag.opt_f64_column("u_cov_b_b").unwrap_err();
        assert!(matches!(e, IoError::MissingColumn { .. }), "{e:?}");
        // Without cito.control_stats they follow cito.stats.
        let mean = ReadTable::from_table(p, &t, &m(&[kind, ("cito.stats", "mean")]));
        let e = mean.opt_f64_column("u_cov_b_b").unwrap_err();
        assert!(
            e.to_string()
                .contains("`mean` statistics (cito.stats = mean)"),
            "{e}"
        );
        assert_eq!(
            mean.omitted_by_stats("cov_x1_x2"),
            Some(("cito.stats", Stats::Mean))
        );
        // Full runs, other kinds and files without the key: the usual error.
        for meta in [
            m(&[kind, ("cito.stats", "full")]),
            m(&[("cito.kind", "moments"), ("cito.stats", "diag")]),
            m(&[kind]),
        ] {
            let r = ReadTable::from_table(p, &t, &meta);
            let e = r.opt_f64_column("cov_x1_x2").unwrap_err();
            assert!(matches!(e, IoError::MissingColumn { .. }), "{e:?}");
        }
    }

    #[test]
    fn not_parquet_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.parquet");
        std::fs::write(&p, b"step,t\n0,0\n").unwrap();
        let e = ReadTable::open(&p).unwrap_err();
        assert!(e.to_string().contains("x.parquet"), "{e}");
    }
}
