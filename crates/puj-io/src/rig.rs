//! The simulated rig ([`puj_sim::SimulatedRig`]) as the loop's source, sink and clock, on
//! simulated time: `wait_until` advances the simulation, measurements carry their availability
//! time (capture + latency) as `stamp_s` and the capture time as the device stamp.
//! Use one rig in all three roles through [`crate::Shared`].

use puj_core::Pose;
use puj_sim::SimulatedRig;

use crate::clock::Clock;
use crate::device::{Sink, Source};
use crate::error::{Error, Result};
use crate::measurement::Measurement;

impl Source for SimulatedRig {
    fn read(&mut self, out: &mut Measurement) -> Result<bool> {
        let latency = self.options().latency_s;
        let c = self.latest();
        if c.seq == out.seq && out.stamp_s.is_finite() {
            return Ok(false);
        }
        crate::error::check_frames(out.frames.len(), c.frames.len())?;
        out.stamp_s = c.time_s + latency;
        out.device_stamp_s = Some(c.time_s);
        out.seq = c.seq;
        out.frames.copy_from_slice(&c.frames);
        out.valid.iter_mut().for_each(|v| *v = true);
        Ok(true)
    }

    fn truth(&self, out: &mut [Pose]) -> bool {
        let t = self.true_frames();
        if out.len() != t.len() {
            return false;
        }
        out.copy_from_slice(t);
        true
    }
}

impl Sink for SimulatedRig {
    fn write(&mut self, pressures: &[[f64; 4]]) -> Result<()> {
        self.command(pressures).map_err(Error::from)
    }

    fn vent(&mut self) -> Result<()> {
        SimulatedRig::vent(self);
        Ok(())
    }

    fn actual(&self) -> Option<&[[f64; 4]]> {
        Some(SimulatedRig::actual(self))
    }
}

impl Clock for SimulatedRig {
    fn now(&mut self) -> f64 {
        self.time()
    }

    fn wait_until(&mut self, deadline_s: f64) {
        // A simulation that fails to advance (non-finite state) stops time; the next read
        // then goes stale and the supervisor vents.
        let _ = self.advance_to(deadline_s);
    }
}
