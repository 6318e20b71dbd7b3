//! The devices of the loop: a [`Source`] of measurements and a [`Sink`] of pressure commands,
//! a dummy of each, and [`Shared`], one device in several roles.
//!
//! Drivers implement these traits; the safety supervisor sits between the controller and any
//! sink, so a driver never sees an unchecked command. Neither method may block for longer than
//! a fraction of a control period: a driver that waits on a network does so with a timeout.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard};

use puj_core::Pose;

use crate::clock::Clock;
use crate::error::{Error, Result};
use crate::measurement::Measurement;

/// Where measurements come from (motion capture, the simulated rig, a recording).
pub trait Source {
    /// Writes the newest measurement that arrived since the previous call into `out` and
    /// returns `true`; returns `false` (and leaves `out` untouched) when nothing new arrived.
    /// `out` has the arm's n + 1 frames; a source must not allocate when the sizes agree.
    fn read(&mut self, out: &mut Measurement) -> Result<bool>;

    /// Copies the true segment-end frames (n + 1) into `out` and returns `true` where the
    /// source knows them (a simulation), for the record; `false` for real devices.
    fn truth(&self, out: &mut [Pose]) -> bool {
        let _ = out;
        false
    }
}

/// Where pressure commands go (valves).
pub trait Sink {
    /// Commands chamber pressures, `n × [p1..p4]` gauge Pa, already checked and limited by the
    /// safety supervisor.
    fn write(&mut self, pressures: &[[f64; 4]]) -> Result<()>;

    /// Vents every chamber (all set-points to zero gauge). Called on every way out of a run;
    /// must be safe to call repeatedly and after a failed `write`.
    fn vent(&mut self) -> Result<()>;

    /// Actual pressures read back from the device (`n × [p1..p4]`, Pa), where it has them.
    fn actual(&self) -> Option<&[[f64; 4]]> {
        None
    }
}

/// The dummy source: replays a queue of measurements, one per `read`, then reports nothing new.
#[derive(Debug, Clone, Default)]
pub struct ScriptedSource {
    /// Measurements still to deliver, front first.
    pub queue: VecDeque<Measurement>,
}

impl ScriptedSource {
    /// A source that delivers `measurements` in order.
    pub fn new(measurements: impl IntoIterator<Item = Measurement>) -> Self {
        Self {
            queue: measurements.into_iter().collect(),
        }
    }
}

impl Source for ScriptedSource {
    fn read(&mut self, out: &mut Measurement) -> Result<bool> {
        match self.queue.pop_front() {
            Some(m) => {
                out.copy_from(&m);
                Ok(true)
            }
            None => Ok(false),
        }
    }
}

/// The dummy sink: keeps the last command, counts writes and vents, and can be told to fail.
#[derive(Debug, Clone, Default)]
pub struct NullSink {
    /// The last command written (or zeros after a vent).
    pub last: Vec<[f64; 4]>,
    /// Successful writes.
    pub writes: u64,
    /// Vents.
    pub vents: u64,
    /// When set, `write` fails with this message (vent still succeeds).
    pub fail_writes: Option<String>,
}

impl Sink for NullSink {
    fn write(&mut self, pressures: &[[f64; 4]]) -> Result<()> {
        if let Some(m) = &self.fail_writes {
            return Err(Error::device("null sink", m.clone()));
        }
        self.last.clear();
        self.last.extend_from_slice(pressures);
        self.writes += 1;
        Ok(())
    }

    fn vent(&mut self) -> Result<()> {
        self.last.iter_mut().for_each(|p| *p = [0.0; 4]);
        self.vents += 1;
        Ok(())
    }
}

/// One device behind several roles: a clone per role (source, sink, clock), each locking the
/// same device for the length of one call. The simulated rig is source, sink and clock at once.
#[derive(Debug, Default)]
pub struct Shared<T>(pub Arc<Mutex<T>>);

impl<T> Clone for Shared<T> {
    fn clone(&self) -> Self {
        Self(Arc::clone(&self.0))
    }
}

impl<T> Shared<T> {
    /// Wraps `device`.
    pub fn new(device: T) -> Self {
        Self(Arc::new(Mutex::new(device)))
    }

    /// Locks the device (a poisoned lock, left by a panic elsewhere, is taken over: the devices
    /// are plain data and venting must still work).
    pub fn lock(&self) -> MutexGuard<'_, T> {
        crate::thread::lock(&self.0)
    }
}

impl<T: Source> Source for Shared<T> {
    fn read(&mut self, out: &mut Measurement) -> Result<bool> {
        self.lock().read(out)
    }

    fn truth(&self, out: &mut [Pose]) -> bool {
        self.lock().truth(out)
    }
}

impl<T: Sink> Sink for Shared<T> {
    fn write(&mut self, pressures: &[[f64; 4]]) -> Result<()> {
        self.lock().write(pressures)
    }

    fn vent(&mut self) -> Result<()> {
        self.lock().vent()
    }
}

impl<T: Clock> Clock for Shared<T> {
    fn now(&mut self) -> f64 {
        self.lock().now()
    }

    fn wait_until(&mut self, deadline_s: f64) {
        self.lock().wait_until(deadline_s)
    }
}

impl<T: crate::reference::Reference> crate::reference::Reference for Shared<T> {
    fn at(
        &mut self,
        t_s: f64,
    ) -> Result<(puj_core::control::Target, Option<nalgebra::Vector6<f64>>)> {
        self.lock().at(t_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scripted_source_delivers_in_order_then_nothing() {
        let mut s = ScriptedSource::new([
            Measurement::new(0.0, 1, vec![Pose::identity(); 2]),
            Measurement::new(0.1, 2, vec![Pose::identity(); 2]),
        ]);
        let mut m = Measurement::empty(2);
        assert!(s.read(&mut m).unwrap());
        assert_eq!(m.seq, 1);
        assert!(s.read(&mut m).unwrap());
        assert_eq!((m.seq, m.stamp_s), (2, 0.1));
        assert!(!s.read(&mut m).unwrap());
        assert_eq!(m.seq, 2, "a read with nothing new leaves the buffer alone");
    }

    #[test]
    fn null_sink_fails_on_request_but_always_vents() {
        let mut s = NullSink::default();
        s.write(&[[1.0, 2.0, 3.0, 4.0]]).unwrap();
        s.fail_writes = Some("cable pulled".into());
        let e = s.write(&[[1.0; 4]]).unwrap_err();
        assert!(e.to_string().contains("cable pulled"), "{e}");
        s.vent().unwrap();
        assert_eq!((s.writes, s.vents, s.last[0]), (1, 1, [0.0; 4]));
    }

    #[test]
    fn shared_device_is_one_device() {
        let sink = Shared::new(NullSink::default());
        let mut a = sink.clone();
        let mut b = sink.clone();
        a.write(&[[1.0; 4]]).unwrap();
        b.vent().unwrap();
        let s = sink.lock();
        assert_eq!((s.writes, s.vents), (1, 1));
    }
}
