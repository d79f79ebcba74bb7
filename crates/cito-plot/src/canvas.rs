//! The output settings of a figure: its [`Format`] and [`Canvas`] (size, thinning) and
//! the limits on them.

use std::path::Path;

/// The output format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// Portable Network Graphics (the default).
    Png,
    /// Scalable Vector Graphics.
    Svg,
}

impl Format {
    /// The file extension, without the dot.
    pub fn extension(self) -> &'static str {
        match self {
            Format::Png => "png",
            Format::Svg => "svg",
        }
    }

    /// The format a file name's extension implies (`.png`, `.svg`, any case).
    pub fn from_path(path: &Path) -> Option<Format> {
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref()
        {
            Some("png") => Some(Format::Png),
            Some("svg") => Some(Format::Svg),
            _ => None,
        }
    }
}

impl std::str::FromStr for Format {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "png" => Ok(Format::Png),
            "svg" => Ok(Format::Svg),
            _ => Err(format!("unknown format `{s}`; valid formats are png, svg")),
        }
    }
}

/// Smallest accepted width or height in pixels.
pub const MIN_SIZE: u32 = 200;
/// Largest accepted width or height in pixels.
pub const MAX_SIZE: u32 = 8000;
/// Default number of points a line keeps after thinning.
pub const DEFAULT_MAX_POINTS: usize = 2000;

/// Size, format and thinning of an output figure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Canvas {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// PNG or SVG.
    pub format: Format,
    /// Points per line after thinning (at least 16).
    pub max_points: usize,
}

impl Canvas {
    /// A canvas with [`DEFAULT_MAX_POINTS`].
    pub fn new(width: u32, height: u32, format: Format) -> Self {
        Canvas {
            width,
            height,
            format,
            max_points: DEFAULT_MAX_POINTS,
        }
    }
}
