//! [`PlotError`]: why a figure was not written.

use crate::canvas::{MAX_SIZE, MIN_SIZE};
use std::path::PathBuf;

/// Why a figure was not written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Width or height outside [`MIN_SIZE`]`..=`[`MAX_SIZE`].
    #[error(
        "figure size {width}×{height} is out of range: width and height must be in {MIN_SIZE}..={MAX_SIZE} pixels"
    )]
    Size {
        /// Requested width.
        width: u32,
        /// Requested height.
        height: u32,
    },
    /// The figure has nothing to draw.
    #[error("nothing to plot: {0}")]
    Empty(String),
    /// Drawing failed.
    #[error("{path}: drawing the figure failed: {message}")]
    Draw {
        /// The output file.
        path: PathBuf,
        /// The backend's message.
        message: String,
    },
    /// Writing the file failed.
    #[error("{path}: {source}")]
    Io {
        /// The output file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
}
