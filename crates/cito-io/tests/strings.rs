//! String (`Str` / Arrow `Utf8`) columns: Parquet and CSV round trips, reading
//! through `ReadTable`, and the schema's type check.

use std::fs;
use std::path::Path;
use std::sync::Arc;

use cito_io::schema::{self, SchemaError, validation};
use cito_io::{
    ColumnData, IoError, ReadTable, Table, read_numeric_columns, read_parquet, write_csv_atomic,
    write_parquet_atomic,
};

fn names() -> Vec<String> {
    [
        "mean_chi2",
        "cov_chi2",
        "mean_chi2",
        "a,b \"quoted\"",
        "",
        "ünïcødé",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

fn table() -> Table {
    let mut t = Table::new();
    t.push_u64("statistic", vec![0, 1, 0, 2, 3, 4]);
    t.push("statistic_name", ColumnData::strs(names()));
    t.push_f64("value", vec![0.5, -1.0, 2.5, 1.25, 0.0, 3.0]);
    t
}

#[test]
fn str_column_round_trips_through_parquet() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("v.parquet");
    let meta = vec![("cito.kind".to_string(), "validation".to_string())];
    write_parquet_atomic(&path, &table(), &meta).unwrap();

    let (back, back_meta) = read_parquet(&path).unwrap();
    assert_eq!(back, table());
    assert_eq!(back_meta, meta);
    let col = back.column("statistic_name").unwrap();
    assert_eq!(col.data.kind(), "str");
    assert_eq!(col.as_str(), Some(names().as_slice()));
    assert!(col.as_u64().is_none());

    let r = ReadTable::open(&path).unwrap();
    assert_eq!(r.column_type("statistic_name"), Some("Utf8"));
    assert_eq!(r.str_column("statistic_name").unwrap(), names());
    assert_eq!(r.u64_column("statistic").unwrap(), [0, 1, 0, 2, 3, 4]);

    let m = ReadTable::from_table(&path, &table(), &meta);
    assert_eq!(m.column_type("statistic_name"), Some("Utf8"));
    assert_eq!(m.str_column("statistic_name").unwrap(), names());

    // Wrong accessors name the file, the column and the types.
    let e = r.f64_column("statistic_name").unwrap_err();
    assert!(matches!(e, IoError::WrongType { .. }), "{e:?}");
    let e = r.str_column("statistic").unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, IoError::WrongType { .. }), "{e:?}");
    assert!(
        msg.contains("'statistic'")
            && msg.contains("UInt64")
            && msg.contains("string")
            && msg.contains("v.parquet"),
        "{msg}"
    );
    assert!(matches!(
        r.str_column("nope"),
        Err(IoError::MissingColumn { .. })
    ));
}

#[test]
fn str_column_is_a_required_dictionary_encoded_string() {
    use parquet::basic::{ConvertedType, Encoding, LogicalType, Repetition};
    use parquet::file::reader::{FileReader, SerializedFileReader};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("v.parquet");
    write_parquet_atomic(&path, &table(), &[]).unwrap();
    let reader = SerializedFileReader::new(fs::File::open(&path).unwrap()).unwrap();
    let fm = reader.metadata();
    let schema = fm.file_metadata().schema_descr();
    let c = schema.column(1);
    assert_eq!(c.name(), "statistic_name");
    assert_eq!(
        c.self_type().get_basic_info().repetition(),
        Repetition::REQUIRED
    );
    assert_eq!(c.logical_type_ref(), Some(&LogicalType::String));
    assert_eq!(c.converted_type(), ConvertedType::UTF8);
    let chunk = fm.row_group(0).column(1);
    let encodings: Vec<Encoding> = chunk.encodings().collect();
    assert!(
        !encodings.contains(&Encoding::BYTE_STREAM_SPLIT),
        "{encodings:?}"
    );
    assert!(chunk.dictionary_page_offset().is_some(), "{encodings:?}");
    // Deterministic, like every other column kind.
    let first = fs::read(&path).unwrap();
    write_parquet_atomic(&path, &table(), &[]).unwrap();
    assert_eq!(fs::read(&path).unwrap(), first);
}

/// Writes a nullable Utf8 column with a null at row 1, as pandas would.
fn write_string_with_null(path: &Path) {
    use arrow::array::{ArrayRef, StringArray};
    use arrow::datatypes::{Field, Schema};
    use arrow::record_batch::RecordBatch;
    let a: ArrayRef = Arc::new(StringArray::from(vec![Some("x"), None, Some("z")]));
    let batch = RecordBatch::try_new(
        Arc::new(Schema::new(vec![Field::new(
            "name",
            a.data_type().clone(),
            true,
        )])),
        vec![a],
    )
    .unwrap();
    let file = fs::File::create(path).unwrap();
    let mut w = parquet::arrow::ArrowWriter::try_new(file, batch.schema(), None).unwrap();
    w.write(&batch).unwrap();
    w.close().unwrap();
}

#[test]
fn a_null_string_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("n.parquet");
    write_string_with_null(&path);
    let e = read_parquet(&path).unwrap_err();
    assert!(
        matches!(e, IoError::NullValue { ref column, row: 1, .. } if column == "name"),
        "{e:?}"
    );
    assert!(e.to_string().contains("n.parquet"), "{e}");
    let r = ReadTable::open(&path).unwrap();
    let e = r.str_column("name").unwrap_err();
    assert!(
        matches!(e, IoError::NullValue { ref column, row: 1, .. } if column == "name"),
        "{e:?}"
    );
}

#[test]
fn str_column_in_csv_is_quoted_when_needed() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("v.csv");
    write_csv_atomic(&path, &table()).unwrap();
    let text = fs::read_to_string(&path).unwrap();
    assert_eq!(
        text,
        "statistic,statistic_name,value\n\
         0,mean_chi2,0.5\n\
         1,cov_chi2,-1\n\
         0,mean_chi2,2.5\n\
         2,\"a,b \"\"quoted\"\"\",1.25\n\
         3,,0\n\
         4,ünïcødé,3\n"
    );
    // The crate's reader splits the quoted field as one field: every line has the
    // header's field count and the numbers after it read back.
    let cols = read_numeric_columns(&path, &["statistic", "value"]).unwrap();
    assert_eq!(cols[0], [0.0, 1.0, 0.0, 2.0, 3.0, 4.0]);
    assert_eq!(cols[1], [0.5, -1.0, 2.5, 1.25, 0.0, 3.0]);
    // A string column is not numeric.
    let e = read_numeric_columns(&path, &["statistic_name"]).unwrap_err();
    assert!(matches!(e, IoError::CsvValue { line: 2, .. }), "{e:?}");
}

#[test]
fn build_refuses_a_string_for_an_integer_and_back() {
    let specs = validation::columns();
    let others = |r: &validation::Col| match r {
        validation::Col::Case | validation::Col::Step | validation::Col::NPaths => {
            ColumnData::u64s([0, 1])
        }
        validation::Col::Reject => ColumnData::opt_bools([Some(true), None]),
        _ => ColumnData::f64s([0.5, 1.5]),
    };
    let ok = schema::build(&specs, |r| match r {
        validation::Col::Statistic => ColumnData::u64s([0, 1]),
        validation::Col::StatisticName => ColumnData::strs(["mean_chi2", "cov_chi2"]),
        r => others(r),
    })
    .unwrap();
    assert_eq!(
        &ok.column_names()[..3],
        ["case", "statistic", "statistic_name"]
    );

    let e = schema::build(&specs, |r| match r {
        validation::Col::Statistic | validation::Col::StatisticName => {
            ColumnData::strs(["mean_chi2", "cov_chi2"])
        }
        r => others(r),
    })
    .unwrap_err();
    assert_eq!(
        e,
        SchemaError::Type {
            column: "statistic".into(),
            expected: "UInt64",
            found: "Utf8",
        }
    );
    let e = schema::build(&specs, |r| match r {
        validation::Col::Statistic | validation::Col::StatisticName => ColumnData::u64s([0, 1]),
        r => others(r),
    })
    .unwrap_err();
    assert_eq!(
        e,
        SchemaError::Type {
            column: "statistic_name".into(),
            expected: "Utf8",
            found: "UInt64",
        }
    );
}
