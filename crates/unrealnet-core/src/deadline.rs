//! Request deadlines that long loops check, so work stops when nobody waits
//! for its answer any more.

use crate::error::{Error, Result};
use std::time::{Duration, Instant};

/// The instant after which a request's work stops (`None`: never).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Deadline {
    at: Option<Instant>,
}

impl Deadline {
    /// No deadline.
    pub const NONE: Deadline = Deadline { at: None };

    /// `budget` from now.
    pub fn after(budget: Duration) -> Self {
        Self {
            at: Instant::now().checked_add(budget),
        }
    }

    /// The earlier of two deadlines.
    pub fn min(self, other: Deadline) -> Self {
        match (self.at, other.at) {
            (Some(a), Some(b)) => Self { at: Some(a.min(b)) },
            (a, b) => Self { at: a.or(b) },
        }
    }

    /// The instant, if any.
    pub fn instant(&self) -> Option<Instant> {
        self.at
    }

    /// Time left (zero once passed; `None` without a deadline).
    pub fn remaining(&self) -> Option<Duration> {
        self.at.map(|t| t.saturating_duration_since(Instant::now()))
    }

    /// Whether the deadline has passed.
    pub fn passed(&self) -> bool {
        self.at.is_some_and(|t| Instant::now() >= t)
    }

    /// [`Error::DeadlineExceeded`] naming `stage` once the deadline passed.
    pub fn check(&self, stage: &str) -> Result<()> {
        match self.at {
            Some(t) if Instant::now() >= t => Err(Error::DeadlineExceeded {
                what: format!(
                    "the request's deadline passed {:.0} ms before {stage} finished; its work was stopped",
                    t.elapsed().as_secs_f64() * 1e3
                ),
            }),
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn passed_deadline_names_the_stage() {
        assert!(Deadline::NONE.check("x").is_ok());
        assert!(Deadline::after(Duration::from_secs(60)).check("x").is_ok());
        let d = Deadline::after(Duration::ZERO);
        let e = d.check("inflation").expect_err("passed");
        assert!(e.to_string().contains("inflation"), "{e}");
        let m = Deadline::after(Duration::from_secs(60)).min(d);
        assert!(m.passed());
        assert_eq!(Deadline::NONE.min(d), d);
    }
}
