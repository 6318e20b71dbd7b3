//! Time: the [`Clock`] trait the runner waits on, the process-wide monotonic time base, a wall
//! clock, a manual (mock) clock, and [`Paced`] (a simulated clock held to wall time).
//!
//! Every time in a run is in seconds on one time base. Real devices stamp what they receive with
//! [`monotonic_s`] (`CLOCK_MONOTONIC`, what Python's `time.monotonic()` reads), and [`WallClock`]
//! reads the same base, so stamps and the loop's `now` compare directly, across processes too. A simulated rig is its own clock (simulated time); a replay's clock is the recorded
//! time.

use std::time::Duration;
#[cfg(not(unix))]
use std::time::Instant;

/// The loop's time source: `now` and an absolute `wait_until`.
pub trait Clock {
    /// Current time (s).
    fn now(&mut self) -> f64;
    /// Returns at (or, if already past, immediately after) `deadline_s`. A simulated clock
    /// advances its simulation to the deadline.
    fn wait_until(&mut self, deadline_s: f64);
}

/// Seconds on `CLOCK_MONOTONIC` itself, the clock Python's `time.monotonic()` reads on Linux:
/// stamps of every process and language on the machine compare directly. Drivers stamp received
/// data with it.
#[cfg(unix)]
pub fn monotonic_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on unix.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    debug_assert_eq!(rc, 0);
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// Seconds on the process-wide monotonic time base (since the first call in this process):
/// without `CLOCK_MONOTONIC`, stamps compare within one process only.
#[cfg(not(unix))]
pub fn monotonic_s() -> f64 {
    use std::sync::OnceLock;
    static EPOCH: OnceLock<Instant> = OnceLock::new();
    EPOCH.get_or_init(Instant::now).elapsed().as_secs_f64()
}

/// The monotonic clock of real runs: waits until absolute deadlines (no drift), in one of three
/// ways (`puj-ctl run --wait`, `docs/realtime.md`):
///
/// * **sleep** (`spin_s` 0): the thread sleeps all the way; the core is free for others, and the
///   wake-up is late by the scheduler's slack (tens of µs);
/// * **hybrid** (the default, `spin_s` 200 µs): sleeps to within `spin_s` of the deadline and
///   spins the rest, so the wake-up error is a few µs; costs `spin_s / period` of a core;
/// * **spin** (`spin_s` infinite): never sleeps. The core stays the loop's between ticks, so
///   nothing else runs there to evict the loop's caches (the warm wait); costs a whole core.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallClock {
    /// Sleep until this long before a deadline, then spin (s); 0 sleeps all the way, infinite
    /// never sleeps.
    pub spin_s: f64,
}

impl Default for WallClock {
    fn default() -> Self {
        Self { spin_s: 200e-6 }
    }
}

impl WallClock {
    /// Sleeps all the way to each deadline.
    pub const SLEEP: Self = Self { spin_s: 0.0 };
    /// Spins all the way to each deadline (the warm wait).
    pub const SPIN: Self = Self {
        spin_s: f64::INFINITY,
    };

    /// Parses a wait mode: `sleep`, `spin`, `hybrid` (a 200 µs margin) or `hybrid:US` (a margin
    /// of US microseconds, finite and ≥ 0). The error says what was expected.
    pub fn parse(text: &str) -> std::result::Result<Self, String> {
        let t = text.trim();
        let bad = || {
            format!(
                "{text:?}: expected sleep, spin, hybrid or hybrid:US (the spin margin in µs, a finite number ≥ 0)"
            )
        };
        match t {
            "sleep" => Ok(Self::SLEEP),
            "spin" => Ok(Self::SPIN),
            "hybrid" => Ok(Self::default()),
            _ => match t.strip_prefix("hybrid:").map(|us| us.trim().parse::<f64>()) {
                Some(Ok(us)) if us.is_finite() && us >= 0.0 => Ok(Self { spin_s: us / 1e6 }),
                _ => Err(bad()),
            },
        }
    }

    /// The mode as [`WallClock::parse`] reads it.
    pub fn name(&self) -> String {
        if self.spin_s == 0.0 {
            "sleep".into()
        } else if self.spin_s.is_infinite() {
            "spin".into()
        } else {
            format!("hybrid:{}", (self.spin_s * 1e9).round() / 1e3)
        }
    }
}

impl Clock for WallClock {
    fn now(&mut self) -> f64 {
        monotonic_s()
    }

    fn wait_until(&mut self, deadline_s: f64) {
        loop {
            let left = deadline_s - monotonic_s();
            if left <= 0.0 {
                return;
            }
            if left > self.spin_s {
                std::thread::sleep(Duration::from_secs_f64(left - self.spin_s));
            } else {
                std::hint::spin_loop();
            }
        }
    }
}

impl<C: Clock + ?Sized> Clock for Box<C> {
    fn now(&mut self) -> f64 {
        (**self).now()
    }

    fn wait_until(&mut self, deadline_s: f64) {
        (**self).wait_until(deadline_s)
    }
}

/// A clock that runs no faster than wall time: `wait_until` advances the inner (simulated)
/// clock, then sleeps until the same time has passed on the monotonic clock since the first
/// call. `--sim --pace` (both front ends) uses it so that the simulated arm moves in real time,
/// for the live view and for run-time targets.
#[derive(Debug)]
pub struct Paced<C> {
    inner: C,
    wall: WallClock,
    /// (inner, wall) time of the first call.
    origin: Option<(f64, f64)>,
}

impl<C: Clock> Paced<C> {
    /// Paces `inner` with the default wait.
    pub fn new(inner: C) -> Self {
        Self::with_wait(inner, WallClock::default())
    }

    /// Paces `inner`, waiting for wall time as `wall` does.
    pub fn with_wait(inner: C, wall: WallClock) -> Self {
        Self {
            inner,
            wall,
            origin: None,
        }
    }

    fn origin(&mut self) -> (f64, f64) {
        *self
            .origin
            .get_or_insert_with(|| (self.inner.now(), self.wall.now()))
    }
}

impl<C: Clock> Clock for Paced<C> {
    fn now(&mut self) -> f64 {
        let t = self.inner.now();
        self.origin.get_or_insert_with(|| (t, monotonic_s()));
        t
    }

    fn wait_until(&mut self, deadline_s: f64) {
        let (t0, w0) = self.origin();
        self.inner.wait_until(deadline_s);
        self.wall.wait_until(w0 + (deadline_s - t0));
    }
}

/// A clock that moves only when told: `wait_until` jumps to the deadline (plus an optional
/// per-wait lateness, to script overruns). The mock clock of the supervisor and runner tests.
#[derive(Debug, Clone, Default)]
pub struct ManualClock {
    /// Current time (s).
    pub now_s: f64,
    /// Added to every deadline reached by `wait_until` (s): scripted lateness.
    pub lateness_s: f64,
}

impl ManualClock {
    /// A clock at `now_s`.
    pub fn at(now_s: f64) -> Self {
        Self {
            now_s,
            lateness_s: 0.0,
        }
    }

    /// Moves the clock forward by `dt_s`.
    pub fn advance(&mut self, dt_s: f64) {
        self.now_s += dt_s;
    }
}

impl Clock for ManualClock {
    fn now(&mut self) -> f64 {
        self.now_s
    }

    fn wait_until(&mut self, deadline_s: f64) {
        self.now_s = self.now_s.max(deadline_s + self.lateness_s);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `CLOCK_MONOTONIC` itself, not a process-local base that starts near 0.
    #[cfg(target_os = "linux")]
    #[test]
    fn monotonic_s_is_clock_monotonic() {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        let a = monotonic_s();
        // SAFETY: a valid, writable timespec.
        assert_eq!(
            unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) },
            0
        );
        let b = ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9;
        assert!((0.0..0.01).contains(&(b - a)), "{a} vs {b}");
    }

    #[test]
    fn monotonic_base_never_goes_back() {
        let a = monotonic_s();
        let b = monotonic_s();
        assert!(b >= a && a >= 0.0);
    }

    /// Every mode returns at or after each deadline, never before: deadlines in the sleep part,
    /// in the spin margin, at the margin's edge and already past.
    #[test]
    fn every_wait_reaches_its_deadline_and_never_returns_early() {
        for clock in [
            WallClock::SLEEP,
            WallClock::default(),
            WallClock { spin_s: 50e-6 },
            WallClock::SPIN,
        ] {
            let mut c = clock;
            for ahead in [2e-3, 300e-6, 200e-6, 50e-6, 1e-6, 0.0, -1e-3] {
                for _ in 0..5 {
                    let deadline = c.now() + ahead;
                    c.wait_until(deadline);
                    let now = monotonic_s();
                    assert!(
                        now >= deadline,
                        "{}: {ahead} s ahead, {} s early",
                        c.name(),
                        deadline - now
                    );
                }
            }
        }
    }

    #[test]
    fn wait_modes_parse_and_bad_ones_say_what_is_expected() {
        assert_eq!(WallClock::parse("sleep"), Ok(WallClock::SLEEP));
        assert_eq!(WallClock::parse("spin"), Ok(WallClock::SPIN));
        assert_eq!(WallClock::parse("hybrid"), Ok(WallClock::default()));
        assert_eq!(
            WallClock::parse(" hybrid:50 "),
            Ok(WallClock { spin_s: 50e-6 })
        );
        assert_eq!(WallClock::parse("hybrid:0"), Ok(WallClock::SLEEP));
        assert_eq!(WallClock::default().name(), "hybrid:200");
        for name in ["sleep", "spin", "hybrid:350", "hybrid:12.5"] {
            assert_eq!(WallClock::parse(name).unwrap().name(), name);
        }
        for bad in [
            "",
            "warm",
            "hybrid:",
            "hybrid:-1",
            "hybrid:inf",
            "hybrid:NaN",
            "spin:3",
        ] {
            let e = WallClock::parse(bad).unwrap_err();
            assert!(
                e.contains(&format!("{bad:?}")) && e.contains("hybrid:US"),
                "{e}"
            );
        }
    }

    /// The inner clock reaches each deadline, and wall time has passed as much simulated time
    /// as has (no less; how much more is the scheduler's, not asserted).
    #[test]
    fn paced_clock_holds_simulated_time_to_wall_time() {
        let mut c = Paced::new(ManualClock::at(10.0));
        // Wall time from before the first call, which fixes the pacing's origin: taken after
        // it, the origin would lie earlier and the deadlines could come before w0 + Δ.
        let w0 = monotonic_s();
        assert_eq!(c.now(), 10.0);
        for k in 1..=4 {
            let deadline = 10.0 + 0.005 * k as f64;
            c.wait_until(deadline);
            assert_eq!(c.now(), deadline);
            assert!(monotonic_s() - w0 >= deadline - 10.0);
        }
    }

    #[test]
    fn manual_clock_jumps_and_never_goes_back() {
        let mut c = ManualClock::at(1.0);
        c.wait_until(1.5);
        assert_eq!(c.now(), 1.5);
        c.wait_until(1.2);
        assert_eq!(c.now(), 1.5);
        c.lateness_s = 0.01;
        c.wait_until(2.0);
        assert_eq!(c.now(), 2.01);
    }
}
