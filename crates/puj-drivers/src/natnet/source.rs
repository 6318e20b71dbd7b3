//! [`NatNetSource`]: rigid bodies of a NatNet stream → the arm's segment-end frames.
//!
//! Frame `i` is rigid body `bodies[i]` (base first). With `T_w_b` the body's pose in the mocap
//! world, `offset` the pose of its pivot in the segment-end frame and `registration` the mocap
//! world in the arm's base frame, the frame is `S_i = registration · T_w_b · offset⁻¹`. A body
//! that is missing from a frame, flagged untracked (params bit 0 clear) or carries a
//! non-finite or zero quaternion gives `valid[i] = false` and the identity pose, never the
//! previous pose.

use nalgebra::{Quaternion, Rotation3, Translation3, UnitQuaternion};
use puj_core::Pose;
use puj_core::config::mocap::{BodyRef, MocapBackend, MocapConfig, TransformConfig};

use super::client::{NatNetClient, NatNetClientConfig, ReceivedFrame};
use super::message::{ModelDefs, RigidBody};
use puj_io::clock::monotonic_s;
use puj_io::device::Source;
use puj_io::error::{Error, Result};
use puj_io::measurement::Measurement;

/// Where frames come from: the NatNet client, or a test double.
pub trait FrameFeed {
    /// Moves the newest frame since the previous call into `out`; `false` if none.
    fn latest(&mut self, out: &mut ReceivedFrame) -> Result<bool>;
    /// The device name for errors.
    fn name(&self) -> &str;
    /// What arrived instead of frames since the last frame, if anything did
    /// ([`NatNetClient::undecodable_since_frame`]); `None` by default.
    fn undecodable_since_frame(&self) -> Option<String> {
        None
    }
}

impl FrameFeed for NatNetClient {
    fn latest(&mut self, out: &mut ReceivedFrame) -> Result<bool> {
        NatNetClient::latest(self, out)
    }
    fn name(&self) -> &str {
        NatNetClient::name(self)
    }
    fn undecodable_since_frame(&self) -> Option<String> {
        NatNetClient::undecodable_since_frame(self)
    }
}

/// The error of a stream without a new frame for `timeout_s`: a timeout ("no answer") if
/// nothing came, a device error saying what came if packets did but none was a frame.
fn no_frame<F: FrameFeed>(feed: &F, timeout_s: f64) -> Error {
    match feed.undecodable_since_frame() {
        Some(what) => Error::device(
            feed.name(),
            format!("undecodable stream: no frame within {timeout_s} s; {what}"),
        ),
        None => Error::Timeout {
            device: feed.name().to_owned(),
            timeout_s,
        },
    }
}

/// One configured body: its streaming id and the pose of its pivot in its segment-end frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceBody {
    pub id: i32,
    /// Pivot in the segment-end frame (`T_S_pivot`).
    pub offset: Pose,
}

/// A [`Source`] of segment-end frames from a NatNet stream.
pub struct NatNetSource<F: FrameFeed = NatNetClient> {
    feed: F,
    bodies: Vec<SourceBody>,
    /// Inverses of the offsets, computed once.
    offsets_inv: Vec<Pose>,
    registration: Pose,
    stale_after_s: f64,
    buf: ReceivedFrame,
    last_s: f64,
}

/// A [`TransformConfig`] as a pose.
pub fn transform_pose(t: &TransformConfig) -> Pose {
    let [x, y, z, w] = t.rotation_xyzw;
    let q = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
    Pose::from_parts(Translation3::from(t.translation_m), q.to_rotation_matrix())
}

/// A rigid body's pose in the mocap world, if it is usable (tracked, finite, non-zero
/// quaternion).
pub fn body_pose(b: &RigidBody) -> Option<Pose> {
    if !b.tracking_valid() {
        return None;
    }
    let p = b.position.map(f64::from);
    let [x, y, z, w] = b.rotation.map(f64::from);
    let q = Quaternion::new(w, x, y, z);
    let norm = q.norm();
    if !(p.iter().all(|v| v.is_finite()) && norm.is_finite() && norm > 1e-6) {
        return None;
    }
    let r: Rotation3<f64> = UnitQuaternion::from_quaternion(q).to_rotation_matrix();
    Some(Pose::from_parts(Translation3::from(p), r))
}

/// Resolves configured bodies to streaming ids (names through the model definitions).
pub fn resolve_bodies(bodies: &[BodyRef], defs: &ModelDefs, device: &str) -> Result<Vec<i32>> {
    bodies
        .iter()
        .enumerate()
        .map(|(i, b)| match b {
            BodyRef::Id(id) => Ok(*id),
            BodyRef::Name(n) => defs.rigid_body_id(n).ok_or_else(|| {
                let known: Vec<&str> = defs.rigid_bodies().map(|b| b.name.as_str()).collect();
                Error::device(
                    device,
                    format!("mocap.bodies[{i}] = {n:?} is not a rigid body of the server (it has {known:?})"),
                )
            }),
        })
        .collect()
}

impl<F: FrameFeed> NatNetSource<F> {
    /// A source over `feed`. `registration` is the mocap world in the base frame.
    pub fn new(feed: F, bodies: Vec<SourceBody>, registration: Pose, stale_after_s: f64) -> Self {
        let offsets_inv = bodies.iter().map(|b| b.offset.inverse()).collect();
        Self {
            feed,
            bodies,
            offsets_inv,
            registration,
            stale_after_s,
            buf: ReceivedFrame::default(),
            last_s: monotonic_s(),
        }
    }

    /// The feed (the client).
    pub fn feed(&self) -> &F {
        &self.feed
    }

    /// The configured bodies.
    pub fn bodies(&self) -> &[SourceBody] {
        &self.bodies
    }

    /// The newest raw frame that [`Source::read`] consumed.
    pub fn last_frame(&self) -> &ReceivedFrame {
        &self.buf
    }
}

impl NatNetSource<NatNetClient> {
    /// Connects to the server of a `[mocap]` section with `backend = "natnet"` and resolves
    /// its bodies.
    pub fn from_config(cfg: &MocapConfig) -> Result<Self> {
        if cfg.backend != MocapBackend::Natnet {
            return Err(Error::device(
                "natnet",
                format!("mocap.backend = {:?} is not \"natnet\"", cfg.backend),
            ));
        }
        cfg.validate().map_err(puj_core::Error::Config)?;
        let ip = |s: &str| s.parse().unwrap_or(std::net::Ipv4Addr::UNSPECIFIED);
        let client = NatNetClient::connect(&NatNetClientConfig {
            server: ip(&cfg.server),
            local: ip(&cfg.local),
            command_port: cfg.command_port,
            data_port: cfg.data_port,
            multicast: cfg.multicast,
            multicast_group: ip(&cfg.multicast_group),
            ..NatNetClientConfig::default()
        })?;
        let ids = resolve_bodies(&cfg.bodies, client.model_defs(), client.name())?;
        let bodies = ids
            .into_iter()
            .enumerate()
            .map(|(i, id)| SourceBody {
                id,
                offset: cfg.offsets.get(i).map_or(Pose::identity(), transform_pose),
            })
            .collect();
        Ok(Self::new(
            client,
            bodies,
            transform_pose(&cfg.registration),
            cfg.stale_after_s,
        ))
    }
}

impl NatNetSource<NatNetClient> {
    /// Waits (polling every ms) until the client has received a frame, without consuming it, so
    /// that a loop's first tick has a measurement. Fails after `timeout_s` naming the server: a
    /// timeout, or what came instead of frames.
    pub fn wait_for_frame(&self, timeout_s: f64) -> Result<()> {
        let deadline = monotonic_s() + timeout_s;
        while self.feed.stats().0 == 0 {
            if monotonic_s() >= deadline {
                return Err(no_frame(&self.feed, timeout_s));
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        Ok(())
    }

    /// Releases the connection ([`NatNetClient::close`]); reads after it find nothing new.
    pub fn close(&mut self) {
        self.feed.close();
    }
}

impl<F: FrameFeed> Source for NatNetSource<F> {
    fn read(&mut self, out: &mut Measurement) -> Result<bool> {
        if out.frames.len() != self.bodies.len() || out.valid.len() != self.bodies.len() {
            return Err(Error::device(
                self.feed.name(),
                format!(
                    "measurement has {} frames, mocap.bodies has {}",
                    out.frames.len(),
                    self.bodies.len()
                ),
            ));
        }
        if !self.feed.latest(&mut self.buf)? {
            let quiet = monotonic_s() - self.last_s;
            if quiet > self.stale_after_s {
                return Err(no_frame(&self.feed, self.stale_after_s));
            }
            return Ok(false);
        }
        let f = &self.buf.frame;
        self.last_s = self.buf.received_s;
        out.stamp_s = self.buf.received_s;
        out.device_stamp_s = Some(f.timestamp_s);
        out.seq = u64::try_from(f.frame_number).unwrap_or(0);
        for (i, body) in self.bodies.iter().enumerate() {
            match f.rigid_body(body.id).and_then(body_pose) {
                Some(t) => {
                    out.frames[i] = self.registration * t * self.offsets_inv[i];
                    out.valid[i] = true;
                }
                None => {
                    out.frames[i] = Pose::identity();
                    out.valid[i] = false;
                }
            }
        }
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A feed that never has a frame; `garbage` says what came instead, if anything.
    struct NoFrames {
        garbage: Option<&'static str>,
    }

    impl FrameFeed for NoFrames {
        fn latest(&mut self, _out: &mut ReceivedFrame) -> Result<bool> {
            Ok(false)
        }
        fn name(&self) -> &str {
            "natnet 127.0.0.1:1510"
        }
        fn undecodable_since_frame(&self) -> Option<String> {
            self.garbage.map(str::to_owned)
        }
    }

    /// A stream without frames past `stale_after_s` fails naming the server: a timeout when
    /// nothing came, a device error saying what came when packets did but none was a frame.
    #[test]
    fn a_stale_stream_says_whether_it_was_silent_or_undecodable() {
        let body = SourceBody {
            id: 1,
            offset: Pose::identity(),
        };
        let mut m = Measurement::empty(1);
        for (garbage, expected) in [
            (None, "natnet 127.0.0.1:1510: no answer within 0 s"),
            (
                Some("3 packets since the last frame, none a NatNet frame (…)"),
                "natnet 127.0.0.1:1510: undecodable stream: no frame within 0 s; 3 packets since \
                 the last frame, none a NatNet frame (…)",
            ),
        ] {
            let feed = NoFrames { garbage };
            let mut source = NatNetSource::new(feed, vec![body.clone()], Pose::identity(), 0.0);
            std::thread::sleep(std::time::Duration::from_millis(2));
            let e = source.read(&mut m).unwrap_err();
            assert_eq!(e.to_string(), expected);
            let timeout = matches!(e, Error::Timeout { .. });
            assert_eq!(timeout, garbage.is_none(), "{e:?}");
        }
    }
}
