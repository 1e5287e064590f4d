//! The one error type of the library.
//!
//! Every fallible function returns [`Result<T>`]. Errors say what was wrong and, for files,
//! which file; [`Error::is_usage`] tells usage errors (bad options, exit code 2) from data
//! errors (bad files, exit code 1).

use std::path::PathBuf;

/// Everything that can go wrong in shearwarp.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An operating-system I/O error on a named file.
    #[error("{path}: {source}")]
    Io {
        /// The file being read or written.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A file's contents are malformed (bad header, wrong size, corrupt stream).
    #[error("{path}: {msg}")]
    Format {
        /// The offending file.
        path: PathBuf,
        /// What is wrong with it.
        msg: String,
    },
    /// Non-finite samples in float data (see `NanPolicy`).
    #[error("volume has {count} non-finite voxel(s) (NaN or Inf); the first is at (x={}, y={}, z={}); under the NaN policy 'transparent' or 'zero' it renders", first[0], first[1], first[2])]
    NonFinite {
        /// How many voxels are NaN or infinite.
        count: usize,
        /// Voxel coordinates of the first one, x fastest.
        first: [usize; 3],
    },
    /// A request would need more memory than allowed.
    #[error("{what} would need {need} bytes, more than the memory limit of {limit} bytes")]
    TooLarge {
        /// What would be allocated.
        what: String,
        /// Bytes needed.
        need: u64,
        /// The limit in force.
        limit: u64,
    },
    /// A file whose format neither its name nor its content tells.
    #[error("{path}: cannot tell the format (neither a .den, .nrrd, .nhdr, .mhd, .mha, .nii, .nii.gz, .hdr, .vti, .tif or .dcm name nor a known signature); read it as raw, with its dimensions and sample type")]
    UnknownFormat {
        /// The file.
        path: PathBuf,
    },
    /// A folder holds several DICOM series and none (or an absent one) was picked.
    #[error("{path}: {msg}")]
    SeveralSeries {
        /// The folder.
        path: PathBuf,
        /// The series found, one a line.
        msg: String,
    },
    /// A nonsensical option or argument (a usage error).
    #[error("{0}")]
    Invalid(String),
}

impl Error {
    /// Shorthand for a format error on `path`.
    pub fn format(path: impl Into<PathBuf>, msg: impl Into<String>) -> Self {
        Error::Format {
            path: path.into(),
            msg: msg.into(),
        }
    }
    /// Shorthand for an I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
    /// Shorthand for an invalid-argument error.
    pub fn invalid(msg: impl Into<String>) -> Self {
        Error::Invalid(msg.into())
    }
    /// True for usage errors (nonsense options), which the CLI exits with code 2.
    pub fn is_usage(&self) -> bool {
        matches!(self, Error::Invalid(_))
    }
}

/// The library's result type.
pub type Result<T> = std::result::Result<T, Error>;
