//! Which IMU samples the filter may integrate once it has refused one.
//!
//! The full-scale check alone lets garbage through: a value of random bits lies below the
//! gyro's 34.9 rad/s or the accelerometer's 157 m/s² with even odds (half of the exponents are
//! negative), so about one garbage sample in 64 has all six readings in range, mostly near
//! zero: free fall at rest. Each such sample would be integrated as the truth, restart the
//! IMU-outage clock, and be held as the stand-in for the refused ones after it. Over a second
//! of garbage the state then falls through the floor and the mocap gate shuts, as measured
//! (`voliro sim` hover with `estimator:sensors/imu garbage` for 1 s: 14 of 1000 samples
//! passed, and the vehicle crashed).
//!
//! So after a refusal, in-range samples are trusted only once `trusted_after_samples` of them
//! have come in a row. A sensor that recovers costs a few milliseconds of stand-in; chance
//! lets K garbage samples through in a row with odds of 64^-K.

/// What the trust says of an in-range sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Trust {
    /// Integrate it.
    Trusted,
    /// Refuse it: only `in_a_row` in-range samples have come since the last refusal.
    NotYet { in_a_row: u32 },
}

/// The trust of the IMU stream, sample by sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImuTrust {
    required: u32,
    /// In-range samples since the last refusal; None while trusted.
    since_refusal: Option<u32>,
}

impl ImuTrust {
    /// `required` ≥ 1 in-range samples in a row restore trust after a refusal (1: the first).
    pub fn new(required: u32) -> Self {
        Self {
            required: required.max(1),
            since_refusal: None,
        }
    }

    pub fn required(&self) -> u32 {
        self.required
    }

    /// For the handover: in-range samples since the last refusal, None while trusted.
    pub fn since_refusal(&self) -> Option<u32> {
        self.since_refusal
    }

    /// Continues a predecessor's trust (a restart or a swap amid a refused stream must not
    /// trust the next in-range sample by default). A count at or past `required` is trust.
    pub fn resume(&mut self, since_refusal: Option<u32>) {
        self.since_refusal = since_refusal.filter(|&n| n < self.required);
    }

    /// A sample was refused (non-finite, beyond full scale).
    pub fn refused(&mut self) {
        self.since_refusal = Some(0);
    }

    /// A sample within range: whether it is trusted.
    pub fn in_range(&mut self) -> Trust {
        let Some(count) = self.since_refusal.as_mut() else {
            return Trust::Trusted;
        };
        *count += 1;
        if *count >= self.required {
            self.since_refusal = None;
            Trust::Trusted
        } else {
            Trust::NotYet { in_a_row: *count }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_clean_stream_is_trusted_from_the_first_sample() {
        let mut t = ImuTrust::new(5);
        assert!((0..100).all(|_| t.in_range() == Trust::Trusted));
    }

    #[test]
    fn after_a_refusal_the_kth_sample_in_a_row_is_the_first_trusted() {
        let mut t = ImuTrust::new(5);
        t.refused();
        for in_a_row in 1..5 {
            assert_eq!(t.in_range(), Trust::NotYet { in_a_row });
        }
        assert_eq!(t.in_range(), Trust::Trusted);
        assert_eq!(t.in_range(), Trust::Trusted);
    }

    #[test]
    fn isolated_in_range_samples_amid_refusals_are_never_trusted() {
        // Garbage's pattern: one in range now and then, refusals around it.
        let mut t = ImuTrust::new(5);
        for _ in 0..100 {
            t.refused();
            assert_ne!(t.in_range(), Trust::Trusted);
            assert_ne!(t.in_range(), Trust::Trusted);
        }
    }

    #[test]
    fn a_resumed_trust_goes_on_counting_where_its_predecessor_stopped() {
        let mut before = ImuTrust::new(5);
        before.refused();
        before.in_range();
        before.in_range();
        let mut after = ImuTrust::new(5);
        after.resume(before.since_refusal());
        assert_eq!(after.in_range(), Trust::NotYet { in_a_row: 3 });
        assert_eq!(after.in_range(), Trust::NotYet { in_a_row: 4 });
        assert_eq!(after.in_range(), Trust::Trusted);
        after.resume(Some(99));
        assert_eq!(after.in_range(), Trust::Trusted);
    }

    #[test]
    fn one_required_trusts_the_first_sample_after_a_refusal() {
        let mut t = ImuTrust::new(1);
        t.refused();
        assert_eq!(t.in_range(), Trust::Trusted);
        assert_eq!(ImuTrust::new(0).required(), 1);
    }
}
