//! What a motion-capture source reports: the segment-end frames `{S0..Sn}` of one capture.

use puj_core::Pose;

/// One capture of the arm's n + 1 segment-end frames, base first.
///
/// `stamp_s` is the *local monotonic receive time* (s) on the run's time base (see
/// [`crate::clock`]): when the measurement became available to the loop, not when the camera
/// exposed it. The device's own stamp, on the device's clock, is kept beside it where the driver
/// has one. Staleness is judged on `stamp_s` only.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    /// Local monotonic receive time (s).
    pub stamp_s: f64,
    /// The device's own time stamp (s, device clock), if it has one (NatNet: the frame
    /// timestamp; simulation: the capture time).
    pub device_stamp_s: Option<f64>,
    /// Sequence number: the device's frame number where it has one, else a counter.
    pub seq: u64,
    /// Frames `{S0..Sn}` in the source's world frame (n + 1 poses).
    pub frames: Vec<Pose>,
    /// Per frame: whether it was tracked in this capture. An untracked frame's pose is
    /// meaningless (drivers leave the identity), never the previous pose.
    pub valid: Vec<bool>,
}

impl Measurement {
    /// An empty measurement for `n_frames` frames (identity, invalid, stamp −∞): the buffer a
    /// loop preallocates and sources write into.
    pub fn empty(n_frames: usize) -> Self {
        Self {
            stamp_s: f64::NEG_INFINITY,
            device_stamp_s: None,
            seq: 0,
            frames: vec![Pose::identity(); n_frames],
            valid: vec![false; n_frames],
        }
    }

    /// A measurement with every frame valid.
    pub fn new(stamp_s: f64, seq: u64, frames: Vec<Pose>) -> Self {
        let valid = vec![true; frames.len()];
        Self {
            stamp_s,
            device_stamp_s: None,
            seq,
            frames,
            valid,
        }
    }

    /// Number of frames (n + 1).
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Whether there are no frames.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Whether every frame is valid.
    pub fn all_valid(&self) -> bool {
        self.valid.iter().all(|v| *v)
    }

    /// Copies `other` into `self` without allocating when the sizes agree.
    pub fn copy_from(&mut self, other: &Measurement) {
        self.stamp_s = other.stamp_s;
        self.device_stamp_s = other.device_stamp_s;
        self.seq = other.seq;
        self.frames.clone_from(&other.frames);
        self.valid.clone_from(&other.valid);
    }
}
