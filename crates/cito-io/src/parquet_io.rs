//! Parquet writing (atomic, deterministic) and reading.

use std::collections::HashSet;
use std::fs::File;
use std::path::Path;
use std::sync::Arc;

use arrow::array::{
    Array, ArrayRef, AsArray, BooleanArray, Float64Array, StringArray, UInt64Array,
};
use arrow::datatypes::{
    DataType, Field, Float32Type, Float64Type, Int8Type, Int16Type, Int32Type, Int64Type, Schema,
    UInt8Type, UInt16Type, UInt32Type, UInt64Type,
};
use arrow::record_batch::{RecordBatch, RecordBatchOptions};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::{ArrowWriter, ProjectionMask, arrow_writer::ArrowWriterOptions};
use parquet::basic::{Compression, Encoding, ZstdLevel};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use parquet::schema::types::ColumnPath;

use crate::error::IoError;
use crate::table::{Column, ColumnData, Table};

/// Maximum number of rows per Parquet row group.
pub const MAX_ROW_GROUP_ROWS: usize = 1 << 20;

/// ZSTD level used for every column.
pub const ZSTD_LEVEL: i32 = 1;

/// The footer key under which Arrow stores its own serialized schema. This
/// crate never writes it and hides it when reading, so it is reserved.
const ARROW_SCHEMA_KEY: &str = "ARROW:schema";

/// Writes `table` to `path` as Parquet, atomically.
///
/// The table is validated first: at least one column, unique names, equal
/// lengths, and no NaN or infinite `f64` value. Nothing touches the file
/// system unless validation passes. Missing parent directories are created.
/// The data goes to a temporary file `.<name>.tmp-<pid>-<n>` in the target's
/// directory, which is renamed over `path` once complete; on any failure the
/// temporary file is removed and an existing `path` is left as it was.
///
/// `metadata` pairs are stored, in order, as the Parquet footer's
/// `key_value_metadata` (the key `ARROW:schema` is reserved).
///
/// The output is deterministic: the same table and metadata always give the
/// same bytes.
pub fn write_parquet_atomic(
    path: &Path,
    table: &Table,
    metadata: &[(String, String)],
) -> Result<(), IoError> {
    stage_parquet(path, table, metadata)?.commit()
}

/// [`write_parquet_atomic`] up to the rename (see [`crate::atomic::Staged`]).
pub fn stage_parquet(
    path: &Path,
    table: &Table,
    metadata: &[(String, String)],
) -> Result<crate::atomic::Staged, IoError> {
    validate(path, table, metadata)?;
    let batch = to_record_batch(table).map_err(IoError::arrow(path))?;
    let props = writer_properties(table, metadata).map_err(IoError::parquet(path))?;

    crate::atomic::stage(path, |file| {
        let options = ArrowWriterOptions::new()
            .with_properties(props)
            // Footer key/value metadata is then exactly what the caller gave.
            .with_skip_arrow_metadata(true);
        let mut writer = ArrowWriter::try_new_with_options(file, batch.schema(), options)
            .map_err(IoError::parquet(path))?;
        writer.write(&batch).map_err(IoError::parquet(path))?;
        // `into_inner` writes the footer itself (calling `finish` first would make
        // it fail with "already finished") and hands the flushed file back.
        writer.into_inner().map_err(IoError::parquet(path))
    })
}

pub(crate) fn validate(
    path: &Path,
    table: &Table,
    metadata: &[(String, String)],
) -> Result<(), IoError> {
    let Some(first) = table.columns.first() else {
        return Err(IoError::NoColumns {
            path: path.to_path_buf(),
        });
    };
    let expected = first.data.len();
    let mut seen = HashSet::new();
    for col in &table.columns {
        if !seen.insert(col.name.as_str()) {
            return Err(IoError::DuplicateColumn {
                path: path.to_path_buf(),
                column: col.name.clone(),
            });
        }
        if col.data.len() != expected {
            return Err(IoError::LengthMismatch {
                path: path.to_path_buf(),
                column: col.name.clone(),
                len: col.data.len(),
                first_column: first.name.clone(),
                expected,
            });
        }
        if let ColumnData::F64(v) = &col.data
            && let Some((row, value)) = v
                .iter()
                .enumerate()
                .find_map(|(i, x)| x.filter(|x| !x.is_finite()).map(|x| (i, x)))
        {
            return Err(IoError::NonFinite {
                path: path.to_path_buf(),
                column: col.name.clone(),
                row,
                value,
            });
        }
    }
    if let Some((key, _)) = metadata.iter().find(|(k, _)| k == ARROW_SCHEMA_KEY) {
        return Err(IoError::ReservedMetadataKey {
            path: path.to_path_buf(),
            key: key.clone(),
        });
    }
    Ok(())
}

fn to_record_batch(table: &Table) -> Result<RecordBatch, arrow::error::ArrowError> {
    let mut fields = Vec::with_capacity(table.columns.len());
    let mut arrays: Vec<ArrayRef> = Vec::with_capacity(table.columns.len());
    for Column { name, data } in &table.columns {
        match data {
            ColumnData::U64(v) => {
                fields.push(Field::new(name, DataType::UInt64, false));
                arrays.push(Arc::new(UInt64Array::from(v.clone())));
            }
            ColumnData::F64(v) => {
                let has_null = v.iter().any(Option::is_none);
                fields.push(Field::new(name, DataType::Float64, has_null));
                let array = if has_null {
                    Float64Array::from(v.clone())
                } else {
                    Float64Array::from_iter_values(v.iter().map(|x| x.unwrap_or_default()))
                };
                arrays.push(Arc::new(array));
            }
            ColumnData::Bool(v) => {
                let has_null = v.iter().any(Option::is_none);
                fields.push(Field::new(name, DataType::Boolean, has_null));
                arrays.push(Arc::new(BooleanArray::from(v.clone())));
            }
            ColumnData::Str(v) => {
                fields.push(Field::new(name, DataType::Utf8, false));
                arrays.push(Arc::new(StringArray::from_iter_values(v)));
            }
        }
    }
    let schema = Arc::new(Schema::new(fields));
    let options = RecordBatchOptions::new().with_row_count(Some(table.num_rows()));
    RecordBatch::try_new_with_options(schema, arrays, &options)
}

fn writer_properties(
    table: &Table,
    metadata: &[(String, String)],
) -> Result<WriterProperties, parquet::errors::ParquetError> {
    let mut builder = WriterProperties::builder()
        .set_compression(Compression::ZSTD(ZstdLevel::try_new(ZSTD_LEVEL)?))
        .set_max_row_group_row_count(Some(MAX_ROW_GROUP_ROWS));
    for col in &table.columns {
        if let ColumnData::F64(_) = col.data {
            let cp = ColumnPath::from(col.name.as_str());
            builder = builder
                .set_column_dictionary_enabled(cp.clone(), false)
                .set_column_encoding(cp, Encoding::BYTE_STREAM_SPLIT);
        }
    }
    if !metadata.is_empty() {
        builder = builder.set_key_value_metadata(Some(
            metadata
                .iter()
                .map(|(k, v)| KeyValue::new(k.clone(), v.clone()))
                .collect(),
        ));
    }
    Ok(builder.build())
}

pub(crate) fn open_builder(path: &Path) -> Result<ParquetRecordBatchReaderBuilder<File>, IoError> {
    let file = File::open(path).map_err(IoError::io(path))?;
    ParquetRecordBatchReaderBuilder::try_new(file).map_err(IoError::parquet(path))
}

pub(crate) fn footer_metadata(
    builder: &ParquetRecordBatchReaderBuilder<File>,
) -> Vec<(String, String)> {
    builder
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .map(|kvs| {
            kvs.iter()
                .filter(|kv| kv.key != ARROW_SCHEMA_KEY)
                .map(|kv| (kv.key.clone(), kv.value.clone().unwrap_or_default()))
                .collect()
        })
        .unwrap_or_default()
}

/// Reads a Parquet file into a [`Table`] plus its footer key/value metadata
/// (in file order; an Arrow `ARROW:schema` entry, if any, is left out).
///
/// Supported column types are those [`write_parquet_atomic`] writes: unsigned
/// 64-bit integers, (nullable) 64-bit floats, (nullable) booleans and UTF-8
/// strings. Nulls are only allowed in float and boolean columns. Any other type is an
/// [`IoError::UnsupportedType`] naming the column. A file that is not
/// Parquet, truncated or corrupt gives an error naming it, never a panic.
pub fn read_parquet(path: &Path) -> Result<(Table, Vec<(String, String)>), IoError> {
    guard_panics(path, || read_parquet_inner(path))
}

/// Runs a reading function, turning a panic of the Parquet decoder (which
/// happens on some corrupt files) into [`IoError::Malformed`].
///
/// The closure only reads a file into fresh buffers that are dropped on
/// unwind, so no broken state can be observed afterwards.
pub(crate) fn guard_panics<T>(
    path: &Path,
    f: impl FnOnce() -> Result<T, IoError>,
) -> Result<T, IoError> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|payload| {
        let message = payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "decoder panicked".to_string());
        Err(IoError::Malformed {
            path: path.to_path_buf(),
            message,
        })
    })
}

fn read_parquet_inner(path: &Path) -> Result<(Table, Vec<(String, String)>), IoError> {
    let builder = open_builder(path)?;
    let metadata = footer_metadata(&builder);
    let schema = builder.schema().clone();

    let mut columns = Vec::with_capacity(schema.fields().len());
    for field in schema.fields() {
        let data = match field.data_type() {
            DataType::UInt64 => ColumnData::U64(Vec::new()),
            DataType::Float64 => ColumnData::F64(Vec::new()),
            DataType::Boolean => ColumnData::Bool(Vec::new()),
            DataType::Utf8 => ColumnData::Str(Vec::new()),
            other => {
                return Err(IoError::UnsupportedType {
                    path: path.to_path_buf(),
                    column: field.name().clone(),
                    data_type: other.to_string(),
                });
            }
        };
        columns.push(Column {
            name: field.name().clone(),
            data,
        });
    }

    let reader = builder.build().map_err(IoError::parquet(path))?;
    let mut row0 = 0usize;
    for batch in reader {
        let batch = batch.map_err(IoError::arrow(path))?;
        for (col, array) in columns.iter_mut().zip(batch.columns()) {
            let null_err = |i: usize| IoError::NullValue {
                path: path.to_path_buf(),
                column: col.name.clone(),
                row: row0 + i,
            };
            match &mut col.data {
                ColumnData::U64(out) => {
                    let a = array.as_primitive::<UInt64Type>();
                    if let Some(i) = first_null(a) {
                        return Err(null_err(i));
                    }
                    out.extend_from_slice(a.values());
                }
                ColumnData::F64(out) => {
                    out.extend(array.as_primitive::<Float64Type>().iter());
                }
                ColumnData::Bool(out) => {
                    out.extend(array.as_boolean().iter());
                }
                ColumnData::Str(out) => {
                    let a = array.as_string::<i32>();
                    if let Some(i) = first_null(a) {
                        return Err(null_err(i));
                    }
                    out.extend(a.iter().map(|x| x.unwrap_or_default().to_string()));
                }
            }
        }
        row0 += batch.num_rows();
    }
    Ok((Table { columns }, metadata))
}

fn first_null(a: &dyn Array) -> Option<usize> {
    a.logical_nulls()
        .and_then(|n| (0..n.len()).find(|&i| n.is_null(i)))
}

fn is_numeric(dt: &DataType) -> bool {
    matches!(
        dt,
        DataType::Int8
            | DataType::Int16
            | DataType::Int32
            | DataType::Int64
            | DataType::UInt8
            | DataType::UInt16
            | DataType::UInt32
            | DataType::UInt64
            | DataType::Float32
            | DataType::Float64
    )
}

/// Reads the named numeric columns of a Parquet file as `f64`.
///
/// Integer columns (8 to 64 bits, signed or not) and `Float32` are converted
/// to `f64` (64-bit integers beyond 2^53 lose precision). Nulls and NaN or
/// infinite values are errors naming the column and row.
pub(crate) fn read_parquet_numeric(path: &Path, names: &[&str]) -> Result<Vec<Vec<f64>>, IoError> {
    guard_panics(path, || read_parquet_numeric_inner(path, names))
}

fn read_parquet_numeric_inner(path: &Path, names: &[&str]) -> Result<Vec<Vec<f64>>, IoError> {
    let builder = open_builder(path)?;
    let schema = builder.schema().clone();
    let mut roots = Vec::with_capacity(names.len());
    for &name in names {
        let Some((idx, field)) = schema.column_with_name(name) else {
            return Err(IoError::MissingColumn {
                path: path.to_path_buf(),
                column: name.to_string(),
                available: schema.fields().iter().map(|f| f.name().clone()).collect(),
            });
        };
        if !is_numeric(field.data_type()) {
            return Err(IoError::UnsupportedType {
                path: path.to_path_buf(),
                column: name.to_string(),
                data_type: field.data_type().to_string(),
            });
        }
        roots.push(idx);
    }
    let mask = ProjectionMask::roots(builder.parquet_schema(), roots.iter().copied());
    let reader = builder
        .with_projection(mask)
        .build()
        .map_err(IoError::parquet(path))?;

    let mut out: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    let mut row0 = 0usize;
    for batch in reader {
        let batch = batch.map_err(IoError::arrow(path))?;
        for (k, &name) in names.iter().enumerate() {
            // The projected batch keeps file order, so look columns up by name.
            let array = batch
                .column_by_name(name)
                .expect("projected column present in batch");
            if let Some(i) = first_null(array.as_ref()) {
                return Err(IoError::NullValue {
                    path: path.to_path_buf(),
                    column: name.to_string(),
                    row: row0 + i,
                });
            }
            let start = out[k].len();
            append_as_f64(array.as_ref(), &mut out[k]);
            if let Some((i, &value)) = out[k][start..]
                .iter()
                .enumerate()
                .find(|(_, x)| !x.is_finite())
            {
                return Err(IoError::NonFinite {
                    path: path.to_path_buf(),
                    column: name.to_string(),
                    row: row0 + i,
                    value,
                });
            }
        }
        row0 += batch.num_rows();
    }
    Ok(out)
}

fn append_as_f64(array: &dyn Array, out: &mut Vec<f64>) {
    macro_rules! conv {
        ($t:ty) => {
            out.extend(
                array
                    .as_primitive::<$t>()
                    .values()
                    .iter()
                    .map(|&x| x as f64),
            )
        };
    }
    match array.data_type() {
        DataType::Int8 => conv!(Int8Type),
        DataType::Int16 => conv!(Int16Type),
        DataType::Int32 => conv!(Int32Type),
        DataType::Int64 => conv!(Int64Type),
        DataType::UInt8 => conv!(UInt8Type),
        DataType::UInt16 => conv!(UInt16Type),
        DataType::UInt32 => conv!(UInt32Type),
        DataType::UInt64 => conv!(UInt64Type),
        DataType::Float32 => conv!(Float32Type),
        DataType::Float64 => out.extend_from_slice(array.as_primitive::<Float64Type>().values()),
        other => unreachable!("type {other} was checked to be numeric"),
    }
}
