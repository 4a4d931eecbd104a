//! Reading a configuration file, bounded to [`MAX_CONFIG_BYTES`].

use std::path::Path;

use super::{ConfigError, MAX_CONFIG_BYTES};

/// A configuration file's name (for messages) and bytes, at most [`MAX_CONFIG_BYTES`].
pub(super) fn read_bounded(path: &Path) -> Result<(String, Vec<u8>), ConfigError> {
    let name = path.display().to_string();
    match flotilla_runtime::app::read_at_most(path, MAX_CONFIG_BYTES) {
        Ok(bytes) => Ok((name, bytes)),
        Err(source) => Err(ConfigError::Read { path: name, source }),
    }
}
