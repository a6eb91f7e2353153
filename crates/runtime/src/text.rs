//! Fixed-size, NUL-padded text fields of bus messages (process names, paths, reasons).

/// `s` in a NUL-padded array, cut at a character boundary if it does not fit (one byte is
/// always left for the NUL, so a reader finds the end).
pub fn fixed<const N: usize>(s: &str) -> [u8; N] {
    let mut out = [0u8; N];
    let mut len = s.len().min(N.saturating_sub(1));
    while !s.is_char_boundary(len) {
        len -= 1;
    }
    out[..len].copy_from_slice(&s.as_bytes()[..len]);
    out
}

/// The text of a NUL-padded field (invalid UTF-8 is replaced, never trusted).
pub fn text(bytes: &[u8]) -> String {
    let len = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    String::from_utf8_lossy(&bytes[..len]).into_owned()
}

/// Whether `s` fits a field of `N` bytes whole.
pub fn fits<const N: usize>(s: &str) -> bool {
    s.len() < N
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_cut_at_a_character_boundary() {
        let field: [u8; 8] = fixed("allocator");
        assert_eq!(text(&field), "allocat");
        let field: [u8; 32] = fixed("position-control");
        assert_eq!(text(&field), "position-control");
        // "é" is two bytes: a cut through it drops the whole character.
        let field: [u8; 3] = fixed("aé");
        assert_eq!(text(&field), "a");
        assert!(fits::<4>("abc") && !fits::<4>("abcd"));
    }
}
