//! The fixed-rate schedule of a loop: absolute deadlines and the overrun (skip) policy.
//!
//! Slot k is due at `t0 + k·period`. A tick that starts a whole period or more after its
//! deadline skips the slots it missed — they are counted as overruns and never caught up in a
//! burst — and runs the newest slot whose deadline has passed. Deadlines are absolute, so the
//! schedule does not drift. The runner and the emulator share it.

/// The deadlines of a loop at a fixed period and the slot due next.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    t0_s: f64,
    period_s: f64,
    next: u64,
}

/// One tick as the schedule judged its start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slot {
    /// Index of the slot the tick runs (counts skipped slots).
    pub index: u64,
    /// Slots skipped before it because the tick started a period or more late (overruns).
    pub skipped: u64,
    /// Deadline of the slot the tick runs (s).
    pub deadline_s: f64,
    /// Start minus `deadline_s` (s): in `[0, period)` for a late tick, < 0 for an early one.
    pub lateness_s: f64,
    /// Start minus the deadline of the first slot it missed (s): the lateness before skipping.
    pub late_s: f64,
}

impl Schedule {
    /// Slot 0 due at `t0_s`, then one every `period_s` (> 0).
    pub fn new(t0_s: f64, period_s: f64) -> Self {
        Self {
            t0_s,
            period_s,
            next: 0,
        }
    }

    /// The period (s).
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// Index of the slot due next.
    pub fn next_slot(&self) -> u64 {
        self.next
    }

    /// Deadline of the slot due next (s).
    pub fn next_deadline_s(&self) -> f64 {
        self.deadline_s(self.next)
    }

    /// Deadline of slot `index` (s).
    pub fn deadline_s(&self, index: u64) -> f64 {
        self.t0_s + index as f64 * self.period_s
    }

    /// Starts a tick at `now_s`: skips the slots missed by a whole period or more, and moves on
    /// past the slot the tick runs.
    pub fn start(&mut self, now_s: f64) -> Slot {
        let late_s = now_s - self.next_deadline_s();
        let skipped = if late_s >= self.period_s {
            (late_s / self.period_s).floor() as u64
        } else {
            0
        };
        let index = self.next + skipped;
        let deadline_s = self.deadline_s(index);
        self.next = index + 1;
        Slot {
            index,
            skipped,
            deadline_s,
            lateness_s: if skipped > 0 {
                now_s - deadline_s
            } else {
                late_s
            },
            late_s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn on_time_ticks_take_every_slot() {
        let mut s = Schedule::new(10.0, 0.5);
        for k in 0..4 {
            assert_eq!(s.next_deadline_s(), 10.0 + 0.5 * k as f64);
            let slot = s.start(s.next_deadline_s() + 0.1);
            assert_eq!((slot.index, slot.skipped), (k, 0));
            assert!((slot.lateness_s - 0.1).abs() < 1e-12);
            assert_eq!(slot.lateness_s, slot.late_s);
        }
        assert_eq!(s.next_slot(), 4);
    }

    #[test]
    fn an_early_start_runs_its_slot_with_negative_lateness() {
        let mut s = Schedule::new(0.0, 1.0);
        let slot = s.start(-0.25);
        assert_eq!((slot.index, slot.skipped, slot.lateness_s), (0, 0, -0.25));
    }

    #[test]
    fn just_under_a_period_late_skips_nothing() {
        let mut s = Schedule::new(0.0, 1.0);
        let slot = s.start(0.999);
        assert_eq!((slot.index, slot.skipped), (0, 0));
        assert_eq!(s.next_deadline_s(), 1.0);
    }

    #[test]
    fn a_late_start_skips_the_missed_slots_without_a_burst() {
        let mut s = Schedule::new(0.0, 1.0);
        s.start(0.0);
        // Due at 1.0, starts at 3.25: slots 1 and 2 are skipped, slot 3 runs 0.25 late.
        let slot = s.start(3.25);
        assert_eq!((slot.index, slot.skipped), (3, 2));
        assert_eq!(slot.deadline_s, 3.0);
        assert!((slot.lateness_s - 0.25).abs() < 1e-12);
        assert!((slot.late_s - 2.25).abs() < 1e-12);
        // The next tick is due at the next deadline, not at the ones it missed.
        assert_eq!(s.next_deadline_s(), 4.0);
        let slot = s.start(4.0);
        assert_eq!((slot.index, slot.skipped, slot.lateness_s), (4, 0, 0.0));
    }

    #[test]
    fn exactly_one_period_late_skips_one_slot() {
        let mut s = Schedule::new(0.0, 0.5);
        let slot = s.start(0.5);
        assert_eq!((slot.index, slot.skipped, slot.lateness_s), (1, 1, 0.0));
    }
}
