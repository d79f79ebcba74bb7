//! The scenario text parsed into a [`RawScenario`], with every type error naming the
//! dotted path of the field (`potential.target.value`) and pointing at its value.
//!
//! toml's own errors point at the value for plain tables, but the tables chosen by a
//! `kind` tag (`[drift]`, `[potential]`, `target`, `measurement`) are buffered
//! before their variant is known, so an error inside one would point at the table's
//! header and name no field. Here every tagged table is read as a plain
//! [`toml::Table`]; [`tagged`] takes its `kind` off and deserialises the variant's
//! fields with [`serde_path_to_error`], and an error carries its path relative to the
//! table inside its message (behind a marker, [`encode`]), so each enclosing level
//! can prepend its own part. [`parse`] then joins the outer path tracked over the
//! whole document, decodes the inner one, and finds the value's span by walking the
//! spanned document ([`toml::de::DeTable`]) along the path.
//!
//! A message reads
//!
//! ```text
//! TOML parse error at line 24, column 39
//!    |
//! 24 | target = { kind = "constant", value = "0.2, -0.1" }
//!    |                                       ^^^^^^^^^^^
//! field `potential.target.value`: invalid type: string "0.2, -0.1", expected a sequence
//! ```

use super::error::ScenarioError;
use super::toml_types::RawScenario;
use serde::Deserialize;
use serde::de::{DeserializeOwned, Error as _};
use std::ops::Range;
use std::path::Path;

/// One step of a field path: a table key or an array index.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Seg {
    Key(String),
    Index(usize),
}

/// An error inside a tagged table: the path below the table and the message.
#[derive(Debug)]
pub(super) struct Nested {
    path: Vec<Seg>,
    message: String,
}

/// Marks a message that carries a relative path (a character no TOML key or serde
/// message written here contains unescaped; a key that does contain it only makes
/// the reported path odd, never a panic).
const MARK: char = '\u{0}';
/// Separates the segments of an encoded path.
const SEP: char = '\u{1}';

/// `nested` as a message: `MARK` + segments (`k` key / `i` index, `SEP` after each)
/// + `MARK` + message.
fn encode(nested: &Nested) -> String {
    let mut s = String::new();
    s.push(MARK);
    for seg in &nested.path {
        match seg {
            Seg::Key(k) => {
                s.push('k');
                s.push_str(k);
            }
            Seg::Index(i) => {
                s.push('i');
                s.push_str(&i.to_string());
            }
        }
        s.push(SEP);
    }
    s.push(MARK);
    s.push_str(&nested.message);
    s
}

/// The inverse of [`encode`]; `None` for a message without the marker.
fn decode(message: &str) -> Option<Nested> {
    let (encoded, text) = message.strip_prefix(MARK)?.split_once(MARK)?;
    let mut path = Vec::new();
    for seg in encoded.split_terminator(SEP) {
        if let Some(k) = seg.strip_prefix('k') {
            path.push(Seg::Key(k.to_string()));
        } else {
            path.push(Seg::Index(seg.strip_prefix('i')?.parse().ok()?));
        }
    }
    Some(Nested {
        path,
        message: text.to_string(),
    })
}

/// The segments of a path tracked by [`serde_path_to_error`].
fn segments(path: &serde_path_to_error::Path) -> Vec<Seg> {
    path.iter()
        .map(|seg| match seg {
            serde_path_to_error::Segment::Seq { index } => Seg::Index(*index),
            serde_path_to_error::Segment::Map { key } => Seg::Key(key.clone()),
            serde_path_to_error::Segment::Enum { variant } => Seg::Key(variant.clone()),
            serde_path_to_error::Segment::Unknown => Seg::Key("?".to_string()),
        })
        .collect()
}

/// `a.b[2].c`.
fn dotted(path: &[Seg]) -> String {
    let mut s = String::new();
    for seg in path {
        match seg {
            Seg::Key(k) => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push_str(k);
            }
            Seg::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

/// Deserialises `T` from `value` (the fields of a tagged table), its error carrying
/// the path below the table.
pub(super) fn variant<T: DeserializeOwned>(value: toml::Value) -> Result<T, Nested> {
    serde_path_to_error::deserialize(value).map_err(|e| {
        let mut path = segments(e.path());
        let inner = e.into_inner();
        match decode(inner.message()) {
            Some(below) => {
                path.extend(below.path);
                Nested {
                    path,
                    message: below.message,
                }
            }
            None => Nested {
                path,
                message: inner.message().to_string(),
            },
        }
    })
}

/// The error of an unknown `kind`, at the path `kind`.
pub(super) fn unknown_kind(kind: &str, kinds: &'static [&'static str]) -> Nested {
    Nested {
        path: vec![Seg::Key("kind".to_string())],
        message: toml::de::Error::unknown_variant(kind, kinds)
            .message()
            .to_string(),
    }
}

/// Deserialises a table tagged by its `kind` (one of `kinds`): the table is read
/// whole, `kind` taken off, and the rest handed to `build` with the kind.
pub(super) fn tagged<'de, D, T>(
    deserializer: D,
    kinds: &'static [&'static str],
    build: impl FnOnce(&str, toml::Value) -> Result<T, Nested>,
) -> Result<T, D::Error>
where
    D: serde::Deserializer<'de>,
{
    let mut table = toml::Table::deserialize(deserializer)?;
    let fail = |nested: Nested| D::Error::custom(encode(&nested));
    let kind = match table.remove("kind") {
        None => {
            return Err(fail(Nested {
                path: Vec::new(),
                message: "missing field `kind`".to_string(),
            }));
        }
        Some(toml::Value::String(kind)) => kind,
        Some(other) => {
            return Err(fail(Nested {
                path: vec![Seg::Key("kind".to_string())],
                message: format!(
                    "invalid type: {} `{other}`, expected one of {}",
                    other.type_str(),
                    kinds
                        .iter()
                        .map(|k| format!("`{k}`"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            }));
        }
    };
    if !kinds.contains(&kind.as_str()) {
        return Err(fail(unknown_kind(&kind, kinds)));
    }
    build(&kind, toml::Value::Table(table)).map_err(fail)
}

/// Parses the scenario `text` of `file`. Syntax errors are toml's; a type error, an
/// unknown or a missing key names the dotted field and points at its value.
pub(super) fn parse(text: &str, file: &Path) -> Result<RawScenario, ScenarioError> {
    let parse_error = |message: String| ScenarioError::Parse {
        file: file.to_path_buf(),
        message: message.trim_end().to_string(),
    };
    let document = toml::Deserializer::parse(text).map_err(|e| parse_error(e.to_string()))?;
    let e = match serde_path_to_error::deserialize::<_, RawScenario>(document) {
        Ok(raw) => return Ok(raw),
        Err(e) => e,
    };
    let mut path = segments(e.path());
    let inner = e.into_inner();
    // toml's span is exact unless the error came from inside a tagged table (then
    // it is the table's): there, look the path up in the spanned document.
    let (span, text_of_error) = match decode(inner.message()) {
        Some(below) => {
            path.extend(below.path);
            (locate(text, &path).or_else(|| inner.span()), below.message)
        }
        None => (inner.span(), inner.message().to_string()),
    };
    let mut message = String::new();
    if let Some(span) = span {
        message.push_str(&snippet(text, span));
    }
    if path.is_empty() {
        message.push_str(&text_of_error);
    } else {
        message.push_str(&format!("field `{}`: {text_of_error}", dotted(&path)));
    }
    Err(parse_error(message))
}

/// The span of the deepest value of `path` present in the document.
fn locate(text: &str, path: &[Seg]) -> Option<Range<usize>> {
    let root = toml::de::DeTable::parse(text).ok()?;
    let mut span = None;
    let mut value = toml::de::DeValue::Table(root.into_inner());
    for seg in path {
        let next = match seg {
            Seg::Key(k) => value.get(k.as_str()),
            Seg::Index(i) => value.get(*i),
        };
        let Some(next) = next else { break };
        span = Some(next.span());
        let next = next.get_ref().clone();
        value = next;
    }
    span
}

/// toml's rendering of a position: a header line and the source line with the span
/// underlined, in characters (its first line only).
fn snippet(text: &str, span: Range<usize>) -> String {
    let start = span.start.min(text.len());
    let start = (0..=start)
        .rev()
        .find(|&i| text.is_char_boundary(i))
        .unwrap_or(0);
    let line_start = text[..start].rfind('\n').map_or(0, |i| i + 1);
    let line_no = text[..line_start].matches('\n').count() + 1;
    let line = text[line_start..].split('\n').next().unwrap_or("");
    let line = line.strip_suffix('\r').unwrap_or(line);
    let column = text[line_start..start].chars().count();
    let end = span.end.clamp(start, line_start + line.len());
    let width = text.get(start..end).map_or(1, |s| s.chars().count()).max(1);
    let gutter = " ".repeat(line_no.to_string().len() + 1);
    format!(
        "TOML parse error at line {line_no}, column {}\n{gutter}|\n{line_no} | {line}\n{gutter}|{}{}\n",
        column + 1,
        " ".repeat(column + 1),
        "^".repeat(width)
    )
}
