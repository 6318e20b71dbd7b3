//! `[mocap]`: where the segment-end frames come from.
//!
//! ```toml
//! [mocap]
//! backend = "natnet"                 # "natnet" | "motioncapture" | "none"
//! server = "192.168.0.106"           # the Motive PC
//! local = "192.168.0.100"            # this machine's address on the capture network
//! command_port = 1510
//! data_port = 1511
//! multicast = true
//! multicast_group = "239.255.42.99"
//! bodies = ["base", "seg1", "seg2", 4, 5]   # one per frame, base first: name or streaming id
//! stale_after_s = 0.1
//! # where each rigid body's pivot sits in its segment-end frame (one per body, or none)
//! offsets = [{ translation_m = [0.0, 0.0, 0.01] }, ...]
//! # the mocap world expressed in the arm's base frame (world → base)
//! registration = { translation_m = [0.0, 0.0, 0.0], rotation_xyzw = [0.0, 0.0, 0.0, 1.0] }
//! ```
//!
//! With `backend = "motioncapture"` (libmotioncapture, a Python driver) the system is named by
//! `kind` and `hostname` instead of the NatNet addresses, and bodies are names:
//!
//! ```toml
//! [mocap]
//! backend = "motioncapture"
//! kind = "vicon"                     # one of MOTIONCAPTURE_KINDS
//! hostname = "192.168.0.20"          # required except for kind = "mock"
//! options = { port = "22222" }       # further string options of that kind
//! bodies = ["base", "seg1", "seg2", "seg3", "seg4"]
//! ```
//!
//! Validated on load (errors name the key: `mocap.bodies[2]`, `mocap.stale_after_s`, …).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// The kinds of system libmotioncapture 1.1 connects to (`mocap.kind`).
pub const MOTIONCAPTURE_KINDS: [&str; 9] = [
    "vicon",
    "qualisys",
    "vrpn",
    "optitrack",
    "optitrack_closed_source",
    "nokov",
    "motionanalysis",
    "fzmotion",
    "mock",
];

/// Longest `mocap.stale_after_s` (s): a source silent for a minute has failed.
pub const MAX_STALE_AFTER_S: f64 = 60.0;

/// Which motion-capture backend feeds the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MocapBackend {
    /// No motion capture (simulation, replay).
    #[default]
    None,
    /// OptiTrack Motive over NatNet (Rust client).
    Natnet,
    /// libmotioncapture (Python; Vicon, Qualisys, VRPN, …).
    Motioncapture,
}

/// A rigid body: its streaming id or its name in the model definitions.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum BodyRef {
    Id(i32),
    Name(String),
}

/// A rigid transform: translation (m) and unit quaternion `[x, y, z, w]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TransformConfig {
    pub translation_m: [f64; 3],
    pub rotation_xyzw: [f64; 4],
}

impl Default for TransformConfig {
    fn default() -> Self {
        Self {
            translation_m: [0.0; 3],
            rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
        }
    }
}

impl TransformConfig {
    fn validate(&self, key: &str) -> Result<(), String> {
        for (i, v) in self.translation_m.iter().enumerate() {
            if !v.is_finite() {
                return Err(format!("{key}.translation_m[{i}] = {v} must be finite"));
            }
        }
        let q = self.rotation_xyzw;
        let norm = q.iter().map(|x| x * x).sum::<f64>().sqrt();
        if !norm.is_finite() || (norm - 1.0).abs() > 1e-6 {
            return Err(format!(
                "{key}.rotation_xyzw = {q:?} must be a unit quaternion (norm {norm})"
            ));
        }
        Ok(())
    }
}

/// `[mocap]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "MocapToml")]
pub struct MocapConfig {
    pub backend: MocapBackend,
    /// The server's IPv4 address.
    pub server: String,
    /// The local interface address (multicast is joined on it).
    pub local: String,
    pub command_port: u16,
    pub data_port: u16,
    pub multicast: bool,
    pub multicast_group: String,
    /// One rigid body per frame, base first (n + 1 for an n-segment arm).
    pub bodies: Vec<BodyRef>,
    /// Per body, the pose of its pivot in its segment-end frame; empty = all identity.
    pub offsets: Vec<TransformConfig>,
    /// The mocap world in the arm's base frame (world → base).
    pub registration: TransformConfig,
    /// A run stops with a timeout when no frame arrived for this long (s); the
    /// libmotioncapture backend marks every frame invalid instead.
    pub stale_after_s: f64,
    /// libmotioncapture's system kind (`backend = "motioncapture"`), one of
    /// [`MOTIONCAPTURE_KINDS`].
    pub kind: String,
    /// The system's host for libmotioncapture (name or address, optionally `:port`).
    pub hostname: String,
    /// Further libmotioncapture options of the kind, as strings (e.g. `port`, `rigid_bodies`).
    pub options: BTreeMap<String, String>,
}

impl Default for MocapConfig {
    fn default() -> Self {
        Self {
            backend: MocapBackend::None,
            server: "127.0.0.1".into(),
            local: "127.0.0.1".into(),
            command_port: 1510,
            data_port: 1511,
            multicast: true,
            multicast_group: "239.255.42.99".into(),
            bodies: Vec::new(),
            offsets: Vec::new(),
            registration: TransformConfig::default(),
            stale_after_s: 0.1,
            kind: String::new(),
            hostname: String::new(),
            options: BTreeMap::new(),
        }
    }
}

/// The unvalidated shape of `[mocap]`, checked by `TryFrom`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields, default)]
struct MocapToml {
    backend: MocapBackend,
    server: String,
    local: String,
    command_port: u16,
    data_port: u16,
    multicast: bool,
    multicast_group: String,
    bodies: Vec<BodyRef>,
    offsets: Vec<TransformConfig>,
    registration: TransformConfig,
    stale_after_s: f64,
    kind: String,
    hostname: String,
    options: BTreeMap<String, String>,
}

impl Default for MocapToml {
    fn default() -> Self {
        let d = MocapConfig::default();
        Self {
            backend: d.backend,
            server: d.server,
            local: d.local,
            command_port: d.command_port,
            data_port: d.data_port,
            multicast: d.multicast,
            multicast_group: d.multicast_group,
            bodies: d.bodies,
            offsets: d.offsets,
            registration: d.registration,
            stale_after_s: d.stale_after_s,
            kind: d.kind,
            hostname: d.hostname,
            options: d.options,
        }
    }
}

impl TryFrom<MocapToml> for MocapConfig {
    type Error = String;
    fn try_from(t: MocapToml) -> Result<Self, String> {
        let c = MocapConfig {
            backend: t.backend,
            server: t.server,
            local: t.local,
            command_port: t.command_port,
            data_port: t.data_port,
            multicast: t.multicast,
            multicast_group: t.multicast_group,
            bodies: t.bodies,
            offsets: t.offsets,
            registration: t.registration,
            stale_after_s: t.stale_after_s,
            kind: t.kind,
            hostname: t.hostname,
            options: t.options,
        };
        c.validate()?;
        Ok(c)
    }
}

fn ipv4(key: &str, v: &str) -> Result<std::net::Ipv4Addr, String> {
    v.parse()
        .map_err(|_| format!("mocap.{key} = {v:?} must be an IPv4 address"))
}

impl MocapConfig {
    /// Checks every key; the message names the offending one.
    pub fn validate(&self) -> Result<(), String> {
        ipv4("server", &self.server)?;
        ipv4("local", &self.local)?;
        let g = ipv4("multicast_group", &self.multicast_group)?;
        if self.multicast && !g.is_multicast() {
            return Err(format!(
                "mocap.multicast_group = {g} is not a multicast address (224.0.0.0/4)"
            ));
        }
        for (key, p) in [
            ("command_port", self.command_port),
            ("data_port", self.data_port),
        ] {
            if p == 0 {
                return Err(format!("mocap.{key} = 0 must be a port in [1, 65535]"));
            }
        }
        if !(self.stale_after_s.is_finite()
            && self.stale_after_s > 0.0
            && self.stale_after_s <= MAX_STALE_AFTER_S)
        {
            return Err(format!(
                "mocap.stale_after_s = {} must be a finite number in (0, {MAX_STALE_AFTER_S}] s",
                self.stale_after_s
            ));
        }
        for (i, b) in self.bodies.iter().enumerate() {
            match b {
                BodyRef::Name(n) if n.is_empty() => {
                    return Err(format!("mocap.bodies[{i}] is an empty name"));
                }
                BodyRef::Id(id) if *id < 0 => {
                    return Err(format!("mocap.bodies[{i}] = {id} must be an id >= 0"));
                }
                _ => {}
            }
        }
        if self.backend != MocapBackend::None && self.bodies.len() < 2 {
            return Err(format!(
                "mocap.bodies has {} entries; a backend needs one per frame, base first (>= 2)",
                self.bodies.len()
            ));
        }
        if !self.offsets.is_empty() && self.offsets.len() != self.bodies.len() {
            return Err(format!(
                "mocap.offsets has {} entries but mocap.bodies has {}",
                self.offsets.len(),
                self.bodies.len()
            ));
        }
        for (i, o) in self.offsets.iter().enumerate() {
            o.validate(&format!("mocap.offsets[{i}]"))?;
        }
        self.registration.validate("mocap.registration")?;
        self.validate_motioncapture()
    }

    /// The libmotioncapture keys: `kind`, `hostname`, `options`, and bodies by name.
    fn validate_motioncapture(&self) -> Result<(), String> {
        for k in self.options.keys() {
            if k.is_empty() {
                return Err("mocap.options has an empty key".into());
            }
            if k == "hostname" {
                return Err("mocap.options.hostname: set mocap.hostname instead".into());
            }
        }
        if !self.kind.is_empty() && !MOTIONCAPTURE_KINDS.contains(&self.kind.as_str()) {
            return Err(format!(
                "mocap.kind = {:?} is not a libmotioncapture kind (one of {MOTIONCAPTURE_KINDS:?})",
                self.kind
            ));
        }
        if self.backend != MocapBackend::Motioncapture {
            return Ok(());
        }
        if self.kind.is_empty() {
            return Err(format!(
                "mocap.kind is required for backend = \"motioncapture\" (one of {MOTIONCAPTURE_KINDS:?})"
            ));
        }
        if self.kind != "mock" && self.hostname.trim().is_empty() {
            return Err(format!(
                "mocap.hostname is required for backend = \"motioncapture\" with kind = {:?}",
                self.kind
            ));
        }
        for (i, b) in self.bodies.iter().enumerate() {
            if let BodyRef::Id(id) = b {
                return Err(format!(
                    "mocap.bodies[{i}] = {id}: libmotioncapture names its bodies; give the name"
                ));
            }
        }
        Ok(())
    }
}

impl super::section::Section for MocapConfig {
    /// The keys are checked when the section is parsed; here only what needs the arm: one
    /// body per frame (n + 1) when bodies are given.
    fn validate(&self, ctx: &super::section::ValidationContext) -> crate::error::Result<()> {
        let segments = ctx.segments;
        self.validate().map_err(crate::error::Error::Config)?;
        if !self.bodies.is_empty() && self.bodies.len() != segments + 1 {
            return Err(crate::error::Error::Config(format!(
                "mocap.bodies has {} entries; the arm has {} frames (arm.segments + 1, base first)",
                self.bodies.len(),
                segments + 1
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<MocapConfig, String> {
        #[derive(Deserialize)]
        struct Wrap {
            mocap: MocapConfig,
        }
        toml::from_str::<Wrap>(text)
            .map(|w| w.mocap)
            .map_err(|e| e.to_string())
    }

    #[test]
    fn full_section_parses() {
        let c = parse(
            r#"[mocap]
backend = "natnet"
server = "10.0.0.2"
local = "10.0.0.5"
multicast = false
bodies = ["base", 3, "tip"]
offsets = [{}, { translation_m = [0.0, 0.0, 0.01] }, { rotation_xyzw = [0.0, 0.0, 1.0, 0.0] }]
stale_after_s = 0.05
"#,
        )
        .unwrap();
        assert_eq!(c.backend, MocapBackend::Natnet);
        assert_eq!(c.bodies[1], BodyRef::Id(3));
        assert_eq!(c.bodies[2], BodyRef::Name("tip".into()));
        assert_eq!(c.offsets[1].translation_m, [0.0, 0.0, 0.01]);
        assert_eq!(c.command_port, 1510);
    }

    #[test]
    fn motioncapture_section_parses() {
        let c = parse(
            r#"[mocap]
backend = "motioncapture"
kind = "qualisys"
hostname = "10.0.0.7"
options = { port = "22223", enable_pointcloud = "false" }
bodies = ["base", "tip"]
"#,
        )
        .unwrap();
        assert_eq!(c.backend, MocapBackend::Motioncapture);
        assert_eq!(c.kind, "qualisys");
        assert_eq!(c.hostname, "10.0.0.7");
        assert_eq!(c.options["port"], "22223");
        assert_eq!(c.options.len(), 2);
        // A mock system needs no host.
        parse("[mocap]\nbackend = \"motioncapture\"\nkind = \"mock\"\nbodies = [\"a\", \"b\"]\n")
            .unwrap();
    }

    #[test]
    fn errors_name_the_key() {
        let cases = [
            ("backend = \"vicon\"", "backend"),
            ("bogus = 1", "bogus"),
            ("stale_after_s = -1.0", "mocap.stale_after_s"),
            ("server = \"motive.local\"", "mocap.server"),
            ("multicast_group = \"10.0.0.1\"", "mocap.multicast_group"),
            ("backend = \"natnet\"\nbodies = [1]", "mocap.bodies"),
            ("bodies = [1, \"\"]", "mocap.bodies[1]"),
            ("bodies = [1, 2]\noffsets = [{}]", "mocap.offsets"),
            (
                "bodies = [1, 2]\noffsets = [{}, { rotation_xyzw = [0.0, 0.0, 0.0, 2.0] }]",
                "mocap.offsets[1].rotation_xyzw",
            ),
            (
                "registration = { translation_m = [0.0, nan, 0.0] }",
                "mocap.registration.translation_m[1]",
            ),
            ("data_port = 0", "mocap.data_port"),
            ("kind = \"vicom\"", "mocap.kind"),
            (
                "backend = \"motioncapture\"\nbodies = [\"a\", \"b\"]",
                "mocap.kind",
            ),
            (
                "backend = \"motioncapture\"\nkind = \"vicon\"\nbodies = [\"a\", \"b\"]",
                "mocap.hostname",
            ),
            (
                "backend = \"motioncapture\"\nkind = \"mock\"\nbodies = [\"a\", 7]",
                "mocap.bodies[1]",
            ),
            ("options = { hostname = \"x\" }", "mocap.options.hostname"),
            ("options = { port = 22222 }", "options"),
        ];
        for (body, key) in cases {
            let e = parse(&format!("[mocap]\n{body}\n")).unwrap_err();
            assert!(e.contains(key), "{body}: {e}");
        }
    }
}
