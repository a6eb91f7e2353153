//! The answers a line still owes, in the order they are owed: how a line is matched to its
//! request when the lines themselves carry nothing that names one.
//!
//! Why this cannot mis-pair. A drive answers its frames one at a time and in order, one line
//! per frame that its answer mode answers, and a line is a byte stream: an answer is never
//! overtaken by a later one. So when a line arrives, every owed answer older than the one it
//! belongs to has either arrived already or never will. Lines fall into classes that only
//! certain requests can produce (a confirmation or error string only a command, a number only a
//! numeric query, text only `GTYP`/`VER`), and a line of a class is placed on the *oldest* owed
//! answer of that class, everything older being settled with it. If the line is in fact a
//! newer answer (the oldest one was lost), the entries it settles are older still, so the
//! ledger can only ever owe too much, never too little: no answer can arrive that the ledger
//! has already settled. A value is read as a request's only when the line is placed on that
//! request as the newest and only owed answer of its class; a late answer lands on its own
//! timed-out request and is discarded. What the ledger cannot do is tell a lost answer from
//! a late one: such an entry is settled by a *marker*, a query of another class (`settle`).
//!
//! Two things are outside this argument and have their own guards: line noise that forges a
//! well-formed line of the right class (the protocol has no checksum; the value checks and the
//! position jump check stand behind it), and answers of *different* nodes on a shared line,
//! which are not ordered with each other: there the ledger holds one node's answers at a time.

use std::collections::VecDeque;

use crate::protocol::Answer;

/// What an answer line can be, by which requests can produce it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Class {
    /// `OK` or one of the manual's error strings: the answer to a command under `ANSW2`.
    Confirm,
    /// A number: `POS`, `TPOS`, `OST`.
    Number,
    /// Text: `GTYP`, `VER`.
    Text,
}

impl Class {
    /// The class of a well-formed line; `None` for one no request produces (a notification,
    /// or a fragment such as an `OK` that lost a byte).
    pub fn of(answer: &Answer) -> Option<Class> {
        match answer {
            Answer::Ok | Answer::Error(_) => Some(Class::Confirm),
            Answer::Number(_) => Some(Class::Number),
            Answer::Text(t) if t.len() >= 2 && t.bytes().any(|b| b.is_ascii_alphabetic()) => {
                Some(Class::Text)
            }
            Answer::Text(_) | Answer::Notification(_) => None,
        }
    }
}

/// Where a line was placed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Placed {
    /// On the newest request, the only owed answer of its class: it is that request's.
    Newest,
    /// On an older request: a late answer (or one whose request's own answer was lost).
    Older,
    /// Nothing of its class is owed.
    Unowed,
}

/// Consecutive owed answers of one class (long runs build up while a drive is mute).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Run {
    class: Class,
    count: u32,
}

/// The owed answers of one line, all of one node (see the module documentation).
#[derive(Debug, Default)]
pub struct Ledger {
    node: Option<u8>,
    runs: VecDeque<Run>,
    /// Owed answers settled by a newer answer since [`Ledger::take_unanswered`] was called.
    unanswered: u32,
}

impl Ledger {
    pub fn is_empty(&self) -> bool {
        self.runs.is_empty()
    }

    /// The node the owed answers are due from (meaningless when empty).
    pub fn node(&self) -> Option<u8> {
        self.node
    }

    /// The class of the oldest owed answer.
    pub fn head(&self) -> Option<Class> {
        self.runs.front().map(|r| r.class)
    }

    pub fn owed(&self) -> u32 {
        self.runs.iter().map(|r| r.count).sum()
    }

    /// A request went out whose answer is of `class`. The caller keeps to one node at a time.
    pub fn owe(&mut self, node: Option<u8>, class: Class) {
        if self.runs.is_empty() {
            self.node = node;
        }
        debug_assert_eq!(self.node, node, "one node's answers at a time");
        match self.runs.back_mut() {
            Some(run) if run.class == class => run.count += 1,
            _ => self.runs.push_back(Run { class, count: 1 }),
        }
    }

    /// Places a line of `class` (see the module documentation).
    pub fn place(&mut self, class: Class) -> Placed {
        let Some(at) = self.runs.iter().position(|r| r.class == class) else {
            return Placed::Unowed;
        };
        for settled in self.runs.drain(..at) {
            self.unanswered += settled.count;
        }
        let newest = self.runs.len() == 1 && self.runs[0].count == 1;
        self.runs[0].count -= 1;
        if self.runs[0].count == 0 {
            self.runs.pop_front();
        }
        if newest {
            Placed::Newest
        } else {
            Placed::Older
        }
    }

    /// How many owed answers a newer answer showed to be missing since the last call: the
    /// drive answered a later frame but not these.
    pub fn take_unanswered(&mut self) -> u32 {
        std::mem::take(&mut self.unanswered)
    }

    /// Gives up on every owed answer (a shared line's node that stays silent); returns how
    /// many. Unlike everything else here this is a presumption, not a proof.
    pub fn forget(&mut self) -> u32 {
        let owed = self.owed();
        self.runs.clear();
        owed
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use Class::{Confirm, Number, Text};

    #[test]
    fn a_late_answer_lands_on_its_own_request_and_the_next_one_is_read_as_the_newest() {
        let mut l = Ledger::default();
        l.owe(None, Number); // POS, timed out
        l.owe(None, Number); // OST
        assert_eq!(l.place(Number), Placed::Older, "the late POS answer");
        assert_eq!(l.place(Number), Placed::Newest, "OST's own");
        assert!(l.is_empty());
        assert_eq!(l.take_unanswered(), 0);
    }

    #[test]
    fn an_answer_of_another_class_settles_everything_older() {
        let mut l = Ledger::default();
        l.owe(Some(3), Confirm); // LA, its OK lost
        l.owe(Some(3), Number);
        l.owe(Some(3), Text); // a GTYP marker
        assert_eq!(l.head(), Some(Confirm));
        assert_eq!(l.place(Text), Placed::Newest);
        assert!(l.is_empty());
        assert_eq!(l.take_unanswered(), 2);
        assert_eq!(l.node(), Some(3));
    }

    #[test]
    fn a_lost_answer_only_ever_makes_the_ledger_owe_too_much() {
        let mut l = Ledger::default();
        l.owe(None, Number); // lost
        l.owe(None, Number); // answered
        assert_eq!(l.place(Number), Placed::Older, "not trusted as the newest");
        assert_eq!(l.owed(), 1);
        // A marker of another class settles it.
        l.owe(None, Text);
        assert_eq!(l.place(Text), Placed::Newest);
        assert!(l.is_empty());
    }

    #[test]
    fn unowed_lines_change_nothing_and_runs_keep_the_count() {
        let mut l = Ledger::default();
        assert_eq!(l.place(Confirm), Placed::Unowed);
        for _ in 0..1000 {
            l.owe(None, Text);
        }
        assert_eq!(l.owed(), 1000);
        assert_eq!(l.place(Number), Placed::Unowed);
        assert_eq!(l.forget(), 1000);
        assert!(l.is_empty());
    }

    #[test]
    fn lines_are_classed_by_what_can_produce_them() {
        use crate::protocol::ErrorAnswer;
        assert_eq!(Class::of(&Answer::Ok), Some(Confirm));
        assert_eq!(
            Class::of(&Answer::Error(ErrorAnswer::InvalidParameter)),
            Some(Confirm)
        );
        assert_eq!(Class::of(&Answer::Number(-3)), Some(Number));
        assert_eq!(Class::of(&Answer::Text("MCBL 3002".into())), Some(Text));
        assert_eq!(
            Class::of(&Answer::Text("K".into())),
            None,
            "an OK that lost a byte"
        );
        assert_eq!(Class::of(&Answer::Text("-".into())), None);
        assert_eq!(Class::of(&Answer::Notification('p')), None);
    }
}
