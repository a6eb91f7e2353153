//! A kept state on disk: `<dir>/<process>.state`, written when the keeper offers it, so that a
//! keeper that dies and is started again still has it. The file holds the state's bytes as they
//! lie in memory (a `#[repr(C)]` message of `interfaces`, as on the bus) behind a header that
//! says what they are: a magic, the interface version, the size and a CRC-32 of the bytes. A file
//! of another build, a torn write or a flipped bit does not check out and is not used.

use std::io::{self, Write as _};
use std::path::{Path, PathBuf};
use std::time::Duration;

use voliro_interfaces::INTERFACE_VERSION;

const MAGIC: &[u8; 8] = b"VOLIROKS";
const HEADER_LEN: usize = 8 + 4 + 4 + 4;

fn path(dir: &Path, process: &str) -> PathBuf {
    dir.join(format!("{process}.state"))
}

/// The bytes of `state`.
pub(super) fn bytes_of<S: Copy>(state: &S) -> Vec<u8> {
    // SAFETY: S is a `#[repr(C)]` message without implicit padding (the interfaces' layout
    // test checks every one); reading its bytes reads initialised memory.
    unsafe { std::slice::from_raw_parts(state as *const S as *const u8, std::mem::size_of::<S>()) }
        .to_vec()
}

/// A state of type S from the bytes [`bytes_of`] gave, checked by [`read`].
pub(super) fn from_bytes<S: Copy>(bytes: &[u8]) -> Result<S, String> {
    if bytes.len() != std::mem::size_of::<S>() {
        return Err(format!(
            "{} bytes, the state has {}",
            bytes.len(),
            std::mem::size_of::<S>()
        ));
    }
    // SAFETY: the bytes are those of a valid S of this interface version (checked by `read`:
    // version, size and checksum), so every field, enums included, holds a valid value.
    Ok(unsafe { std::ptr::read_unaligned(bytes.as_ptr() as *const S) })
}

/// Writes the file atomically (a temporary file renamed over it): a reader sees the old state
/// or the new one, never half of each.
pub(super) fn write(dir: &Path, process: &str, bytes: &[u8]) -> io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let mut out = Vec::with_capacity(HEADER_LEN + bytes.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&INTERFACE_VERSION.to_le_bytes());
    out.extend_from_slice(&(bytes.len() as u32).to_le_bytes());
    out.extend_from_slice(&crc32fast::hash(bytes).to_le_bytes());
    out.extend_from_slice(bytes);
    let final_path = path(dir, process);
    let temporary = final_path.with_extension("state.new");
    let mut file = std::fs::File::create(&temporary)?;
    file.write_all(&out)?;
    file.sync_data()?;
    std::fs::rename(&temporary, &final_path)
}

/// Reads the file back: its state's bytes and its age, None if there is none.
pub(super) fn read(dir: &Path, process: &str) -> io::Result<Option<(Vec<u8>, Duration)>> {
    let file = path(dir, process);
    let data = match std::fs::read(&file) {
        Ok(d) => d,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e),
    };
    let invalid = |why: String| io::Error::new(io::ErrorKind::InvalidData, why);
    if data.len() < HEADER_LEN || &data[..8] != MAGIC {
        return Err(invalid(format!("{}: not a kept state", file.display())));
    }
    let word = |at: usize| u32::from_le_bytes(data[at..at + 4].try_into().unwrap());
    let (version, len, crc) = (word(8), word(12) as usize, word(16));
    if version != INTERFACE_VERSION {
        return Err(invalid(format!(
            "{}: interface version {version}, this build's is {INTERFACE_VERSION}",
            file.display()
        )));
    }
    let bytes = &data[HEADER_LEN..];
    if bytes.len() != len || crc32fast::hash(bytes) != crc {
        return Err(invalid(format!(
            "{}: torn or corrupt ({} bytes, {len} expected, or its checksum differs)",
            file.display(),
            bytes.len()
        )));
    }
    let age = std::fs::metadata(&file)?
        .modified()?
        .elapsed()
        .unwrap_or(Duration::ZERO);
    Ok(Some((bytes.to_vec(), age)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("voliro-kept-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_state_comes_back_bit_for_bit_and_a_damaged_file_is_refused() {
        let d = dir("roundtrip");
        let mut state = voliro_interfaces::PositionControlState::default();
        state.header.cycle_stamp_ns = 123_000_000;
        state.integral_m_s2[1] = -0.25;
        write(&d, "position-control", &bytes_of(&state)).unwrap();
        let (bytes, _) = read(&d, "position-control").unwrap().unwrap();
        let back: voliro_interfaces::PositionControlState = from_bytes(&bytes).unwrap();
        assert_eq!(bytes_of(&back), bytes_of(&state));
        assert!(read(&d, "allocator").unwrap().is_none());

        // One flipped bit in the payload, then a file cut short: neither is used.
        let file = path(&d, "position-control");
        let mut data = std::fs::read(&file).unwrap();
        let last = data.len() - 1;
        data[last] ^= 1;
        std::fs::write(&file, &data).unwrap();
        assert!(read(&d, "position-control").is_err());
        std::fs::write(&file, &data[..HEADER_LEN + 3]).unwrap();
        assert!(read(&d, "position-control").is_err());
        let _ = std::fs::remove_dir_all(&d);
    }
}
