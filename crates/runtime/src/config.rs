//! Typed config loading: one TOML file per concern, errors that name the file, the key and the
//! reason.

use std::fmt::Display;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

/// A config file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("config file {path}: cannot read it: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The file is not valid TOML, or a key is missing, unknown or of the wrong type. The
    /// message from the TOML parser names the key and the line.
    #[error("config file {path}: {message}")]
    Parse { path: PathBuf, message: String },
    /// Every key parsed, but a value makes no sense (the message names the key).
    #[error("config file {path}: {message}")]
    Invalid { path: PathBuf, message: String },
}

/// Loads `dir/file_name` as `T` and runs `validate` on it.
pub fn load_config<T, E>(
    dir: &Path,
    file_name: &str,
    validate: impl FnOnce(&T) -> Result<(), E>,
) -> Result<T, ConfigError>
where
    T: DeserializeOwned,
    E: Display,
{
    let path = dir.join(file_name);
    let text = std::fs::read_to_string(&path).map_err(|source| ConfigError::Read {
        path: path.clone(),
        source,
    })?;
    parse_config(&path, &text, validate)
}

/// Parses TOML text that came from `path` (named in errors).
pub fn parse_config<T, E>(
    path: &Path,
    text: &str,
    validate: impl FnOnce(&T) -> Result<(), E>,
) -> Result<T, ConfigError>
where
    T: DeserializeOwned,
    E: Display,
{
    let value: T = toml::from_str(text).map_err(|e| ConfigError::Parse {
        path: path.to_path_buf(),
        message: e.to_string().trim_end().replace('\n', " | "),
    })?;
    validate(&value).map_err(|e| ConfigError::Invalid {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    Ok(value)
}

/// Copies the config directory `from` (and its subdirectories) into `to`, which is created:
/// the copies a run, a Monte-Carlo draw, a bench or a parameter change edits, never the
/// original. An error names the file that failed.
pub fn copy_dir(from: &Path, to: &Path) -> std::io::Result<()> {
    let named = |path: &Path, what: &str| {
        let path = path.display().to_string();
        let what = what.to_string();
        move |e: std::io::Error| std::io::Error::new(e.kind(), format!("cannot {what} {path}: {e}"))
    };
    std::fs::create_dir_all(to).map_err(named(to, "create"))?;
    for entry in std::fs::read_dir(from).map_err(named(from, "list"))? {
        let entry = entry.map_err(named(from, "list"))?;
        let target = to.join(entry.file_name());
        if entry
            .file_type()
            .map_err(named(&entry.path(), "read"))?
            .is_dir()
        {
            copy_dir(&entry.path(), &target)?;
        } else {
            std::fs::copy(entry.path(), &target).map_err(named(&entry.path(), "copy"))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Gains {
        kp_per_s2: f64,
    }

    fn check(g: &Gains) -> Result<(), String> {
        if g.kp_per_s2 > 0.0 {
            Ok(())
        } else {
            Err(format!("`kp_per_s2` = {}: must be > 0", g.kp_per_s2))
        }
    }

    #[test]
    fn errors_name_file_key_and_reason() {
        let path = Path::new("config/gains.toml");
        let unknown = parse_config(path, "kp_per_s2 = 1.0\nkd = 2.0\n", check).unwrap_err();
        let text = unknown.to_string();
        assert!(
            text.contains("config/gains.toml") && text.contains("kd"),
            "{text}"
        );

        let wrong_type = parse_config(path, "kp_per_s2 = \"fast\"\n", check).unwrap_err();
        let text = wrong_type.to_string();
        assert!(
            text.contains("kp_per_s2") && text.contains("line 1"),
            "{text}"
        );

        let invalid = parse_config(path, "kp_per_s2 = -1.0\n", check).unwrap_err();
        assert!(matches!(invalid, ConfigError::Invalid { .. }));
        assert!(invalid.to_string().contains("must be > 0"));

        let missing = load_config(Path::new("/nonexistent"), "gains.toml", check).unwrap_err();
        assert!(missing.to_string().contains("/nonexistent/gains.toml"));
    }
}
