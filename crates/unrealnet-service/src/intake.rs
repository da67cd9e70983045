//! What a robot's messages are checked against on arrival, before any
//! decoding or prediction work: a token bucket of scans per second, and the
//! sender's sequence numbers, whose gaps are scans lost in transport.

use std::time::Instant;

/// A token bucket: `rate_per_s` tokens a second, at most `burst` saved.
#[derive(Debug, Clone)]
pub struct TokenBucket {
    rate_per_s: f64,
    burst: f64,
    tokens: f64,
    at: Instant,
}

impl TokenBucket {
    /// A full bucket.
    pub fn new(rate_per_s: f64, burst: f64) -> Self {
        Self {
            rate_per_s,
            burst,
            tokens: burst,
            at: Instant::now(),
        }
    }

    /// Takes one token at `now`; false when the bucket is empty.
    pub fn take_at(&mut self, now: Instant) -> bool {
        let dt = now.saturating_duration_since(self.at).as_secs_f64();
        self.at = now;
        self.tokens = (self.tokens + dt * self.rate_per_s).min(self.burst);
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

/// What one sequence number or stamp says about the sender's numbering.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Gap {
    /// Scans it shows lost in transport (at most `limits.max_sequence_gap`).
    pub lost: u64,
    /// The numbering jumped further than a plausible gap (a restarted
    /// sender, or a forged number): counted apart, never as loss.
    pub restart: bool,
}

/// Gaps in a sender's sequence numbers (1, 2, 3, ...; 0 = not numbered).
#[derive(Debug, Clone, Default)]
pub struct SequenceGaps {
    last: Option<u64>,
    /// Scans missing between received sequence numbers, in all (saturating).
    pub lost: u64,
    /// Jumps beyond the plausible gap, in all.
    pub restarts: u64,
}

impl SequenceGaps {
    /// Notes sequence number `seq`: a number after the last one shows the
    /// numbers between lost, unless more than `max_gap` are missing, which
    /// is a restart of the numbering (as is a number at or below the last:
    /// a restarted sender, or one overtaken in transport); counting goes on
    /// from `seq`. The loss total never goes down.
    pub fn note(&mut self, seq: u64, max_gap: u64) -> Gap {
        if seq == 0 {
            return Gap::default();
        }
        let gap = match self.last {
            Some(last) if seq > last => {
                let missing = seq - last - 1;
                if missing > max_gap {
                    Gap {
                        lost: 0,
                        restart: true,
                    }
                } else {
                    Gap {
                        lost: missing,
                        restart: false,
                    }
                }
            }
            _ => Gap::default(),
        };
        self.last = Some(seq);
        self.record(gap);
        gap
    }

    /// Adds `gap` to the totals (saturating).
    pub fn record(&mut self, gap: Gap) {
        self.lost = self.lost.saturating_add(gap.lost);
        self.restarts += u64::from(gap.restart);
    }
}

/// Gaps in a sender's stamps, for messages without a counter (ROS 2
/// PointCloud2 headers): once eight intervals are known, an interval of
/// more than 1.5 times their median counts `round(dt / median) - 1` scans
/// as lost.
#[derive(Debug, Clone, Default)]
pub struct StampGaps {
    last_ns: Option<u64>,
    intervals_ns: std::collections::VecDeque<u64>,
}

impl StampGaps {
    /// Intervals the period estimate is the median of.
    pub const WINDOW: usize = 8;

    /// Notes a scan stamped `stamp_ns`: how many scans the gap before it
    /// shows lost, or, past `max_gap` periods, a restart (a clock jump or a
    /// forged stamp; the period estimate starts afresh). Stamps going back
    /// (a restarted sender, a reordered message) reset the estimate.
    pub fn note(&mut self, stamp_ns: u64, max_gap: u64) -> Gap {
        let Some(last) = self.last_ns.replace(stamp_ns) else {
            return Gap::default();
        };
        if stamp_ns <= last {
            self.intervals_ns.clear();
            return Gap::default();
        }
        let dt = stamp_ns - last;
        let lost = if self.intervals_ns.len() == Self::WINDOW {
            let mut sorted: Vec<u64> = self.intervals_ns.iter().copied().collect();
            sorted.sort_unstable();
            let period = sorted[Self::WINDOW / 2].max(1);
            if dt as f64 > 1.5 * period as f64 {
                ((dt as f64 / period as f64).round() as u64).saturating_sub(1)
            } else {
                0
            }
        } else {
            0
        };
        if lost > max_gap {
            self.intervals_ns.clear();
            return Gap {
                lost: 0,
                restart: true,
            };
        }
        if lost == 0 {
            if self.intervals_ns.len() == Self::WINDOW {
                self.intervals_ns.pop_front();
            }
            self.intervals_ns.push_back(dt);
        }
        Gap {
            lost,
            restart: false,
        }
    }
}

/// A robot's intake state.
#[derive(Debug, Clone)]
pub struct Intake {
    /// Scans per second.
    pub bucket: TokenBucket,
    /// Scans refused by the bucket.
    pub rate_limited: u64,
    /// Gaps in the cloud sequence numbers.
    pub gaps: SequenceGaps,
    /// Gaps in the stamps of clouds without sequence numbers (ROS 2).
    pub stamp_gaps: StampGaps,
}

impl Intake {
    /// Intake of `rate_per_s` scans a second, in bursts of as many (at
    /// least one).
    pub fn new(rate_per_s: f64) -> Self {
        Self {
            bucket: TokenBucket::new(rate_per_s, rate_per_s.max(1.0)),
            rate_limited: 0,
            gaps: SequenceGaps::default(),
            stamp_gaps: StampGaps::default(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn bucket_refills_at_its_rate_up_to_its_burst() {
        let t0 = Instant::now();
        let mut b = TokenBucket::new(10.0, 3.0);
        assert!((0..3).all(|_| b.take_at(t0)));
        assert!(!b.take_at(t0));
        // 0.1 s at 10/s: one more
        assert!(b.take_at(t0 + Duration::from_millis(100)));
        assert!(!b.take_at(t0 + Duration::from_millis(100)));
        // a long pause saves no more than the burst
        let later = t0 + Duration::from_secs(60);
        assert!((0..3).all(|_| b.take_at(later)));
        assert!(!b.take_at(later));
    }

    /// A loss of `n` scans.
    fn lost(n: u64) -> Gap {
        Gap {
            lost: n,
            restart: false,
        }
    }

    const RESTART: Gap = Gap {
        lost: 0,
        restart: true,
    };

    #[test]
    fn gaps_count_missing_numbers_only() {
        let mut g = SequenceGaps::default();
        assert_eq!(g.note(1, 1000), lost(0));
        assert_eq!(g.note(2, 1000), lost(0));
        assert_eq!(g.note(5, 1000), lost(2));
        assert_eq!(g.note(0, 1000), lost(0));
        // restart: no loss counted
        assert_eq!(g.note(1, 1000), lost(0));
        assert_eq!(g.note(3, 1000), lost(1));
        assert_eq!(g.lost, 3);
    }

    #[test]
    fn an_absurd_number_is_a_restart_and_the_loss_never_goes_down() {
        let mut g = SequenceGaps::default();
        g.note(1, 1000);
        g.note(2, 1000);
        // the poison: 2^64 - 1 after 2, then 2^63, then on again
        assert_eq!(g.note(u64::MAX, 1000), RESTART);
        assert_eq!(g.note(1 << 63, 1000), lost(0));
        assert_eq!(g.note((1 << 63) + 1001, 1000), lost(1000));
        assert_eq!(g.note((1 << 63) + 2003, 1000), RESTART);
        assert_eq!((g.lost, g.restarts), (1000, 2));
        // the totals saturate instead of wrapping
        g.lost = u64::MAX - 1;
        g.record(lost(5));
        assert_eq!(g.lost, u64::MAX);
    }

    #[test]
    fn stamp_gaps_count_missing_periods_once_the_period_is_known() {
        let mut g = StampGaps::default();
        let ms = 1_000_000;
        // 10 Hz with jitter: no loss while learning or on time
        let mut t = 0;
        for i in 0..12 {
            t += 100 * ms + (i % 3) * ms;
            assert_eq!(g.note(t, 1000), lost(0), "scan {i}");
        }
        // three scans missing
        t += 400 * ms;
        assert_eq!(g.note(t, 1000), lost(3));
        t += 100 * ms;
        assert_eq!(g.note(t, 1000), lost(0));
        // a clock jump of a year is no loss of 300 million scans
        for _ in 0..9 {
            t += 100 * ms;
            g.note(t, 1000);
        }
        assert_eq!(g.note(t + 365 * 86_400_000 * ms, 1000), RESTART);
        // back in time: reset, nothing counted
        assert_eq!(g.note(t - 50 * ms, 1000), lost(0));
        assert_eq!(g.note(t + 500 * ms, 1000), lost(0));
    }
}
