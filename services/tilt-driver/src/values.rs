//! The values an answer can have. A number outside them is not a reading: the line is garbage
//! (or belongs to another request), and it is never interpreted.

/// `OST` bits the driver acts on (manual 5.5).
pub const OST_DEVIATION_ERROR: i64 = 1 << 5;
pub const OST_OVERTEMPERATURE: i64 = 1 << 7;
/// Every bit the manual's `OST` table has (5.5: bits 0–12, 13–15 reserved for further inputs,
/// 16 position attained). A set bit above them does not exist.
pub const OST_DEFINED_BITS: i64 = (1 << 17) - 1;
/// The position counter's range (the manual's range of `LA`, `LL` and `HO`).
pub const MAX_POSITION_COUNTS: i64 = 1_800_000_000;

/// What a numeric answer is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    /// `POS`, `TPOS`: counts.
    Position,
    /// `OST`: a bit field.
    Status,
}

impl Quantity {
    /// Why `value` cannot be this quantity, if it cannot.
    pub fn impossible(self, value: i64) -> Option<&'static str> {
        match self {
            Quantity::Position if value.abs() > MAX_POSITION_COUNTS => {
                Some("beyond the position counter's range")
            }
            Quantity::Status if value < 0 => Some("a negative bit field"),
            Quantity::Status if value & !OST_DEFINED_BITS != 0 => {
                Some("OST bits that do not exist")
            }
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_that_cannot_be_are_named() {
        assert_eq!(Quantity::Status.impossible(0), None);
        assert_eq!(
            Quantity::Status.impossible((1 << 16) | OST_OVERTEMPERATURE),
            None
        );
        assert!(Quantity::Status.impossible(-36_669).is_some());
        assert!(Quantity::Status.impossible(1 << 17).is_some());
        assert!(
            Quantity::Status.impossible(200_000).is_some(),
            "a position read as OST"
        );
        assert_eq!(Quantity::Position.impossible(-1_800_000_000), None);
        assert!(Quantity::Position.impossible(1_800_000_001).is_some());
    }
}
