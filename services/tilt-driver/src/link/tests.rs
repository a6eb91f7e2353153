//! The link against a scripted drive: which line is whose, and which values are refused.

use std::collections::VecDeque;
use std::io;
use std::time::Duration;

use super::{Expect, Link, LinkError};
use crate::drive::TiltFault;
use crate::protocol::Answer;
use crate::transport::Transport;
use crate::values::Quantity;

/// Answers each frame written with the next scripted bytes (`None`: nothing, yet).
struct Script {
    answers: VecDeque<Option<&'static [u8]>>,
    readable: VecDeque<u8>,
}

impl Transport for Script {
    fn write_all(&mut self, _bytes: &[u8]) -> io::Result<()> {
        if let Some(Some(answer)) = self.answers.pop_front() {
            self.readable.extend(answer);
        }
        Ok(())
    }

    fn read_some(&mut self, buf: &mut [u8], _timeout: Duration) -> io::Result<usize> {
        let n = buf.len().min(self.readable.len());
        for (slot, byte) in buf.iter_mut().zip(self.readable.drain(..n)) {
            *slot = byte;
        }
        Ok(n)
    }
}

fn link(answers: &[Option<&'static [u8]>]) -> Link {
    let script = Script {
        answers: answers.iter().copied().collect(),
        readable: VecDeque::new(),
    };
    Link::new(Box::new(script), 115_200, Duration::from_millis(1))
}

const POSITION: Expect = Expect::Number(Quantity::Position);
const STATUS: Expect = Expect::Number(Quantity::Status);

#[test]
fn a_late_answer_is_passed_over_and_the_next_request_gets_its_own() {
    // POS goes unanswered; its answer comes late, just ahead of OST's.
    let mut l = link(&[None, Some(b"48892\r\n0\r\n")]);
    assert!(matches!(
        l.request(b"POS\r", None, POSITION, 13),
        Err(LinkError::Timeout { .. })
    ));
    let reply = l.request(b"OST\r", None, STATUS, 13).unwrap();
    assert_eq!(reply.answer, Answer::Number(0), "not the late position");
    assert_eq!(l.stats.late_answers, 1);
    assert!(l.is_settled());
}

#[test]
fn values_that_cannot_be_are_garbage_and_never_read() {
    for (answer, expect) in [
        (&b"-36669\r\n"[..], STATUS),
        (&b"1048576\r\n"[..], STATUS),
        (&b"1900000000\r\n"[..], POSITION),
    ] {
        let mut l = link(&[Some(answer)]);
        let e = l.request(b"X\r", None, expect, 13).unwrap_err();
        assert!(matches!(e, LinkError::Impossible { .. }), "{e}");
        assert_eq!(TiltFault::from_link(&e), TiltFault::Garbage);
        assert!(
            l.is_settled(),
            "it was this request's answer, wrong as it is"
        );
    }
}

#[test]
fn a_marker_settles_an_answer_that_never_came() {
    // LA's OK is lost for good: a GTYP marker's answer shows nothing older is still coming.
    let mut l = link(&[None, Some(b"MCBL 3002 S RS\r\n"), Some(b"-12\r\n")]);
    assert!(l.request(b"LA5\r", None, Expect::Ok, 4).is_err());
    assert_eq!(l.owing(), Some(None));
    l.settle().unwrap();
    assert!(l.is_settled());
    assert_eq!(l.stats.markers, 1);
    let reply = l.request(b"POS\r", None, POSITION, 13).unwrap();
    assert_eq!(reply.answer, Answer::Number(-12));
}

#[test]
fn a_missing_confirmation_shows_in_the_next_answer() {
    // APL1 gets no OK (ANSW1 after a reset) while the TPOS after it is answered.
    let mut l = link(&[None, Some(b"0\r\n")]);
    assert!(l.request(b"APL1\r", None, Expect::Ok, 4).is_err());
    let reply = l.request(b"TPOS\r", None, POSITION, 13).unwrap();
    assert_eq!(reply.unanswered_before, 1);
}

#[test]
fn a_shared_line_asks_no_node_while_another_owes_answers() {
    let mut l = link(&[None]);
    assert!(l.request(b"2POS\r", Some(2), POSITION, 13).is_err());
    let e = l.request(b"3POS\r", Some(3), POSITION, 13).unwrap_err();
    assert!(
        matches!(e, LinkError::Unsettled { owing: Some(2), .. }),
        "{e}"
    );
    assert_eq!(l.forget(), 1);
    assert!(l.is_settled());
}
