//! The fixed little-endian layout of the tick message and the JSON that describes it (the
//! schemas' data; `docs/recording.md` has the table).

use serde::Serialize;

use super::{EVENT_SCHEMA, LAYOUT_VERSION, TICK_SCHEMA};

/// One field of the tick layout.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Field {
    /// Field name (as in [`TickRecord`](crate::runner::TickRecord), flattened).
    pub name: &'static str,
    /// numpy dtype string: `<f8`, `<u8`, `<u4` or `u1`.
    pub dtype: &'static str,
    /// Array shape (empty for a scalar).
    pub shape: Vec<usize>,
    /// Byte offset in the message.
    pub offset: usize,
    /// Unit or meaning of the values.
    pub unit: &'static str,
}

/// The fixed little-endian layout of a tick message for `n` segments: the fields in order,
/// packed without gaps (every `<f8`/`<u8` lies on an 8-byte boundary), padded with zeros to a
/// multiple of 8 bytes.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct TickLayout {
    /// Schema name ([`TICK_SCHEMA`]).
    pub name: &'static str,
    /// The layout version: [`LAYOUT_VERSION`]; 2 for a file written before the tick recorded
    /// the load estimate (no `load_kg`), 1 for one written before the estimate stage (no
    /// `q_hat`, six stage times, no `load_kg`).
    pub version: u32,
    /// Number of segments `n`.
    pub n_segments: usize,
    /// Whether the `truth` field is present.
    pub truth: bool,
    /// Length of the `q_hat` field: the controller model's configuration (4n for PUJ, 3n for
    /// the PCC baseline); `None` in version 1, which has no `q_hat`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub q_hat_len: Option<usize>,
    /// Always `"little"`.
    pub byte_order: &'static str,
    /// Message size in bytes.
    pub size: usize,
    /// The fields in byte order.
    pub fields: Vec<Field>,
}

impl TickLayout {
    /// The layout ([`LAYOUT_VERSION`]) for `n_segments` segments, with or without true frames,
    /// with an estimate `q_hat` of `q_hat_len` values.
    pub fn new(n_segments: usize, truth: bool, q_hat_len: usize) -> Self {
        Self::build(LAYOUT_VERSION, n_segments, truth, Some(q_hat_len))
    }

    /// The layout of version 1 (before the estimate stage): no `q_hat`, the stage times of
    /// read, check, update, limit, write and record, no `load_kg`. Read, never written.
    pub fn version_1(n_segments: usize, truth: bool) -> Self {
        Self::build(1, n_segments, truth, None)
    }

    /// The layout of version 2 (before the load estimate was recorded): that of
    /// [`TickLayout::new`] without `load_kg`. Read, never written.
    pub fn version_2(n_segments: usize, truth: bool, q_hat_len: usize) -> Self {
        Self::build(2, n_segments, truth, Some(q_hat_len))
    }

    /// Whether a message of this layout has `load_kg` (version 3 on).
    pub fn has_load_kg(&self) -> bool {
        self.version >= 3
    }

    /// Stage times in a message of this layout: 6 in version 1, else 7.
    pub fn stage_count(&self) -> usize {
        if self.q_hat_len.is_some() { 7 } else { 6 }
    }

    fn build(version: u32, n_segments: usize, truth: bool, q_hat_len: Option<usize>) -> Self {
        let n = n_segments;
        let mut fields = Vec::new();
        let mut offset = 0;
        let mut add = |name, dtype: &'static str, shape: Vec<usize>, unit| {
            let item = match dtype {
                "<f8" | "<u8" => 8,
                "<u4" => 4,
                _ => 1,
            };
            let size = item * shape.iter().product::<usize>();
            fields.push(Field {
                name,
                dtype,
                shape,
                offset,
                unit,
            });
            offset += size;
        };
        let pose = "rows 0..2 of the 4x4 homogeneous matrix [R | t] (t in m)";
        let flag = "0 or 1";
        add("version", "<u4", vec![], "layout version");
        add("n_segments", "<u4", vec![], "n");
        add("tick", "<u8", vec![], "index since the run started");
        add("now_s", "<f8", vec![], "s, tick start on the run's clock");
        add(
            "dt_s",
            "<f8",
            vec![],
            "s, measured period handed to the controller",
        );
        add(
            "lateness_s",
            "<f8",
            vec![],
            "s, now_s minus the tick's deadline",
        );
        add("stamp_s", "<f8", vec![], "s, local monotonic receive time");
        add(
            "device_stamp_s",
            "<f8",
            vec![],
            "s, device clock; NaN when absent",
        );
        add("seq", "<u8", vec![], "measurement sequence number");
        add("frames", "<f8", vec![n + 1, 3, 4], pose);
        add("target", "<f8", vec![3, 4], pose);
        add(
            "target_velocity",
            "<f8",
            vec![6],
            "[v; w] m/s, rad/s; NaN when absent",
        );
        add(
            "command_raw",
            "<f8",
            vec![n, 4],
            "Pa, before the safety limits",
        );
        add("command", "<f8", vec![n, 4], "Pa, written to the sink");
        add("position_error_m", "<f8", vec![], "m");
        add("orientation_error_rad", "<f8", vec![], "rad");
        add("damping", "<f8", vec![], "damping lambda of the solve");
        if version >= 3 {
            add(
                "load_kg",
                "<f8",
                vec![],
                "kg, the tip load the controller assumed (controller.load_estimation_s); 0 \
                 where it is off or the controller did not run",
            );
        }
        if let Some(q) = q_hat_len {
            add(
                "q_hat",
                "<f8",
                vec![q],
                "the controller model's estimate: n x (d1, theta1, theta2, d2) m, rad (PUJ, 4n) \
                 or n x (phi, psi, l) rad, rad, m (PCC, 3n); NaN where it did not run",
            );
        }
        if truth {
            add("truth", "<f8", vec![n + 1, 3, 4], pose);
        }
        if q_hat_len.is_some() {
            add(
                "timings_ns",
                "<u4",
                vec![7],
                "ns: read, check, estimate, update, limit, write, record",
            );
        } else {
            add(
                "timings_ns",
                "<u4",
                vec![6],
                "ns: read, check, update, limit, write, record",
            );
        }
        add(
            "safety_state",
            "u1",
            vec![],
            "0 run, 1 hold, 2 vented, 3 fault",
        );
        add("fresh", "u1", vec![], flag);
        add("target_is_pose", "u1", vec![], flag);
        add("has_target_velocity", "u1", vec![], flag);
        add("controller_ran", "u1", vec![], flag);
        add("has_device_stamp", "u1", vec![], flag);
        add("pressure_limited", "u1", vec![], flag);
        add("rate_limited", "u1", vec![], flag);
        add("has_truth", "u1", vec![], flag);
        add("valid", "u1", vec![n + 1], "per frame, 0 or 1");
        let size = offset.div_ceil(8) * 8;
        Self {
            name: TICK_SCHEMA,
            version,
            n_segments: n,
            truth,
            q_hat_len,
            byte_order: "little",
            size,
            fields,
        }
    }

    /// The layout as JSON (the tick schema's data).
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a layout always serializes")
    }
}

/// The event layout as JSON (the event schema's data).
pub(super) fn event_layout_json() -> String {
    serde_json::json!({
        "name": EVENT_SCHEMA,
        "version": LAYOUT_VERSION,
        "byte_order": "little",
        "size": "28 + cause_len",
        "fields": [
            {"name": "version", "dtype": "<u4", "shape": [], "offset": 0, "unit": "layout version"},
            {"name": "from", "dtype": "u1", "shape": [], "offset": 4, "unit": "safety state"},
            {"name": "to", "dtype": "u1", "shape": [], "offset": 5, "unit": "safety state"},
            {"name": "reserved", "dtype": "<u2", "shape": [], "offset": 6, "unit": "0"},
            {"name": "tick", "dtype": "<u8", "shape": [], "offset": 8, "unit": "tick index"},
            {"name": "now_s", "dtype": "<f8", "shape": [], "offset": 16, "unit": "s"},
            {"name": "cause_len", "dtype": "<u4", "shape": [], "offset": 24, "unit": "bytes"},
            {"name": "cause", "dtype": "utf-8", "shape": ["cause_len"], "offset": 28, "unit": "text"}
        ]
    })
    .to_string()
}
