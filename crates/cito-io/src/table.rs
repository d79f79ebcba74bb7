//! The in-memory table: named, typed columns.

/// The values of one column.
#[derive(Debug, Clone, PartialEq)]
pub enum ColumnData {
    /// Unsigned integers (path indices, step counts, seeds, ...).
    U64(Vec<u64>),
    /// Floating-point values, `None` marking a missing value (written as a
    /// Parquet null). NaN and infinities are refused when writing.
    F64(Vec<Option<f64>>),
    /// Flags, `None` marking a missing value (written as a Parquet null).
    Bool(Vec<Option<bool>>),
    /// UTF-8 strings, none missing (statistic names, ...).
    Str(Vec<String>),
}

impl ColumnData {
    /// Number of values.
    pub fn len(&self) -> usize {
        match self {
            ColumnData::U64(v) => v.len(),
            ColumnData::F64(v) => v.len(),
            ColumnData::Bool(v) => v.len(),
            ColumnData::Str(v) => v.len(),
        }
    }

    /// Whether the column holds no values.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// A `U64` column of these values.
    pub fn u64s(values: impl IntoIterator<Item = u64>) -> Self {
        ColumnData::U64(values.into_iter().collect())
    }

    /// An `F64` column of these values, none missing.
    pub fn f64s(values: impl IntoIterator<Item = f64>) -> Self {
        ColumnData::F64(values.into_iter().map(Some).collect())
    }

    /// An `F64` column in which `None` marks a missing value.
    pub fn opt_f64s(values: impl IntoIterator<Item = Option<f64>>) -> Self {
        ColumnData::F64(values.into_iter().collect())
    }

    /// A `Bool` column in which `None` marks a missing value.
    pub fn opt_bools(values: impl IntoIterator<Item = Option<bool>>) -> Self {
        ColumnData::Bool(values.into_iter().collect())
    }

    /// A `Bool` column of these values, none missing.
    pub fn bools(values: impl IntoIterator<Item = bool>) -> Self {
        ColumnData::Bool(values.into_iter().map(Some).collect())
    }

    /// A `Str` column of these values.
    pub fn strs(values: impl IntoIterator<Item = impl Into<String>>) -> Self {
        ColumnData::Str(values.into_iter().map(Into::into).collect())
    }

    /// A short name of the kind of column: `"u64"`, `"f64"`, `"bool"` or `"str"`.
    pub fn kind(&self) -> &'static str {
        match self {
            ColumnData::U64(_) => "u64",
            ColumnData::F64(_) => "f64",
            ColumnData::Bool(_) => "bool",
            ColumnData::Str(_) => "str",
        }
    }
}

/// A named column.
#[derive(Debug, Clone, PartialEq)]
pub struct Column {
    /// The column name (unique within a table when written).
    pub name: String,
    /// The values.
    pub data: ColumnData,
}

impl Column {
    /// The values if this is a `U64` column.
    pub fn as_u64(&self) -> Option<&[u64]> {
        match &self.data {
            ColumnData::U64(v) => Some(v),
            _ => None,
        }
    }

    /// The values if this is an `F64` column.
    pub fn as_f64(&self) -> Option<&[Option<f64>]> {
        match &self.data {
            ColumnData::F64(v) => Some(v),
            _ => None,
        }
    }

    /// The values if this is a `Bool` column.
    pub fn as_bool(&self) -> Option<&[Option<bool>]> {
        match &self.data {
            ColumnData::Bool(v) => Some(v),
            _ => None,
        }
    }

    /// The values if this is a `Str` column.
    pub fn as_str(&self) -> Option<&[String]> {
        match &self.data {
            ColumnData::Str(v) => Some(v),
            _ => None,
        }
    }
}

/// A table: an ordered list of columns.
///
/// Building a table does not check anything; lengths, name uniqueness and
/// finiteness are checked by [`write_parquet_atomic`](crate::write_parquet_atomic).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Table {
    /// The columns, in output order.
    pub columns: Vec<Column>,
}

impl Table {
    /// An empty table.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends a column.
    pub fn push(&mut self, name: &str, data: ColumnData) {
        self.columns.push(Column {
            name: name.to_string(),
            data,
        });
    }

    /// Appends a `u64` column.
    pub fn push_u64(&mut self, name: &str, v: Vec<u64>) {
        self.push(name, ColumnData::U64(v));
    }

    /// Appends an `f64` column without missing values.
    pub fn push_f64(&mut self, name: &str, v: Vec<f64>) {
        self.push(name, ColumnData::F64(v.into_iter().map(Some).collect()));
    }

    /// Appends an `f64` column in which `None` marks a missing value.
    pub fn push_opt_f64(&mut self, name: &str, v: Vec<Option<f64>>) {
        self.push(name, ColumnData::F64(v));
    }

    /// Appends a `bool` column.
    pub fn push_bool(&mut self, name: &str, v: Vec<bool>) {
        self.push(name, ColumnData::Bool(v.into_iter().map(Some).collect()));
    }

    /// Appends a `Str` column.
    pub fn push_str(&mut self, name: &str, v: Vec<String>) {
        self.push(name, ColumnData::Str(v));
    }

    /// Appends a nullable `Bool` column.
    pub fn push_opt_bool(&mut self, name: &str, v: Vec<Option<bool>>) {
        self.push(name, ColumnData::Bool(v));
    }

    /// Number of rows: the length of the first column (0 without columns).
    pub fn num_rows(&self) -> usize {
        self.columns.first().map_or(0, |c| c.data.len())
    }

    /// Number of columns.
    pub fn num_columns(&self) -> usize {
        self.columns.len()
    }

    /// The first column with that name.
    pub fn column(&self, name: &str) -> Option<&Column> {
        self.columns.iter().find(|c| c.name == name)
    }

    /// The column names, in order.
    pub fn column_names(&self) -> Vec<&str> {
        self.columns.iter().map(|c| c.name.as_str()).collect()
    }
}
