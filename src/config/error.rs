//! The error of a configuration that could not be used: unreadable, malformed, or a value
//! out of range (naming the field, the value and what is allowed).

/// A configuration that could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read configuration {path}")]
    Read {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// The TOML is malformed, has an unknown key or a value of the wrong type.
    #[error("configuration {path}: {message}")]
    Parse {
        /// File.
        path: String,
        /// The parser's message (names the key and the line).
        message: String,
    },
    /// A value is out of range.
    #[error("configuration {path}: `{field}` = {value}: {allowed}")]
    Invalid {
        /// File.
        path: String,
        /// Dotted field name.
        field: String,
        /// The offending value.
        value: String,
        /// What is allowed.
        allowed: String,
    },
}
