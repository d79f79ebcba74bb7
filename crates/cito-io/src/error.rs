//! The crate's single error type.

use std::path::PathBuf;

/// Everything that can go wrong reading or writing a table.
///
/// Every variant carries the path of the file concerned; variants about a
/// particular column, row or line carry those too, so that the message alone
/// tells the user where to look. Rows are 0-based data-row indices; CSV lines
/// are 1-based physical line numbers in the file (comments and blank lines
/// count).
#[derive(Debug, thiserror::Error)]
pub enum IoError {
    /// An operating-system level I/O failure (open, create, read, rename, ...).
    #[error("I/O error on {}: {source}", path.display())]
    Io {
        /// The file (or directory) being accessed.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },

    /// The Parquet library rejected the file or the data (not a Parquet file,
    /// truncated file, corrupt page, ...).
    #[error("Parquet error on {}: {source}", path.display())]
    Parquet {
        /// The file being read or written.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: parquet::errors::ParquetError,
    },

    /// The Parquet decoder panicked on malformed input (it does so on some
    /// corrupt files instead of returning an error); the panic is caught and
    /// reported as this error.
    #[error("malformed Parquet file {}: {message}", path.display())]
    Malformed {
        /// The file being read.
        path: PathBuf,
        /// The decoder's panic message.
        message: String,
    },

    /// The Arrow library reported an error while building or decoding batches.
    #[error("Arrow error on {}: {source}", path.display())]
    Arrow {
        /// The file being read or written.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: arrow::error::ArrowError,
    },

    /// The table to write has no columns.
    #[error("refusing to write {}: the table has no columns", path.display())]
    NoColumns {
        /// The target file.
        path: PathBuf,
    },

    /// Columns of a table do not all have the same length.
    #[error(
        "column '{column}' has {len} rows but column '{first_column}' has {expected} \
         (writing {})",
        path.display()
    )]
    LengthMismatch {
        /// The target file.
        path: PathBuf,
        /// The column whose length differs.
        column: String,
        /// Its length.
        len: usize,
        /// The first column of the table, whose length is the reference.
        first_column: String,
        /// The reference length.
        expected: usize,
    },

    /// Two columns share a name.
    #[error("duplicate column name '{column}' in {}", path.display())]
    DuplicateColumn {
        /// The file being read or written.
        path: PathBuf,
        /// The duplicated name.
        column: String,
    },

    /// A NaN or infinite value was found where only finite numbers are allowed
    /// (anywhere when writing; in [`read_numeric_columns`](crate::read_numeric_columns)
    /// when reading Parquet).
    #[error("non-finite value {value} in column '{column}' at row {row} of {}", path.display())]
    NonFinite {
        /// The file being read or written.
        path: PathBuf,
        /// The column holding the value.
        column: String,
        /// The 0-based row index.
        row: usize,
        /// The offending value.
        value: f64,
    },

    /// A metadata key that this crate reserves was supplied.
    #[error("metadata key '{key}' is reserved (writing {})", path.display())]
    ReservedMetadataKey {
        /// The target file.
        path: PathBuf,
        /// The offending key.
        key: String,
    },

    /// A column has a type this crate cannot represent.
    #[error("column '{column}' of {} has unsupported type {data_type}", path.display())]
    UnsupportedType {
        /// The file being read.
        path: PathBuf,
        /// The column name.
        column: String,
        /// The column's (Arrow) data type, as text.
        data_type: String,
    },

    /// A column has a type the reader asked for cannot be read as (a string
    /// column read as integers, say).
    #[error("column '{column}' of {} has type {data_type}, expected {expected}", path.display())]
    WrongType {
        /// The file being read.
        path: PathBuf,
        /// The column name.
        column: String,
        /// The column's (Arrow) data type, as text.
        data_type: String,
        /// What the reader accepts.
        expected: &'static str,
    },

    /// A negative value in a column read as non-negative integers (a step or path
    /// index, a count).
    #[error(
        "column '{column}' of {} holds the negative value {value} at row {row}, expected a non-negative integer",
        path.display()
    )]
    NegativeValue {
        /// The file being read.
        path: PathBuf,
        /// The column name.
        column: String,
        /// The 0-based row index.
        row: usize,
        /// The value.
        value: i64,
    },

    /// A requested column does not exist.
    #[error(
        "no column '{column}' in {} (available: {})",
        path.display(),
        format_names(available)
    )]
    MissingColumn {
        /// The file being read.
        path: PathBuf,
        /// The requested name.
        column: String,
        /// The column names the file does have.
        available: Vec<String>,
    },

    /// A covariance column an ensemble table leaves out by its level of statistics
    /// (`cito run --stats diag` or `mean`, metadata `cito.stats`).
    #[error(
        "no column '{column}' in {}: the run kept `{stats}` statistics ({key} = {stats}), \
         which leave it out; rerun `cito run` with `--stats full`",
        path.display()
    )]
    OmittedByStats {
        /// The file being read.
        path: PathBuf,
        /// The requested name.
        column: String,
        /// The metadata key of the level (`cito.stats` or `cito.control_stats`).
        key: &'static str,
        /// The level: `diag` or `mean`.
        stats: &'static str,
    },

    /// A null value was found where a number (or a non-nullable value) is required.
    #[error("null value in column '{column}' at row {row} of {}", path.display())]
    NullValue {
        /// The file being read.
        path: PathBuf,
        /// The column holding the null.
        column: String,
        /// The 0-based row index.
        row: usize,
    },

    /// A CSV value could not be parsed as a finite number.
    #[error(
        "{}:{line}: column '{column}': cannot read {value:?} as a number: {reason}",
        path.display()
    )]
    CsvValue {
        /// The CSV file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The column name (from the header).
        column: String,
        /// The raw (trimmed) text of the field.
        value: String,
        /// Why it was rejected.
        reason: &'static str,
    },

    /// A CSV row has a different number of fields than the header.
    #[error(
        "{}:{line}: expected {expected} fields (as in the header) but found {found}",
        path.display()
    )]
    CsvFieldCount {
        /// The CSV file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// Number of header fields.
        expected: usize,
        /// Number of fields on this line.
        found: usize,
    },

    /// A CSV line is malformed (e.g. an unterminated quoted field).
    #[error("{}:{line}: malformed CSV: {reason}", path.display())]
    CsvSyntax {
        /// The CSV file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: &'static str,
    },

    /// The CSV file has no header row (it is empty or holds only comments and
    /// blank lines).
    #[error("CSV file {} is empty: no header row found", path.display())]
    CsvEmpty {
        /// The CSV file.
        path: PathBuf,
    },

    /// The file's extension does not say whether it is CSV or Parquet.
    #[error(
        "cannot tell the format of {}: expected a .csv or .parquet extension",
        path.display()
    )]
    UnknownFormat {
        /// The file.
        path: PathBuf,
    },
}

fn format_names(names: &[String]) -> String {
    if names.is_empty() {
        "none".to_string()
    } else {
        names
            .iter()
            .map(|n| format!("'{n}'"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

impl IoError {
    pub(crate) fn io(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> IoError + '_ {
        move |source| IoError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    pub(crate) fn parquet(
        path: &std::path::Path,
    ) -> impl FnOnce(parquet::errors::ParquetError) -> IoError + '_ {
        move |source| IoError::Parquet {
            path: path.to_path_buf(),
            source,
        }
    }

    pub(crate) fn arrow(
        path: &std::path::Path,
    ) -> impl FnOnce(arrow::error::ArrowError) -> IoError + '_ {
        move |source| IoError::Arrow {
            path: path.to_path_buf(),
            source,
        }
    }

    /// The path of the file this error is about.
    pub fn path(&self) -> &std::path::Path {
        match self {
            IoError::Io { path, .. }
            | IoError::Parquet { path, .. }
            | IoError::Arrow { path, .. }
            | IoError::Malformed { path, .. }
            | IoError::NoColumns { path }
            | IoError::LengthMismatch { path, .. }
            | IoError::DuplicateColumn { path, .. }
            | IoError::NonFinite { path, .. }
            | IoError::ReservedMetadataKey { path, .. }
            | IoError::UnsupportedType { path, .. }
            | IoError::WrongType { path, .. }
            | IoError::NegativeValue { path, .. }
            | IoError::MissingColumn { path, .. }
            | IoError::OmittedByStats { path, .. }
            | IoError::NullValue { path, .. }
            | IoError::CsvValue { path, .. }
            | IoError::CsvFieldCount { path, .. }
            | IoError::CsvSyntax { path, .. }
            | IoError::CsvEmpty { path }
            | IoError::UnknownFormat { path } => path,
        }
    }
}
