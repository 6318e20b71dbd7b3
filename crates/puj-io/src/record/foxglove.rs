//! The standard channels: the run in Foxglove's well-known schemas, so that Foxglove (3D, Plot
//! and Log panels) and any generic MCAP reader decode it with no puj code.
//!
//! Every channel is derived from the tick and event records of the puj channels (one source of
//! truth): the recorder's writer thread and the live view ([`crate::live`]) encode the same
//! [`TickRecord`] and [`EventRecord`] with a [`StandardEncoder`].
//!
//! * [`TF_TOPIC`], `foxglove.FrameTransforms` (protobuf): `world → base`, `world → segment1..n`
//!   (the measured frames `S0..Sn`), `world → target` and, where the source knows them,
//!   `world → true_base`, `world → true_segment1..n`; every transform's parent is `world`, so
//!   each child equals the recorded frame;
//! * [`SCENE_TOPIC`], `foxglove.SceneUpdate` (protobuf): entity `arm`, a line strip through the
//!   frame origins (and one through the true frames), the target as a sphere;
//! * [`PRESSURES_TOPIC`], JSON with a JSON schema: the commanded and raw chamber pressures,
//!   the tip errors, the tip load the controller assumed and the safety state, for the Plot
//!   panel;
//! * [`LOG_TOPIC`], `foxglove.Log` (protobuf): one message per safety event.
//!
//! The protobuf schemas are embedded as the Foxglove SDK writes them (schema encoding
//! `protobuf`, the data a `FileDescriptorSet`).

use std::fmt::Write as _;

use foxglove::Encode;
use foxglove::schemas::{
    Color, FrameTransform, FrameTransforms, LinePrimitive, Log, Point3, Pose as FoxPose,
    Quaternion, SceneEntity, SceneUpdate, SpherePrimitive, Timestamp, Vector3,
    line_primitive::Type as LineType, log::Level,
};
use puj_core::Pose;

use super::codec::{decode_event, decode_tick, log_time_ns};
use super::{EventRecord, TickLayout, TickRecord};

/// Topic of the frame transforms.
pub const TF_TOPIC: &str = "/tf";
/// Topic of the arm drawn as a scene.
pub const SCENE_TOPIC: &str = "/puj/scene";
/// Topic of the pressures, tip errors, load estimate and safety state (JSON).
pub const PRESSURES_TOPIC: &str = "/puj/pressures";
/// Topic of the safety events as log messages.
pub const LOG_TOPIC: &str = "/puj/log";
/// Name of the JSON schema of [`PRESSURES_TOPIC`].
pub const PRESSURES_SCHEMA: &str = "puj.Pressures";
/// The root frame of the transforms.
pub const WORLD_FRAME: &str = "world";

/// Names of the safety states, by their number (as `SafetyState::name`).
pub const SAFETY_STATES: [&str; 4] = ["run", "hold", "stopped", "fault"];

/// One standard channel: its topic, schema and message encoding.
#[derive(Debug, Clone)]
pub struct StandardChannel {
    pub topic: &'static str,
    pub schema_name: String,
    pub schema_encoding: String,
    pub schema_data: Vec<u8>,
    pub message_encoding: String,
}

/// Index of a standard channel in [`standard_channels`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StandardTopic {
    Tf = 0,
    Scene = 1,
    Pressures = 2,
    Log = 3,
}

fn protobuf_channel<T: Encode>(topic: &'static str) -> StandardChannel {
    let schema = T::get_schema().expect("the well-known schemas have one");
    StandardChannel {
        topic,
        schema_name: schema.name,
        schema_encoding: schema.encoding,
        schema_data: schema.data.into_owned(),
        message_encoding: T::get_message_encoding(),
    }
}

/// The JSON schema of the pressure messages.
pub fn pressures_json_schema() -> String {
    let pressures =
        r#"{"type": "array", "items": {"type": ["number", "null"]}, "minItems": 4, "maxItems": 4}"#;
    format!(
        r#"{{"title": "{PRESSURES_SCHEMA}", "type": "object", "properties": {{
"tick": {{"type": "integer", "description": "index of the tick since the run started"}},
"time_s": {{"type": "number", "description": "s, tick start on the run's clock"}},
"segments": {{"type": "array", "description": "per segment, Pa [p1, p2, p3, p4]: written to the valves (command) and before the safety limits (command_raw, null where the controller did not run)",
  "items": {{"type": "object", "properties": {{"command": {pressures}, "command_raw": {pressures}}}}}}},
"position_error_m": {{"type": ["number", "null"], "description": "m, tip position error"}},
"orientation_error_rad": {{"type": ["number", "null"], "description": "rad, tip orientation error"}},
"load_kg": {{"type": ["number", "null"], "description": "kg, the tip load the controller assumed (controller.load_estimation_s); 0 where it is off or the controller did not run"}},
"safety_state": {{"type": "integer", "description": "0 run, 1 hold, 2 stopped (vented), 3 fault"}},
"safety": {{"type": "string", "enum": ["run", "hold", "stopped", "fault"]}},
"controller_ran": {{"type": "boolean"}}
}}}}"#
    )
}

/// The standard channels, in the order of [`StandardTopic`].
pub fn standard_channels() -> Vec<StandardChannel> {
    vec![
        protobuf_channel::<FrameTransforms>(TF_TOPIC),
        protobuf_channel::<SceneUpdate>(SCENE_TOPIC),
        StandardChannel {
            topic: PRESSURES_TOPIC,
            schema_name: PRESSURES_SCHEMA.into(),
            schema_encoding: "jsonschema".into(),
            schema_data: pressures_json_schema().into_bytes(),
            message_encoding: "json".into(),
        },
        protobuf_channel::<Log>(LOG_TOPIC),
    ]
}

/// The message timestamp of a run time (s): as the log time, ns clamped at 0.
fn timestamp(now_s: f64) -> Timestamp {
    let ns = log_time_ns(now_s);
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

fn pose(p: &Pose) -> (Vector3, Quaternion) {
    let t = p.translation.vector;
    let q = nalgebra::UnitQuaternion::from_rotation_matrix(&p.rotation);
    (
        Vector3 {
            x: t.x,
            y: t.y,
            z: t.z,
        },
        Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        },
    )
}

/// The child frame name of frame `i` (`base`, `segment1..n`) with `prefix`.
fn frame_name(prefix: &str, i: usize) -> String {
    if i == 0 {
        format!("{prefix}base")
    } else {
        format!("{prefix}segment{i}")
    }
}

fn point(p: &Pose) -> Point3 {
    let t = p.translation.vector;
    Point3 {
        x: t.x,
        y: t.y,
        z: t.z,
    }
}

fn line(frames: &[Pose], color: Color) -> LinePrimitive {
    LinePrimitive {
        r#type: LineType::LineStrip as i32,
        pose: Some(FoxPose {
            position: Some(Vector3::default()),
            orientation: Some(Quaternion {
                w: 1.0,
                ..Quaternion::default()
            }),
        }),
        thickness: 0.006,
        scale_invariant: false,
        points: frames.iter().map(point).collect(),
        color: Some(color),
        colors: Vec::new(),
        indices: Vec::new(),
    }
}

/// Appends `v` as JSON (null for a NaN or infinity; else the shortest text that reads back
/// as the same `f64`).
fn json_number(out: &mut String, v: f64) {
    if v.is_finite() {
        let _ = write!(out, "{v:?}");
    } else {
        out.push_str("null");
    }
}

fn json_pressures(out: &mut String, p: &[f64; 4]) {
    out.push('[');
    for (j, v) in p.iter().enumerate() {
        if j > 0 {
            out.push(',');
        }
        json_number(out, *v);
    }
    out.push(']');
}

/// Encodes tick and event records as the messages of the standard channels, into buffers it
/// reuses. Not for the loop's side: it allocates (the protobuf messages).
#[derive(Debug)]
pub struct StandardEncoder {
    frame_names: Vec<String>,
    true_frame_names: Vec<String>,
    json: String,
    buf: Vec<u8>,
}

impl StandardEncoder {
    /// An encoder for `n_segments` segments.
    pub fn new(n_segments: usize) -> Self {
        Self {
            frame_names: (0..=n_segments).map(|i| frame_name("", i)).collect(),
            true_frame_names: (0..=n_segments).map(|i| frame_name("true_", i)).collect(),
            json: String::with_capacity(1024),
            buf: Vec::with_capacity(4096),
        }
    }

    /// The messages of one tick: calls `out(topic, data)` for the transforms, the scene and the
    /// pressures, in this order.
    pub fn tick<E>(
        &mut self,
        rec: &TickRecord,
        mut out: impl FnMut(StandardTopic, &[u8]) -> Result<(), E>,
    ) -> Result<(), E> {
        let stamp = timestamp(rec.now_s);
        let transform = |parent: &str, child: &str, p: &Pose| {
            let (translation, rotation) = pose(p);
            FrameTransform {
                timestamp: Some(stamp),
                parent_frame_id: parent.to_owned(),
                child_frame_id: child.to_owned(),
                translation: Some(translation),
                rotation: Some(rotation),
            }
        };
        let frames = &rec.measurement.frames;
        let mut transforms: Vec<FrameTransform> = frames
            .iter()
            .zip(&self.frame_names)
            .map(|(p, name)| transform(WORLD_FRAME, name, p))
            .collect();
        transforms.push(transform(WORLD_FRAME, "target", &rec.target));
        if let Some(truth) = &rec.truth {
            transforms.extend(
                truth
                    .iter()
                    .zip(&self.true_frame_names)
                    .map(|(p, name)| transform(WORLD_FRAME, name, p)),
            );
        }
        self.buf.clear();
        FrameTransforms { transforms }
            .encode(&mut self.buf)
            .expect("a Vec grows");
        out(StandardTopic::Tf, &self.buf)?;

        let mut lines = vec![line(
            frames,
            Color {
                r: 0.1,
                g: 0.6,
                b: 1.0,
                a: 1.0,
            },
        )];
        if let Some(truth) = &rec.truth {
            lines.push(line(
                truth,
                Color {
                    r: 0.6,
                    g: 0.6,
                    b: 0.6,
                    a: 0.6,
                },
            ));
        }
        let (target_position, _) = pose(&rec.target);
        let scene = SceneUpdate {
            deletions: Vec::new(),
            entities: vec![SceneEntity {
                timestamp: Some(stamp),
                frame_id: WORLD_FRAME.into(),
                id: "arm".into(),
                lines,
                spheres: vec![SpherePrimitive {
                    pose: Some(FoxPose {
                        position: Some(target_position),
                        orientation: Some(Quaternion {
                            w: 1.0,
                            ..Quaternion::default()
                        }),
                    }),
                    size: Some(Vector3 {
                        x: 0.02,
                        y: 0.02,
                        z: 0.02,
                    }),
                    color: Some(Color {
                        r: 1.0,
                        g: 0.3,
                        b: 0.1,
                        a: 1.0,
                    }),
                }],
                ..SceneEntity::default()
            }],
        };
        self.buf.clear();
        scene.encode(&mut self.buf).expect("a Vec grows");
        out(StandardTopic::Scene, &self.buf)?;

        let j = &mut self.json;
        j.clear();
        let _ = write!(j, "{{\"tick\":{},\"time_s\":", rec.tick);
        json_number(j, rec.now_s);
        j.push_str(",\"segments\":[");
        for (i, (command, raw)) in rec.command.iter().zip(&rec.command_raw).enumerate() {
            if i > 0 {
                j.push(',');
            }
            j.push_str("{\"command\":");
            json_pressures(j, command);
            j.push_str(",\"command_raw\":");
            json_pressures(j, raw);
            j.push('}');
        }
        j.push(']');
        j.push_str(",\"position_error_m\":");
        json_number(j, rec.step.position_error_m);
        j.push_str(",\"orientation_error_rad\":");
        json_number(j, rec.step.orientation_error_rad);
        j.push_str(",\"load_kg\":");
        json_number(j, rec.step.load_kg);
        let state = rec.safety_state;
        let name = SAFETY_STATES
            .get(state as usize)
            .copied()
            .unwrap_or("unknown");
        let _ = write!(
            j,
            ",\"safety_state\":{state},\"safety\":\"{name}\",\"controller_ran\":{}}}",
            rec.controller_ran
        );
        out(StandardTopic::Pressures, self.json.as_bytes())
    }

    /// The log message of one event.
    pub fn event(&mut self, ev: &EventRecord) -> &[u8] {
        let name = |s: u8| SAFETY_STATES.get(s as usize).copied().unwrap_or("unknown");
        let level = match ev.to {
            0 | 2 => Level::Info,
            1 => Level::Warning,
            _ => Level::Error,
        };
        let log = Log {
            timestamp: Some(timestamp(ev.now_s)),
            level: level as i32,
            message: format!(
                "{} -> {} at tick {}: {}",
                name(ev.from),
                name(ev.to),
                ev.tick,
                ev.cause
            ),
            name: "puj.safety".into(),
            file: String::new(),
            line: 0,
        };
        self.buf.clear();
        log.encode(&mut self.buf).expect("a Vec grows");
        &self.buf
    }
}

/// The standard channels of a recording file: written by the recorder's writer thread beside
/// each puj message, from that message's bytes (decoded as the readers decode them).
pub(super) struct StandardMcap {
    channels: [u16; 4],
    sequences: [u32; 4],
    encoder: StandardEncoder,
    layout: TickLayout,
    tick: TickRecord,
}

impl StandardMcap {
    /// Adds the schemas and channels to `writer`.
    pub(super) fn add<W: std::io::Write + std::io::Seek>(
        writer: &mut mcap::Writer<W>,
        layout: &TickLayout,
    ) -> mcap::McapResult<Self> {
        let mut channels = [0; 4];
        for (id, c) in channels.iter_mut().zip(standard_channels()) {
            let schema = writer.add_schema(&c.schema_name, &c.schema_encoding, &c.schema_data)?;
            *id = writer.add_channel(
                schema,
                c.topic,
                &c.message_encoding,
                &std::collections::BTreeMap::new(),
            )?;
        }
        Ok(Self {
            channels,
            sequences: [0; 4],
            encoder: StandardEncoder::new(layout.n_segments),
            layout: layout.clone(),
            tick: TickRecord::new(layout.n_segments, layout.truth),
        })
    }

    /// Writes the standard messages of one puj tick (`event` false) or event message.
    pub(super) fn write<W: std::io::Write + std::io::Seek>(
        &mut self,
        writer: &mut mcap::Writer<W>,
        event: bool,
        data: &[u8],
        log_time: u64,
    ) -> std::result::Result<(), String> {
        let Self {
            channels,
            sequences,
            encoder,
            layout,
            tick,
        } = self;
        let mut put = |topic: StandardTopic, message: &[u8]| {
            let i = topic as usize;
            let header = mcap::records::MessageHeader {
                channel_id: channels[i],
                sequence: sequences[i],
                log_time,
                publish_time: log_time,
            };
            sequences[i] = sequences[i].wrapping_add(1);
            writer
                .write_to_known_channel(&header, message)
                .map_err(|e| e.to_string())
        };
        if event {
            let ev = decode_event(data)?;
            put(StandardTopic::Log, encoder.event(&ev))
        } else {
            decode_tick(layout, data, tick);
            encoder.tick(tick, put)
        }
    }
}
