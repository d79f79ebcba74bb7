//! # cito-io: Parquet and CSV in and out
//!
//! This is the only crate of the cito workspace that touches Arrow and
//! Parquet. Everything else sees a plain [`Table`] of named columns
//! ([`ColumnData::U64`], [`ColumnData::F64`] with `None` for missing values,
//! [`ColumnData::Bool`], [`ColumnData::Str`]) and these functions:
//!
//! * [`write_parquet_atomic`] writes a table plus key/value metadata;
//! * [`read_parquet`] reads such a file back;
//! * [`read_numeric_columns`] reads named numeric columns from a CSV or a
//!   Parquet file (chosen by the `.csv` / `.parquet` extension) as `f64`, for
//!   inputs such as observed data or reference curves;
//! * [`ReadTable::open`] reads any Parquet file for typed, converting column
//!   access: [`ReadTable::u64_column`] accepts every integer type,
//!   [`ReadTable::f64_column`] every float type, so files rewritten by pandas,
//!   polars or pyarrow (`Int64` steps, `Float32` values) read like cito's own.
//!
//! The [`schema`] module describes every table kind cito writes (`moments`,
//! `ensemble`, `paths`, `expectation`, `validation`, `calibration`): column
//! names, types, nullability and metadata keys, for writers and readers alike.
//!
//! Every error is an [`IoError`] that names the file, and the column, row or
//! line where that applies. Reading a file that is not Parquet, or is
//! truncated or corrupt, gives an error rather than a panic (the Parquet
//! decoder panics on some corrupt inputs; that panic is caught and reported
//! as [`IoError::Malformed`]).
//!
//! ## Encodings
//!
//! The output is dominated by floating-point statistics (means, quantiles,
//! moments per time step). Such values have nearly random low mantissa bits
//! but highly regular sign, exponent and high mantissa bytes from one row to
//! the next. `BYTE_STREAM_SPLIT` stores byte 0 of every value, then byte 1,
//! and so on, which puts those regular bytes side by side, where a general
//! compressor finds them; dictionary encoding is turned off for float
//! columns because distinct floats rarely repeat. All columns are then
//! compressed with ZSTD at level 1, which on such data compresses about as
//! well as the higher levels at a fraction of the CPU time (and decompresses
//! fast everywhere). Integer, boolean and string columns keep the Parquet
//! defaults (dictionary, falling back to plain; plain / RLE for booleans). An `F64`
//! column is written as a non-nullable `DOUBLE` when it has no `None`, and as
//! a nullable one otherwise. Row groups hold at most
//! [`MAX_ROW_GROUP_ROWS`] (2^20) rows.
//!
//! ## Guarantees of [`write_parquet_atomic`]
//!
//! * **Never a silent NaN**: a NaN or infinite value is refused with an error
//!   naming the column and row; so are columns of unequal length and
//!   duplicate column names. Validation happens before any file is created.
//! * **Atomic**: the file is written to a temporary `.<name>.tmp-<pid>-<n>`
//!   in the same directory, flushed to disk, and renamed over the target. A
//!   reader sees either the old file or the complete new one, never a partial
//!   file; on error the temporary file is removed and the old target is left
//!   untouched. Missing parent directories are created.
//! * **Deterministic**: the same table and metadata give identical bytes.
//!   No timestamp is written, the `created_by` string is fixed per library
//!   version, and Arrow's own serialized schema (the `ARROW:schema` footer
//!   entry) is not written, so the footer key/value metadata is exactly the
//!   caller's list, in the caller's order. Parquet's logical types keep the
//!   column types unambiguous without it (`UINT_64`, `DOUBLE`, `BOOLEAN`,
//!   `STRING`).
#![warn(missing_docs)]

mod atomic;
mod csv;
mod error;
mod parquet_io;
mod read_table;
pub mod schema;
mod table;

use std::path::Path;

pub use atomic::{
    Staged, check_writable, commit_all, remove_temporary_files, stage, write_atomically,
};
pub use csv::write_csv_atomic;
pub use error::IoError;
pub use parquet_io::{
    MAX_ROW_GROUP_ROWS, ZSTD_LEVEL, read_parquet, stage_parquet, write_parquet_atomic,
};
pub use read_table::ReadTable;
pub use schema::{ColumnSpec, ColumnType, SchemaError, TableKind};
pub use table::{Column, ColumnData, Table};

/// Read named numeric columns from a CSV (header row, comma separated, '#'
/// comment lines and blank lines skipped) or a Parquet file (chosen by
/// extension .csv / .parquet, else error). Returns one `Vec<f64>` per
/// requested name, in that order. Integer parquet columns are converted to
/// f64.
///
/// Whitespace around CSV fields is ignored and fields may be double-quoted.
/// Only the requested columns need to be numeric; every row must have as
/// many fields as the header. NaN and infinite values are refused in both
/// formats, as are Parquet nulls and empty CSV fields, with an error naming
/// the column and the row (Parquet, 0-based) or line (CSV, 1-based).
pub fn read_numeric_columns(path: &Path, names: &[&str]) -> Result<Vec<Vec<f64>>, IoError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("csv") => csv::read_csv_numeric(path, names),
        Some("parquet") => parquet_io::read_parquet_numeric(path, names),
        _ => Err(IoError::UnknownFormat {
            path: path.to_path_buf(),
        }),
    }
}
