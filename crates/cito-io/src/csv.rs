//! A small hand-written CSV reader for numeric columns, and the CSV writer.
//!
//! Format: the first line that is neither blank nor a comment is the header;
//! fields are separated by commas; whitespace around a field is ignored; a
//! field may be enclosed in double quotes (`""` inside quotes is a literal
//! quote; quoted fields cannot span lines); lines whose first non-blank
//! character is `#` and blank lines are skipped anywhere in the file. A UTF-8
//! byte-order mark and CRLF line endings are accepted.

use std::borrow::Cow;
use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::Path;

use crate::error::IoError;

/// Splits one CSV line into trimmed fields.
pub(crate) fn split_fields(line: &str) -> Result<Vec<Cow<'_, str>>, &'static str> {
    let bytes = line.as_bytes();
    let mut fields = Vec::new();
    let mut i = 0;
    loop {
        while i < bytes.len() && is_blank(bytes[i]) {
            i += 1;
        }
        if i < bytes.len() && bytes[i] == b'"' {
            i += 1;
            let mut value = String::new();
            let mut start = i;
            loop {
                match bytes.get(i) {
                    None => return Err("unterminated quoted field"),
                    Some(b'"') if bytes.get(i + 1) == Some(&b'"') => {
                        value.push_str(&line[start..=i]);
                        i += 2;
                        start = i;
                    }
                    Some(b'"') => {
                        value.push_str(&line[start..i]);
                        i += 1;
                        break;
                    }
                    Some(_) => i += 1,
                }
            }
            while i < bytes.len() && is_blank(bytes[i]) {
                i += 1;
            }
            fields.push(Cow::Owned(value));
            match bytes.get(i) {
                None => break,
                Some(b',') => i += 1,
                Some(_) => return Err("unexpected character after a closing quote"),
            }
        } else {
            let start = i;
            while i < bytes.len() && bytes[i] != b',' {
                i += 1;
            }
            fields.push(Cow::Borrowed(
                line[start..i].trim_end_matches(is_blank_char),
            ));
            if i < bytes.len() {
                i += 1; // the comma
            } else {
                break;
            }
        }
    }
    Ok(fields)
}

fn is_blank(b: u8) -> bool {
    b == b' ' || b == b'\t'
}

fn is_blank_char(c: char) -> bool {
    c == ' ' || c == '\t'
}

/// Parses one numeric field.
fn parse_value(text: &str) -> Result<f64, &'static str> {
    if text.is_empty() {
        return Err("empty field");
    }
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err("NaN and infinite values are not accepted"),
        Err(_) => Err("not a number"),
    }
}

pub(crate) fn read_csv_numeric(path: &Path, names: &[&str]) -> Result<Vec<Vec<f64>>, IoError> {
    let file = File::open(path).map_err(IoError::io(path))?;
    let mut reader = BufReader::new(file);
    let mut buf = String::new();
    let mut line_no = 0usize;

    // Next non-blank, non-comment line, without its line ending.
    let mut next_line = |buf: &mut String| -> Result<Option<usize>, IoError> {
        loop {
            buf.clear();
            let n = reader.read_line(buf).map_err(IoError::io(path))?;
            if n == 0 {
                return Ok(None);
            }
            line_no += 1;
            if line_no == 1 && buf.starts_with('\u{feff}') {
                buf.drain(..'\u{feff}'.len_utf8());
            }
            while buf.ends_with('\n') || buf.ends_with('\r') {
                buf.pop();
            }
            let t = buf.trim_start();
            if t.is_empty() || t.starts_with('#') {
                continue;
            }
            return Ok(Some(line_no));
        }
    };

    let Some(header_line) = next_line(&mut buf)? else {
        return Err(IoError::CsvEmpty {
            path: path.to_path_buf(),
        });
    };
    let header: Vec<String> = split_fields(&buf)
        .map_err(|reason| IoError::CsvSyntax {
            path: path.to_path_buf(),
            line: header_line,
            reason,
        })?
        .into_iter()
        .map(Cow::into_owned)
        .collect();

    let mut indices = Vec::with_capacity(names.len());
    for &name in names {
        let mut hits = header
            .iter()
            .enumerate()
            .filter(|(_, h)| h.as_str() == name);
        let Some((idx, _)) = hits.next() else {
            return Err(IoError::MissingColumn {
                path: path.to_path_buf(),
                column: name.to_string(),
                available: header.clone(),
            });
        };
        if hits.next().is_some() {
            return Err(IoError::DuplicateColumn {
                path: path.to_path_buf(),
                column: name.to_string(),
            });
        }
        indices.push(idx);
    }

    let mut out: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    while let Some(line) = next_line(&mut buf)? {
        let fields = split_fields(&buf).map_err(|reason| IoError::CsvSyntax {
            path: path.to_path_buf(),
            line,
            reason,
        })?;
        if fields.len() != header.len() {
            return Err(IoError::CsvFieldCount {
                path: path.to_path_buf(),
                line,
                expected: header.len(),
                found: fields.len(),
            });
        }
        for (k, &idx) in indices.iter().enumerate() {
            let text = fields[idx].as_ref();
            let v = parse_value(text).map_err(|reason| IoError::CsvValue {
                path: path.to_path_buf(),
                line,
                column: header[idx].clone(),
                value: text.to_string(),
                reason,
            })?;
            out[k].push(v);
        }
    }
    Ok(out)
}

/// Writes `table` as CSV (a header row, then one line per row; `F64` values in
/// Rust's shortest round-trip form, `None` as an empty field; a `Str` value as
/// is, or double-quoted with `"` doubled (RFC 4180) when it contains a comma,
/// quote or line break), atomically like
/// [`crate::write_parquet_atomic`] and with the same validation (no NaN or
/// infinity, equal lengths, unique names). Column names must not contain a
/// comma, quote or newline.
pub fn write_csv_atomic(path: &Path, table: &crate::Table) -> Result<(), IoError> {
    use crate::ColumnData;
    use std::io::Write;
    crate::parquet_io::validate(path, table, &[])?;
    if let Some(c) = table
        .columns
        .iter()
        .find(|c| c.name.contains([',', '"', '\n', '\r']))
    {
        return Err(IoError::UnsupportedType {
            path: path.to_path_buf(),
            column: c.name.clone(),
            data_type: "a CSV header (the name contains a comma, quote or newline)".into(),
        });
    }
    crate::atomic::write_atomically(path, |file| {
        let mut w = std::io::BufWriter::new(file);
        let names: Vec<&str> = table.columns.iter().map(|c| c.name.as_str()).collect();
        let io = |source| IoError::Io {
            path: path.to_path_buf(),
            source,
        };
        writeln!(w, "{}", names.join(",")).map_err(io)?;
        let mut line = String::new();
        for row in 0..table.num_rows() {
            line.clear();
            for (j, c) in table.columns.iter().enumerate() {
                if j > 0 {
                    line.push(',');
                }
                match &c.data {
                    ColumnData::U64(v) => line.push_str(&v[row].to_string()),
                    ColumnData::F64(v) => {
                        if let Some(x) = v[row] {
                            line.push_str(&x.to_string());
                        }
                    }
                    ColumnData::Bool(v) => match v[row] {
                        Some(true) => line.push_str("true"),
                        Some(false) => line.push_str("false"),
                        None => {}
                    },
                    ColumnData::Str(v) => push_str_field(&mut line, &v[row]),
                }
            }
            writeln!(w, "{line}").map_err(io)?;
        }
        w.into_inner().map_err(|e| IoError::Io {
            path: path.to_path_buf(),
            source: e.into_error(),
        })
    })
}

/// Appends `value` as one CSV field: as is, or quoted per RFC 4180 when it holds
/// a comma, a quote or a line break.
fn push_str_field(line: &mut String, value: &str) {
    if value.contains([',', '"', '\n', '\r']) {
        line.push('"');
        line.push_str(&value.replace('"', "\"\""));
        line.push('"');
    } else {
        line.push_str(value);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn split(s: &str) -> Vec<String> {
        split_fields(s)
            .unwrap()
            .into_iter()
            .map(Cow::into_owned)
            .collect()
    }

    #[test]
    fn splits_plain_fields_and_trims() {
        assert_eq!(split("a,b,c"), ["a", "b", "c"]);
        assert_eq!(split("  a ,\tb\t, c  "), ["a", "b", "c"]);
        assert_eq!(split("1,,3"), ["1", "", "3"]);
        assert_eq!(split("1,2,"), ["1", "2", ""]);
        assert_eq!(split(""), [""]);
    }

    #[test]
    fn splits_quoted_fields() {
        assert_eq!(split(r#""a,b", "c""d" ,e"#), ["a,b", "c\"d", "e"]);
        assert_eq!(split(r#""""#), [""]);
        assert_eq!(split_fields(r#""abc"#), Err("unterminated quoted field"));
        assert_eq!(
            split_fields(r#""abc"x,1"#),
            Err("unexpected character after a closing quote")
        );
    }

    #[test]
    fn quotes_string_fields_that_need_it() {
        let field = |v: &str| {
            let mut s = String::new();
            push_str_field(&mut s, v);
            s
        };
        assert_eq!(field("mean_chi2"), "mean_chi2");
        assert_eq!(field(""), "");
        assert_eq!(field("a,b"), r#""a,b""#);
        assert_eq!(field(r#"say "hi""#), r#""say ""hi""""#);
        assert_eq!(field("two\nlines"), "\"two\nlines\"");
        // What the writer quotes, the reader splits back.
        for v in ["a,b", r#"x"y,z"#, "plain"] {
            assert_eq!(split(&field(v)), [v]);
        }
    }

    #[test]
    fn parses_values() {
        assert_eq!(parse_value("1.5e-3"), Ok(1.5e-3));
        assert_eq!(parse_value("-2"), Ok(-2.0));
        assert!(parse_value("").is_err());
        assert!(parse_value("abc").is_err());
        assert!(parse_value("NaN").is_err());
        assert!(parse_value("inf").is_err());
    }
}
