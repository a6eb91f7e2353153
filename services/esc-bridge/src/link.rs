//! The flight controller's heartbeat and frames: whether the link is alive and whether the FC is
//! armed.
//!
//! The link is alive while both hold: a HEARTBEAT arrived within `heartbeat_timeout_s` (PX4
//! sends 1 Hz), and some valid FC frame arrived within `fc_silence_timeout_s`. The second one
//! finds a silent FC in milliseconds: PX4 streams HIGHRES_IMU at hundreds of Hz to this bridge,
//! so a pause of 20 ms is a link that has stopped, long before a heartbeat is missed.

/// What the heartbeat says at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinkView {
    /// A heartbeat arrived within its timeout and a valid FC frame within the silence timeout.
    pub alive: bool,
    /// The newest heartbeat reported MAV_MODE_FLAG_SAFETY_ARMED. It keeps its last value while
    /// the link is lost: the FC may well still be armed and flying.
    pub armed: bool,
    /// Time since the newest heartbeat, or `None` if none has arrived yet.
    pub heartbeat_age_ns: Option<u64>,
    /// Time since the newest valid FC frame of any message, or `None` if none has arrived.
    pub frame_age_ns: Option<u64>,
    /// Some heartbeat since the bridge started reported the FC disarmed: the bridge saw the
    /// arming happen (the vehicle is on the ground). False for a bridge that joined an armed FC,
    /// perhaps in flight (a restart).
    pub disarmed_seen: bool,
}

impl LinkView {
    /// A live link of an armed or disarmed FC (for tests).
    pub fn live(armed: bool) -> Self {
        Self {
            alive: true,
            armed,
            heartbeat_age_ns: Some(0),
            frame_age_ns: Some(0),
            disarmed_seen: true,
        }
    }
}

/// The heartbeat watchdog.
#[derive(Debug, Clone)]
pub struct LinkMonitor {
    timeout_ns: u64,
    silence_ns: u64,
    last_heartbeat_ns: Option<u64>,
    last_frame_ns: Option<u64>,
    armed: bool,
    disarmed_seen: bool,
    heartbeats: u64,
}

impl LinkMonitor {
    pub fn new(timeout_s: f64, silence_timeout_s: f64) -> Self {
        Self {
            timeout_ns: (timeout_s * 1e9) as u64,
            silence_ns: (silence_timeout_s * 1e9) as u64,
            last_heartbeat_ns: None,
            last_frame_ns: None,
            armed: false,
            disarmed_seen: false,
            heartbeats: 0,
        }
    }

    /// A heartbeat from the flight controller arrived at `now_ns`.
    pub fn on_heartbeat(&mut self, now_ns: u64, armed: bool) {
        self.last_heartbeat_ns = Some(now_ns);
        self.last_frame_ns = Some(now_ns);
        self.armed = armed;
        self.disarmed_seen |= !armed;
        self.heartbeats += 1;
    }

    /// Valid FC frames (of any message) arrived at `now_ns`.
    pub fn on_frames(&mut self, now_ns: u64) {
        self.last_frame_ns = Some(now_ns);
    }

    /// Time since the newest valid FC frame, if any.
    pub fn frame_age_ns(&self, now_ns: u64) -> Option<u64> {
        self.last_frame_ns.map(|t| now_ns.saturating_sub(t))
    }

    /// Heartbeats accepted so far.
    pub fn heartbeats(&self) -> u64 {
        self.heartbeats
    }

    pub fn view(&self, now_ns: u64) -> LinkView {
        let age = self.last_heartbeat_ns.map(|t| now_ns.saturating_sub(t));
        let frames = self.frame_age_ns(now_ns);
        LinkView {
            alive: age.is_some_and(|a| a <= self.timeout_ns)
                && frames.is_some_and(|a| a <= self.silence_ns),
            armed: self.armed,
            heartbeat_age_ns: age,
            frame_age_ns: frames,
            disarmed_seen: self.disarmed_seen,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn no_heartbeat_means_no_link_and_disarmed() {
        let m = LinkMonitor::new(0.5, 0.5);
        let v = m.view(10 * MS);
        assert_eq!(
            v,
            LinkView {
                alive: false,
                armed: false,
                heartbeat_age_ns: None,
                frame_age_ns: None,
                disarmed_seen: false,
            }
        );
    }

    #[test]
    fn the_link_is_alive_up_to_the_timeout_and_lost_after() {
        let mut m = LinkMonitor::new(0.5, 0.5);
        m.on_heartbeat(100 * MS, true);
        assert!(m.view(100 * MS).alive);
        assert!(m.view(600 * MS).alive, "exactly at the timeout");
        let lost = m.view(600 * MS + 1);
        assert!(!lost.alive);
        assert!(lost.armed, "the last known arming state is kept");
        assert!(!lost.disarmed_seen, "joined an armed FC");
        assert_eq!(lost.heartbeat_age_ns, Some(500 * MS + 1));
        m.on_heartbeat(700 * MS, false);
        let back = m.view(701 * MS);
        assert!(back.alive && !back.armed);
        assert!(back.disarmed_seen, "the disarm was seen");
        assert_eq!(m.heartbeats(), 2);
    }

    #[test]
    fn a_silent_fc_is_a_lost_link_long_before_its_heartbeat_is_missed() {
        let mut m = LinkMonitor::new(2.5, 0.02);
        m.on_heartbeat(0, true);
        for k in 1..=100 {
            m.on_frames(k * MS);
        }
        assert!(m.view(120 * MS).alive, "exactly at the silence timeout");
        let silent = m.view(120 * MS + 1);
        assert!(!silent.alive && silent.armed);
        assert_eq!(m.frame_age_ns(120 * MS + 1), Some(20 * MS + 1));
        m.on_frames(130 * MS);
        assert!(
            m.view(130 * MS).alive,
            "frames again, heartbeat within its timeout"
        );
        assert!(
            !m.view(2_600 * MS).alive,
            "frames alone are not a heartbeat"
        );
    }

    #[test]
    fn a_clock_that_steps_back_does_not_underflow() {
        let mut m = LinkMonitor::new(0.5, 0.5);
        m.on_heartbeat(100 * MS, true);
        assert_eq!(m.view(50 * MS).heartbeat_age_ns, Some(0));
    }
}
