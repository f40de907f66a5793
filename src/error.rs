//! Typed library errors. The binary adds context with `anyhow` and maps every
//! error to exit code 2 (bad input), but [`Error::Stopped`] to 128 + the
//! signal; a panic is a bug.

use std::path::Path;

/// Errors raised by batchsim's library code.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A parameter outside its allowed range.
    #[error("invalid value for `{field}`: {value} (allowed: {allowed})")]
    Invalid {
        field: String,
        value: String,
        allowed: String,
    },
    /// A file that could not be read or written.
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// Text that could not be parsed (TOML, CSV, ...).
    #[error("{origin}: {message}")]
    Parse { origin: String, message: String },
    /// Any other bad input, with a complete message.
    #[error("{0}")]
    Input(String),
    /// Stopped on request (`crate::stop`: SIGTERM or SIGINT), with what was
    /// kept and how to continue.
    #[error("stopped by {}: {what}", crate::stop::signal_name(*signal))]
    Stopped { signal: i32, what: String },
}

impl Error {
    /// An out-of-range or unknown value for `field`.
    pub fn invalid(field: &str, value: impl std::fmt::Display, allowed: String) -> Self {
        Error::Invalid {
            field: field.to_string(),
            value: value.to_string(),
            allowed,
        }
    }

    /// An I/O failure on `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Error::Io {
            path: path.display().to_string(),
            source,
        }
    }
}

/// Result alias of the library.
pub type Result<T, E = Error> = std::result::Result<T, E>;
