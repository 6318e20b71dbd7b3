//! Run-time targets: a [`Reference`] that starts as a fixed target or a trajectory and follows
//! the target messages a planner sends over local UDP or standard input.
//!
//! A message is one line of ASCII text (one UDP datagram, or one line of stdin, at most
//! [`MAX_MESSAGE`] bytes): `x,y,z` (m) for a tip position, or `x,y,z,qx,qy,qz,qw` for a tip
//! pose (unit quaternion, normalised when its norm is within [`QUATERNION_TOLERANCE`] of 1).
//! Fields are separated by commas; spaces around fields and a trailing newline are allowed.
//! Coordinates are in the frame of the measurements (as `--target`). A message that does not
//! parse, has the wrong number of fields, a non-finite value, a quaternion that is not unit, or
//! a position farther than twice the arm's rest length from the base origin is counted as bad
//! and ignored ([`Reject`]); it is never acted on. The newest good message wins; it replaces
//! the starting target or trajectory for the rest of the run (velocity: none).
//!
//! The loop side allocates nothing: UDP is polled without blocking on the loop's thread into a
//! fixed buffer, stdin is read by a thread of its own that hands parsed targets over.
//! See `docs/puj-ctl.md` for the interface.

use std::io::BufRead;
use std::net::{Ipv4Addr, SocketAddrV4, UdpSocket};
use std::sync::{Arc, Mutex};

use nalgebra::{Quaternion, Translation3, UnitQuaternion, Vector3, Vector6};
use puj_core::Pose;
use puj_core::control::Target;
use puj_io::Reference;
use puj_io::thread::lock;

use crate::error::{Error, Result};

/// Longest message (bytes, newline included).
pub const MAX_MESSAGE: usize = 256;
/// How far the quaternion of a pose message may be from unit norm.
pub const QUATERNION_TOLERANCE: f64 = 1e-3;
/// Most datagrams taken from the socket per tick (the rest wait for the next tick).
pub const MAX_DATAGRAMS_PER_TICK: usize = 64;

/// Why a message was ignored.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reject {
    /// Longer than [`MAX_MESSAGE`] bytes.
    TooLong { bytes: usize },
    /// Not UTF-8 text.
    NotText,
    /// Neither 3 nor 7 fields.
    FieldCount { fields: usize },
    /// Field `index` (0-based) is not a number.
    NotANumber { index: usize },
    /// Field `index` is not finite.
    NonFinite { index: usize },
    /// The quaternion's norm is not within [`QUATERNION_TOLERANCE`] of 1.
    NotUnit { norm: f64 },
    /// The position is farther than `limit_m` from the base origin.
    OutOfReach { distance_m: f64, limit_m: f64 },
}

impl std::fmt::Display for Reject {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::TooLong { bytes } => {
                write!(f, "{bytes} bytes, longer than {MAX_MESSAGE}")
            }
            Self::NotText => write!(f, "not UTF-8 text"),
            Self::FieldCount { fields } => {
                write!(f, "{fields} fields; expected x,y,z or x,y,z,qx,qy,qz,qw")
            }
            Self::NotANumber { index } => write!(f, "field {index} is not a number"),
            Self::NonFinite { index } => write!(f, "field {index} is not finite"),
            Self::NotUnit { norm } => write!(
                f,
                "quaternion norm {norm} is not within {QUATERNION_TOLERANCE} of 1"
            ),
            Self::OutOfReach {
                distance_m,
                limit_m,
            } => write!(
                f,
                "position {distance_m} m from the base, beyond {limit_m} m (twice the arm's length; mm instead of m?)"
            ),
        }
    }
}

/// Parses one message (see the [module documentation](self)); `limit_m` bounds the distance of
/// the position from the base origin. Allocates nothing.
pub fn parse(bytes: &[u8], limit_m: f64) -> std::result::Result<Target, Reject> {
    if bytes.len() > MAX_MESSAGE {
        return Err(Reject::TooLong { bytes: bytes.len() });
    }
    let text = std::str::from_utf8(bytes).map_err(|_| Reject::NotText)?;
    let text = text.trim_end_matches(['\n', '\r']);
    let mut v = [0.0f64; 7];
    let mut fields = 0;
    for (index, field) in text.split(',').enumerate() {
        if index < 7 {
            let x: f64 = field
                .trim()
                .parse()
                .map_err(|_| Reject::NotANumber { index })?;
            if !x.is_finite() {
                return Err(Reject::NonFinite { index });
            }
            v[index] = x;
        }
        fields += 1;
    }
    if fields != 3 && fields != 7 {
        return Err(Reject::FieldCount { fields });
    }
    let p = Vector3::new(v[0], v[1], v[2]);
    let distance_m = p.norm();
    if distance_m > limit_m {
        return Err(Reject::OutOfReach {
            distance_m,
            limit_m,
        });
    }
    if fields == 3 {
        return Ok(Target::Position(p));
    }
    let q = Quaternion::new(v[6], v[3], v[4], v[5]);
    let norm = q.norm();
    if (norm - 1.0).abs() > QUATERNION_TOLERANCE {
        return Err(Reject::NotUnit { norm });
    }
    let r = UnitQuaternion::from_quaternion(q).to_rotation_matrix();
    Ok(Target::Pose(Pose::from_parts(Translation3::from(p), r)))
}

/// Counts of the run-time target messages.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TargetStats {
    /// Messages accepted (each set the target).
    pub accepted: u64,
    /// Messages ignored as bad.
    pub bad: u64,
    /// The newest bad message's reason and where it came from.
    pub last_bad: Option<(Channel, Reject)>,
}

/// Where a message came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    Udp,
    Stdin,
}

impl Channel {
    /// `"udp"` or `"stdin"`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Udp => "udp",
            Self::Stdin => "stdin",
        }
    }
}

/// What both channels share: the newest accepted target and the counts.
#[derive(Debug, Default)]
struct Inbox {
    latest: Option<Target>,
    stats: TargetStats,
}

impl Inbox {
    fn take(&mut self, channel: Channel, r: std::result::Result<Target, Reject>) {
        match r {
            Ok(t) => {
                self.latest = Some(t);
                self.stats.accepted += 1;
            }
            Err(e) => {
                self.stats.bad += 1;
                self.stats.last_bad = Some((channel, e));
            }
        }
    }
}

/// The reference of a `puj-ctl` run: the starting reference until the first good run-time
/// message, then the newest one. See the [module documentation](self).
pub struct LiveTarget {
    start: Box<dyn Reference + Send>,
    udp: Option<UdpSocket>,
    inbox: Arc<Mutex<Inbox>>,
    current: Option<Target>,
    limit_m: f64,
    buf: [u8; MAX_MESSAGE + 1],
}

impl std::fmt::Debug for LiveTarget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveTarget")
            .field("udp", &self.udp.as_ref().and_then(|s| s.local_addr().ok()))
            .field("current", &self.current)
            .field("limit_m", &self.limit_m)
            .finish()
    }
}

impl LiveTarget {
    /// Follows `start` until a run-time message arrives. `limit_m`: the largest accepted
    /// distance of a target position from the base origin (m).
    pub fn new(start: Box<dyn Reference + Send>, limit_m: f64) -> Self {
        Self {
            start,
            udp: None,
            inbox: Arc::default(),
            current: None,
            limit_m,
            buf: [0; MAX_MESSAGE + 1],
        }
    }

    /// The distance bound of an arm whose segments have rest lengths `lengths_m`: twice its
    /// length (a target farther away is a unit error, not a goal).
    pub fn reach_limit_m(lengths_m: &[f64]) -> f64 {
        2.0 * lengths_m.iter().sum::<f64>()
    }

    /// Listens for target datagrams on `127.0.0.1:port` (0: any free port; see
    /// [`LiveTarget::udp_port`]).
    pub fn listen_udp(&mut self, port: u16) -> Result<()> {
        let addr = SocketAddrV4::new(Ipv4Addr::LOCALHOST, port);
        let name = format!("target udp {addr}");
        let sock = UdpSocket::bind(addr).map_err(|e| Error::device(&name, e.to_string()))?;
        sock.set_nonblocking(true)
            .map_err(|e| Error::device(&name, e.to_string()))?;
        self.udp = Some(sock);
        Ok(())
    }

    /// The bound UDP port, if listening.
    pub fn udp_port(&self) -> Option<u16> {
        self.udp
            .as_ref()
            .and_then(|s| s.local_addr().ok())
            .map(|a| a.port())
    }

    /// Reads target lines from `input` (stdin) on a thread of its own until it ends. Blank
    /// lines and lines starting with `#` are skipped (not counted).
    pub fn read_lines(&mut self, input: impl BufRead + Send + 'static) -> Result<()> {
        let inbox = self.inbox.clone();
        let limit = self.limit_m;
        std::thread::Builder::new()
            .name("puj-ctl-stdin".into())
            .spawn(move || {
                let mut input = input;
                let mut line = Vec::with_capacity(MAX_MESSAGE + 1);
                loop {
                    line.clear();
                    match input.read_until(b'\n', &mut line) {
                        Ok(0) | Err(_) => return,
                        Ok(_) => {}
                    }
                    let trimmed = line.trim_ascii();
                    if trimmed.is_empty() || trimmed.starts_with(b"#") {
                        continue;
                    }
                    let r = parse(&line, limit);
                    lock(&inbox).take(Channel::Stdin, r);
                }
            })
            .map_err(|e| Error::device("stdin", e.to_string()))?;
        Ok(())
    }

    /// The counts so far.
    pub fn stats(&self) -> TargetStats {
        lock(&self.inbox).stats
    }

    /// The run-time target in force, if a message set one.
    pub fn current(&self) -> Option<&Target> {
        self.current.as_ref()
    }

    /// Takes the datagrams waiting on the socket (at most [`MAX_DATAGRAMS_PER_TICK`]) and the
    /// newest stdin target.
    fn poll(&mut self) {
        // `try_lock`: if the stdin thread holds the inbox, this tick keeps the old target.
        let Ok(mut inbox) = self.inbox.try_lock() else {
            return;
        };
        if let Some(sock) = &self.udp {
            for _ in 0..MAX_DATAGRAMS_PER_TICK {
                // A datagram longer than the buffer arrives cut to `MAX_MESSAGE + 1` bytes,
                // which `parse` rejects as too long.
                match sock.recv_from(&mut self.buf) {
                    Ok((n, _)) => inbox.take(Channel::Udp, parse(&self.buf[..n], self.limit_m)),
                    // Nothing waiting (`WouldBlock`), or ICMP errors and the like: nothing to
                    // read this tick.
                    Err(_) => break,
                }
            }
        }
        if let Some(t) = inbox.latest.take() {
            self.current = Some(t);
        }
    }
}

impl Reference for LiveTarget {
    fn at(&mut self, t_s: f64) -> puj_io::Result<(Target, Option<Vector6<f64>>)> {
        self.poll();
        match self.current {
            Some(t) => Ok((t, None)),
            None => self.start.at(t_s),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMIT: f64 = 1.2;

    #[test]
    fn positions_and_poses_parse() {
        let Ok(Target::Position(p)) = parse(b"0.05, -0.02,0.55\n", LIMIT) else {
            panic!("a position")
        };
        assert_eq!(p, Vector3::new(0.05, -0.02, 0.55));
        // A quarter turn about z: q = (0, 0, sin 45°, cos 45°), slightly off unit norm.
        let s = std::f64::consts::FRAC_1_SQRT_2 * 1.0005;
        let msg = format!("0,0,0.5,0,0,{s},{s}\r\n");
        let Ok(Target::Pose(pose)) = parse(msg.as_bytes(), LIMIT) else {
            panic!("a pose")
        };
        let x = pose.rotation * Vector3::x();
        assert!((x - Vector3::y()).norm() < 1e-12, "{x}");
        assert_eq!(pose.translation.vector, Vector3::new(0.0, 0.0, 0.5));
    }

    #[test]
    fn bad_messages_say_why() {
        let cases: [(&[u8], Reject); 8] = [
            (b"1,2", Reject::FieldCount { fields: 2 }),
            (b"0,0,0,0,0,0,1,9", Reject::FieldCount { fields: 8 }),
            (b"0.1,abc,0.5", Reject::NotANumber { index: 1 }),
            (b"0.1,,0.5", Reject::NotANumber { index: 1 }),
            (b"0.1,0,inf", Reject::NonFinite { index: 2 }),
            (b"0.1,0,NaN", Reject::NonFinite { index: 2 }),
            (b"\xff\xfe", Reject::NotText),
            (b"", Reject::NotANumber { index: 0 }),
        ];
        for (msg, want) in cases {
            assert_eq!(parse(msg, LIMIT), Err(want), "{msg:?}");
        }
        assert_eq!(
            parse(b"0,0,0.5,0,0,0,2", LIMIT),
            Err(Reject::NotUnit { norm: 2.0 })
        );
        // 550 mm given in millimetres.
        let Err(Reject::OutOfReach { distance_m, .. }) = parse(b"0,0,550", LIMIT) else {
            panic!("out of reach")
        };
        assert_eq!(distance_m, 550.0);
        let long = vec![b'1'; MAX_MESSAGE + 1];
        assert_eq!(
            parse(&long, LIMIT),
            Err(Reject::TooLong {
                bytes: MAX_MESSAGE + 1
            })
        );
        let e = Reject::NotANumber { index: 1 }.to_string();
        assert!(e.contains("field 1"), "{e}");
    }

    #[test]
    fn udp_messages_replace_the_start_target_and_bad_ones_are_counted() {
        let start = Vector3::new(0.0, 0.0, 0.6);
        let mut live = LiveTarget::new(Box::new(Target::Position(start)), LIMIT);
        live.listen_udp(0).unwrap();
        let port = live.udp_port().unwrap();
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let to = ("127.0.0.1", port);
        let (Target::Position(p), _) = live.at(0.0).unwrap() else {
            panic!()
        };
        assert_eq!(p, start, "the start target before any message");
        for m in [
            &b"0.01,0.02,0.5"[..],
            b"garbage",
            b"0.03,0.0,0.55\n",
            b"1,2",
        ] {
            tx.send_to(m, to).unwrap();
        }
        // Loopback delivery is immediate but not synchronous: poll until all four are in
        // (bounded).
        for _ in 0..1000 {
            let _ = live.at(0.1).unwrap();
            if live.stats().accepted + live.stats().bad == 4 {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        let s = live.stats();
        assert_eq!((s.accepted, s.bad), (2, 2));
        assert_eq!(
            s.last_bad,
            Some((Channel::Udp, Reject::FieldCount { fields: 2 }))
        );
        let (Target::Position(p), v) = live.at(0.2).unwrap() else {
            panic!()
        };
        assert_eq!(
            (p, v),
            (Vector3::new(0.03, 0.0, 0.55), None),
            "the newest good one"
        );
    }

    #[test]
    fn stdin_lines_skip_comments_and_count_bad_lines() {
        let mut live = LiveTarget::new(Box::new(Target::Position(Vector3::zeros())), LIMIT);
        let text = "# a planner\n\n0.02,0,0.5\nnope\n0,0,0.55,0,0,0,1\n";
        live.read_lines(std::io::Cursor::new(text.as_bytes().to_vec()))
            .unwrap();
        for _ in 0..1000 {
            let _ = live.at(0.0).unwrap();
            if live.stats().accepted == 2 {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        let s = live.stats();
        assert_eq!((s.accepted, s.bad), (2, 1));
        assert!(matches!(
            s.last_bad,
            Some((Channel::Stdin, Reject::NotANumber { index: 0 }))
        ));
        let (t, _) = live.at(1.0).unwrap();
        assert!(matches!(t, Target::Pose(_)), "the newest line, a pose");
    }
}
