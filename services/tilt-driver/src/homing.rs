//! Drives that need homing, kept across the driver's restarts, and the explicit re-home.
//!
//! A drive that has reset (`DriveSlot::reset_sign`) is latched `NeedsHoming` for the driver's
//! life. A restart of the driver (the supervisor restarts it after a crash) must not undo
//! that: a drive that browned out looks, to a fresh driver, just like one freshly powered up
//! with the vehicle, its counter at 0. So the latched drives are written to a state file, and a
//! driver that finds a drive there reports it `NeedsHoming` from the start and sends it
//! nothing.
//!
//! Re-homing is the operator's act, never automatic: put the tilt where its drive is to read 0
//! counts (its `zero_offset_rad` from cable-neutral), then restart the driver with
//! `--rehome <drive>`. Its start-up probe sends `HO` (the present position is 0), and the drive
//! leaves the file once it is up.

use std::io;
use std::path::{Path, PathBuf};

/// What the driver is told about homing at start-up.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Homing {
    /// Drives that needed homing when the driver last ran: reported `NeedsHoming` from the
    /// start and sent nothing.
    pub latched: Vec<String>,
    /// Drives the operator has put at their zero: homed with `HO` at start-up.
    pub rehome: Vec<String>,
}

/// The file's first line, for whoever opens it.
const HEADER: &str =
    "# tilt drives that need homing (tilt-driver); re-home: restart with --rehome <drive>";

/// The state file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HomingState {
    path: PathBuf,
}

impl HomingState {
    pub fn new(path: impl Into<PathBuf>) -> Self {
        Self { path: path.into() }
    }

    /// The file a stack namespace's driver uses unless told otherwise: in the temporary
    /// directory, which a reboot of the vehicle's computer (with its drives) clears.
    pub fn default_for(namespace: &str) -> Self {
        Self::new(std::env::temp_dir().join(format!("voliro-{namespace}-tilt-needs-homing")))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The drives listed; none if there is no file.
    pub fn load(&self) -> io::Result<Vec<String>> {
        match std::fs::read_to_string(&self.path) {
            Ok(text) => Ok(text
                .lines()
                .map(str::trim)
                .filter(|l| !l.is_empty() && !l.starts_with('#'))
                .map(str::to_string)
                .collect()),
            Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(Vec::new()),
            Err(e) => Err(e),
        }
    }

    /// Writes the list (a temporary file renamed over the old one, so that a crash leaves one
    /// or the other); no file when it is empty.
    pub fn store(&self, names: &[String]) -> io::Result<()> {
        if names.is_empty() {
            return match std::fs::remove_file(&self.path) {
                Err(e) if e.kind() != io::ErrorKind::NotFound => Err(e),
                _ => Ok(()),
            };
        }
        let mut text = format!("{HEADER}\n");
        for name in names {
            text.push_str(name);
            text.push('\n');
        }
        let temporary = self.path.with_extension("new");
        std::fs::write(&temporary, text)?;
        std::fs::rename(&temporary, &self.path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_list_survives_a_round_trip_and_an_empty_one_leaves_no_file() {
        let state = HomingState::new(
            std::env::temp_dir().join(format!("voliro-homing-test-{}", std::process::id())),
        );
        assert_eq!(state.load().unwrap(), Vec::<String>::new());
        let names = vec!["tilt2".to_string(), "tilt5".to_string()];
        state.store(&names).unwrap();
        assert_eq!(state.load().unwrap(), names);
        state.store(&[]).unwrap();
        assert!(!state.path().exists());
    }
}
