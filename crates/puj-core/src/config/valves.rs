//! `[valves]`: which valve driver commands the chambers, how chamber pressures become device
//! units, and the device's address. The drivers live in `puj-io` (`docs/valves.md`).
//!
//! ```toml
//! [valves]
//! backend = "modbus_tcp"           # or "serial", "none"
//! channels = [[0, 1, 2, 3], [4, 5, 6, 7]]   # device output of (segment, chamber p1..p4)
//! timeout_s = 0.05                 # per request (Modbus) or acknowledgement (serial)
//!
//! [valves.scaling]                 # device = round(pa · scale + offset), clamped
//! scale = 0.01                     # mbar per Pa
//! device_max = 6000                # 6 bar regulators
//!
//! [valves.modbus]
//! address = "192.168.0.10"
//! preset = "festo_cpx_vppm"        # a register map of configs/valves/, or an inline [valves.modbus.map]
//! ```
//!
//! Register maps are data: the shipped presets (`configs/valves/*.toml`) are compiled in and
//! parsed like an inline `[valves.modbus.map]`.

use serde::{Deserialize, Serialize};

use super::section::{Section, ValidationContext, pressure_limit};
use crate::error::{Error, Result};

/// Which driver commands the valves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ValveBackend {
    /// Modbus TCP (a valve terminal); `[valves.modbus]`.
    ModbusTcp,
    /// puj's serial frame to a microcontroller (`docs/serial-protocol.md`); `[valves.serial]`.
    Serial,
    /// No valves (simulation, dry runs).
    #[default]
    None,
}

impl ValveBackend {
    /// The name used in config files.
    pub fn name(self) -> &'static str {
        match self {
            Self::ModbusTcp => "modbus_tcp",
            Self::Serial => "serial",
            Self::None => "none",
        }
    }
}

/// Pa → device units: `round(pa · scale + offset)`, clamped to `[device_min, device_max]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ValveScaling {
    /// Device units per Pa (mbar: 0.01).
    pub scale: f64,
    /// Device units at 0 Pa gauge.
    pub offset: f64,
    /// Smallest value the device accepts (device units).
    pub device_min: u16,
    /// Largest value the device accepts (device units).
    pub device_max: u16,
}

impl Default for ValveScaling {
    fn default() -> Self {
        Self {
            scale: 0.01,
            offset: 0.0,
            device_min: 0,
            device_max: 10_000,
        }
    }
}

impl ValveScaling {
    /// Device value of a gauge pressure `pa` (Pa; finite). Rounds half away from zero, clamps.
    pub fn to_device(&self, pa: f64) -> u16 {
        let v = (pa * self.scale + self.offset).round();
        v.clamp(f64::from(self.device_min), f64::from(self.device_max)) as u16
    }

    /// Gauge pressure (Pa) of a device value.
    pub fn to_pa(&self, value: u16) -> f64 {
        (f64::from(value) - self.offset) / self.scale
    }
}

/// Slot-structured terminals (a Festo VTEM): per slot a control word and set-points.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlotMap {
    /// Number of slots.
    pub count: u16,
    /// Registers per slot, in the output block and in the read-back block.
    pub stride: u16,
    /// Offset of the control word inside a slot's output registers.
    pub control_offset: u16,
    /// Offsets of the set-points inside a slot's output registers (one channel each).
    pub setpoint_offsets: Vec<u16>,
    /// The app id selecting pressure regulation, written into every control word.
    pub app_id: u16,
    /// Bit position of the app id in the control word.
    pub app_id_shift: u8,
    /// Control-word bits that activate a slot (written while the terminal is in use).
    pub enable_mask: u16,
    /// Control-word bits that acknowledge a slot's error (written for one cycle).
    pub acknowledge_mask: u16,
    /// Offset of the status word inside a slot's read-back registers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub status_offset: Option<u16>,
    /// Status-word bits that mean "error, acknowledge me".
    #[serde(default)]
    pub status_error_mask: u16,
    /// Offsets of the actual pressures inside a slot's read-back registers (one per set-point).
    #[serde(default)]
    pub actual_offsets: Vec<u16>,
}

/// Where the set-points (and read-back values) of a Modbus device sit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RegisterMap {
    /// What the map is for.
    #[serde(default)]
    pub description: String,
    /// First holding register of the output block (protocol address, 0-based).
    pub setpoint_start: u16,
    /// Holding registers in the output block, written with one FC16 request per tick (1..=123).
    pub register_count: u16,
    /// First input register of the read-back block (FC4); none: no read-back.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actual_start: Option<u16>,
    /// Input registers read back (1..=125); default `register_count`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actual_count: Option<u16>,
    /// Slot structure (control words); none: channel `c` is register `setpoint_start + c`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slots: Option<SlotMap>,
}

/// The register maps shipped in `configs/valves/`, by name.
pub const REGISTER_MAP_PRESETS: [(&str, &str); 3] = [
    (
        "festo_cpx_vppm",
        include_str!("../../../../configs/valves/festo_cpx_vppm.toml"),
    ),
    (
        "festo_vtem",
        include_str!("../../../../configs/valves/festo_vtem.toml"),
    ),
    (
        "generic",
        include_str!("../../../../configs/valves/generic.toml"),
    ),
];

impl RegisterMap {
    /// Parses and checks a register map (the text of a `configs/valves/` file).
    pub fn from_toml(text: &str) -> Result<Self> {
        let m: RegisterMap = toml::from_str(text).map_err(|e| Error::Config(e.to_string()))?;
        m.validate("map")?;
        Ok(m)
    }

    /// A shipped preset by name (`"festo_cpx_vppm"`, `"festo_vtem"`, `"generic"`).
    pub fn preset(name: &str) -> Result<Self> {
        let text = REGISTER_MAP_PRESETS
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, t)| *t)
            .ok_or_else(|| Error::UnknownName {
                argument: "valves.modbus.preset",
                value: name.to_owned(),
                expected: "\"festo_cpx_vppm\", \"festo_vtem\", \"generic\"",
            })?;
        Self::from_toml(text).map_err(|e| match e {
            Error::Config(m) => Error::Config(format!("preset {name:?}: {m}")),
            e => e,
        })
    }

    /// Set-point channels the map offers.
    pub fn channel_count(&self) -> usize {
        match &self.slots {
            Some(s) => usize::from(s.count) * s.setpoint_offsets.len(),
            None => usize::from(self.register_count),
        }
    }

    /// Offset of channel `c`'s set-point inside the output block.
    pub fn setpoint_offset(&self, c: usize) -> usize {
        match &self.slots {
            Some(s) => {
                let k = s.setpoint_offsets.len();
                (c / k) * usize::from(s.stride) + usize::from(s.setpoint_offsets[c % k])
            }
            None => c,
        }
    }

    /// Input registers read back (0 without read-back).
    pub fn read_back_count(&self) -> usize {
        match self.actual_start {
            Some(_) => usize::from(self.actual_count.unwrap_or(self.register_count)),
            None => 0,
        }
    }

    /// Offset of channel `c`'s actual pressure inside the read-back block, where there is one.
    pub fn actual_offset(&self, c: usize) -> Option<usize> {
        self.actual_start?;
        let o = match &self.slots {
            Some(s) => {
                let k = s.setpoint_offsets.len();
                let j = *s.actual_offsets.get(c % k)?;
                (c / k) * usize::from(s.stride) + usize::from(j)
            }
            None => c,
        };
        (o < self.read_back_count()).then_some(o)
    }

    /// Checks the map; `key` prefixes the names in messages.
    pub fn validate(&self, key: &str) -> Result<()> {
        let n = self.register_count;
        if n == 0 || n > 123 {
            return Err(Error::Config(format!(
                "{key}.register_count = {n} must lie in [1, 123] (one FC16 request)"
            )));
        }
        if u32::from(self.setpoint_start) + u32::from(n) > 65_536 {
            return Err(Error::Config(format!(
                "{key}.setpoint_start = {} + register_count = {n} exceeds the 65536 registers",
                self.setpoint_start
            )));
        }
        if let Some(a) = self.actual_start {
            let c = self.actual_count.unwrap_or(n);
            if c == 0 || c > 125 {
                return Err(Error::Config(format!(
                    "{key}.actual_count = {c} must lie in [1, 125] (one FC4 request)"
                )));
            }
            if u32::from(a) + u32::from(c) > 65_536 {
                return Err(Error::Config(format!(
                    "{key}.actual_start = {a} + actual_count = {c} exceeds the 65536 registers"
                )));
            }
        }
        let Some(s) = &self.slots else {
            return Ok(());
        };
        let k = format!("{key}.slots");
        if s.count == 0 || s.stride == 0 {
            return Err(Error::Config(format!(
                "{k}.count = {} and {k}.stride = {} must be ≥ 1",
                s.count, s.stride
            )));
        }
        let used = u32::from(s.count) * u32::from(s.stride);
        if used > u32::from(n) {
            return Err(Error::Config(format!(
                "{k}: count = {} × stride = {} = {used} registers exceed {key}.register_count = {n}",
                s.count, s.stride
            )));
        }
        if s.setpoint_offsets.is_empty() {
            return Err(Error::Config(format!(
                "{k}.setpoint_offsets must name at least one register"
            )));
        }
        let mut seen = vec![s.control_offset];
        for (i, &o) in s.setpoint_offsets.iter().enumerate() {
            if o >= s.stride || seen.contains(&o) {
                return Err(Error::Config(format!(
                    "{k}.setpoint_offsets[{i}] = {o} must be < stride = {} and differ from the control word and the other set-points",
                    s.stride
                )));
            }
            seen.push(o);
        }
        if s.control_offset >= s.stride {
            return Err(Error::Config(format!(
                "{k}.control_offset = {} must be < stride = {}",
                s.control_offset, s.stride
            )));
        }
        if u32::from(s.app_id) << s.app_id_shift > 0xFFFF || s.app_id_shift > 15 {
            return Err(Error::Config(format!(
                "{k}.app_id = {} shifted by app_id_shift = {} does not fit a 16-bit control word",
                s.app_id, s.app_id_shift
            )));
        }
        if !s.actual_offsets.is_empty() && s.actual_offsets.len() != s.setpoint_offsets.len() {
            return Err(Error::Config(format!(
                "{k}.actual_offsets has {} entries, setpoint_offsets {}",
                s.actual_offsets.len(),
                s.setpoint_offsets.len()
            )));
        }
        let rb = self.read_back_count() as u32;
        if rb > 0 {
            for (i, &o) in s.actual_offsets.iter().enumerate() {
                let last = u32::from(s.count - 1) * u32::from(s.stride) + u32::from(o);
                if o >= s.stride || last >= rb {
                    return Err(Error::Config(format!(
                        "{k}.actual_offsets[{i}] = {o} must be < stride and its last slot's register ({last}) < actual_count = {rb}"
                    )));
                }
            }
            if let Some(o) = s.status_offset {
                let last = u32::from(s.count - 1) * u32::from(s.stride) + u32::from(o);
                if o >= s.stride || last >= rb {
                    return Err(Error::Config(format!(
                        "{k}.status_offset = {o} must be < stride and its last slot's register ({last}) < actual_count = {rb}"
                    )));
                }
            }
        }
        Ok(())
    }
}

fn default_address() -> String {
    "127.0.0.1".into()
}

/// `[valves.modbus]`: a Modbus TCP valve terminal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModbusConfig {
    /// IP address or host name of the terminal.
    #[serde(default = "default_address")]
    pub address: String,
    /// TCP port.
    pub port: u16,
    /// Modbus unit id.
    pub unit_id: u8,
    /// A shipped register map (`configs/valves/<preset>.toml`); used when `map` is absent.
    pub preset: String,
    /// An inline register map (overrides `preset`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub map: Option<RegisterMap>,
    /// Read the actual pressures back (FC4) after every write, where the map has them.
    pub read_back: bool,
}

impl Default for ModbusConfig {
    fn default() -> Self {
        Self {
            address: default_address(),
            port: 502,
            unit_id: 1,
            preset: "generic".into(),
            map: None,
            read_back: true,
        }
    }
}

impl ModbusConfig {
    /// The register map in use: the inline one, else the preset.
    pub fn register_map(&self) -> Result<RegisterMap> {
        match &self.map {
            Some(m) => {
                m.validate("valves.modbus.map")?;
                Ok(m.clone())
            }
            None => RegisterMap::preset(&self.preset),
        }
    }
}

/// `[valves.serial]`: a microcontroller speaking puj's serial frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SerialConfig {
    /// Device path (`/dev/ttyACM0`).
    pub port: String,
    /// Baud rate.
    pub baud: u32,
    /// Set-point channels in a frame, 1..=64; default 4 per segment.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub channels: Option<u16>,
    /// The board vents when no valid frame arrived for this long (s); sent in every frame.
    pub vent_timeout_s: f64,
}

impl Default for SerialConfig {
    fn default() -> Self {
        Self {
            port: String::new(),
            baud: 115_200,
            channels: None,
            vent_timeout_s: 0.25,
        }
    }
}

/// Most channels of a serial frame.
pub const MAX_SERIAL_CHANNELS: u16 = 64;

/// `[valves]`: the valve driver (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ValvesConfig {
    pub backend: ValveBackend,
    /// Device channel of each chamber: one row `[p1, p2, p3, p4]` per segment (0-based);
    /// default `4·segment + chamber`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub channels: Option<Vec<[u16; 4]>>,
    pub scaling: ValveScaling,
    /// Commands are clamped to `[0, max_pressure_pa]` (Pa) before scaling (never above
    /// `actuation.max_pressure_pa`); default `actuation.max_pressure_pa`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_pressure_pa: Option<f64>,
    /// Per Modbus request / per serial acknowledgement (s).
    pub timeout_s: f64,
    /// Establishing the connection (s).
    pub connect_timeout_s: f64,
    pub modbus: ModbusConfig,
    pub serial: SerialConfig,
}

impl Default for ValvesConfig {
    fn default() -> Self {
        Self {
            backend: ValveBackend::None,
            channels: None,
            scaling: ValveScaling::default(),
            max_pressure_pa: None,
            timeout_s: 0.05,
            connect_timeout_s: 1.0,
            modbus: ModbusConfig::default(),
            serial: SerialConfig::default(),
        }
    }
}

impl ValvesConfig {
    /// Device channels of the backend (`segments` decides the serial default and `none`).
    pub fn channel_count(&self, segments: usize) -> Result<usize> {
        Ok(match self.backend {
            ValveBackend::ModbusTcp => self.modbus.register_map()?.channel_count(),
            ValveBackend::Serial => self.serial.channels.map_or(4 * segments, usize::from),
            ValveBackend::None => 4 * segments,
        })
    }

    /// The channel map, one row per segment (the default one when not given).
    pub fn channel_map(&self, segments: usize) -> Vec<[usize; 4]> {
        match &self.channels {
            Some(rows) => rows.iter().map(|r| r.map(usize::from)).collect(),
            None => (0..segments)
                .map(|s| [4 * s, 4 * s + 1, 4 * s + 2, 4 * s + 3])
                .collect(),
        }
    }

    /// The clamp limit (Pa) given the arm's `actuation.max_pressure_pa`.
    pub fn limit_pa(&self, actuation_max_pa: f64) -> f64 {
        self.max_pressure_pa.unwrap_or(actuation_max_pa)
    }
}

/// `[valves]` needs the arm's context: its segment count (one channel row per segment) and
/// `controller.rate_hz` (the serial vent timeout must exceed one control period).
impl Section for ValvesConfig {
    /// Checks every value against its bounds; errors name the key. Every channel must lie
    /// below the backend's channel count and be used once.
    fn validate(&self, ctx: &ValidationContext) -> Result<()> {
        let (segments, rate_hz) = (ctx.segments, ctx.rate_hz);
        let sc = &self.scaling;
        if !(sc.scale.is_finite() && sc.scale > 0.0) {
            return Err(Error::Config(format!(
                "valves.scaling.scale = {} must be a finite number > 0",
                sc.scale
            )));
        }
        if !sc.offset.is_finite() {
            return Err(Error::Config(format!(
                "valves.scaling.offset = {} must be finite",
                sc.offset
            )));
        }
        if sc.device_min >= sc.device_max {
            return Err(Error::Config(format!(
                "valves.scaling.device_min = {} must be < valves.scaling.device_max = {}",
                sc.device_min, sc.device_max
            )));
        }
        if let Some(p) = self.max_pressure_pa {
            pressure_limit("valves.max_pressure_pa", p)?;
        }
        for (key, v) in [
            ("valves.timeout_s", self.timeout_s),
            ("valves.connect_timeout_s", self.connect_timeout_s),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 60.0) {
                return Err(Error::Config(format!("{key} = {v} must lie in (0, 60]")));
            }
        }
        let m = &self.modbus;
        let map = m.register_map()?;
        if self.backend == ValveBackend::ModbusTcp && m.address.trim().is_empty() {
            return Err(Error::Config(
                "valves.modbus.address is required for backend = \"modbus_tcp\"".into(),
            ));
        }
        let s = &self.serial;
        if self.backend == ValveBackend::Serial && s.port.trim().is_empty() {
            return Err(Error::Config(
                "valves.serial.port is required for backend = \"serial\"".into(),
            ));
        }
        if s.baud == 0 {
            return Err(Error::Config("valves.serial.baud = 0 must be > 0".into()));
        }
        if let Some(c) = s.channels
            && (c == 0 || c > MAX_SERIAL_CHANNELS)
        {
            return Err(Error::Config(format!(
                "valves.serial.channels = {c} must lie in [1, {MAX_SERIAL_CHANNELS}]"
            )));
        }
        let period = 1.0 / rate_hz;
        let vt = s.vent_timeout_s;
        if !(vt.is_finite() && vt > period && vt <= 65.535) {
            return Err(Error::Config(format!(
                "valves.serial.vent_timeout_s = {vt} must exceed one control period (1 / controller.rate_hz = {period} s) and be ≤ 65.535"
            )));
        }
        let channels = match self.backend {
            ValveBackend::ModbusTcp => map.channel_count(),
            _ => self.channel_count(segments)?,
        };
        if let Some(rows) = &self.channels
            && rows.len() != segments
        {
            return Err(Error::Config(format!(
                "valves.channels has {} rows but arm.segments = {segments}",
                rows.len()
            )));
        }
        let mut used = vec![None; channels];
        for (i, row) in self.channel_map(segments).iter().enumerate() {
            for (j, &c) in row.iter().enumerate() {
                if c >= channels {
                    let what = if self.channels.is_some() {
                        format!("valves.channels[{i}][{j}] = {c}")
                    } else {
                        format!("the default channel {c} of segment {i}, chamber {j}")
                    };
                    return Err(Error::Config(format!(
                        "{what} must be < the backend's {channels} channels ({})",
                        self.backend.name()
                    )));
                }
                if let Some((a, b)) = used[c] {
                    return Err(Error::Config(format!(
                        "valves.channels[{i}][{j}] = {c} is already used by valves.channels[{a}][{b}]"
                    )));
                }
                used[c] = Some((i, j));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<ValvesConfig> {
        let v: ValvesConfig = toml::from_str(text).map_err(|e| Error::Config(e.to_string()))?;
        v.validate(&ValidationContext::with_segments(4))?;
        Ok(v)
    }

    #[test]
    fn every_shipped_preset_parses() {
        for (name, text) in REGISTER_MAP_PRESETS {
            let m = RegisterMap::from_toml(text).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(RegisterMap::preset(name).unwrap(), m);
            assert!(m.channel_count() >= 16, "{name}: {}", m.channel_count());
        }
        let cpx = RegisterMap::preset("festo_cpx_vppm").unwrap();
        assert_eq!((cpx.register_count, cpx.channel_count()), (16, 16));
        assert_eq!(cpx.actual_offset(15), Some(15));
        let vtem = RegisterMap::preset("festo_vtem").unwrap();
        // 8 slots × (control word, two set-points): channel 5 is slot 2's second set-point.
        assert_eq!((vtem.register_count, vtem.channel_count()), (24, 16));
        assert_eq!(vtem.setpoint_offset(5), 2 * 3 + 2);
        assert!(vtem.slots.as_ref().unwrap().app_id > 0);
    }

    #[test]
    fn every_file_of_configs_valves_is_a_known_preset() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/valves");
        let mut n = 0;
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            let name = p.file_stem().unwrap().to_str().unwrap().to_owned();
            let text = std::fs::read_to_string(&p).unwrap();
            RegisterMap::from_toml(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            assert!(
                REGISTER_MAP_PRESETS.iter().any(|(k, _)| *k == name),
                "{name} is not compiled in"
            );
            n += 1;
        }
        assert_eq!(n, REGISTER_MAP_PRESETS.len());
    }

    #[test]
    fn defaults_validate_and_map_chambers_in_order() {
        let v = parse("").unwrap();
        assert_eq!(v.backend, ValveBackend::None);
        assert_eq!(v.channel_map(2), vec![[0, 1, 2, 3], [4, 5, 6, 7]]);
        assert_eq!(v.limit_pa(2.5e5), 2.5e5);
    }

    #[test]
    fn scaling_rounds_and_clamps() {
        let s = ValveScaling {
            scale: 0.01,
            offset: 0.0,
            device_min: 0,
            device_max: 6000,
        };
        assert_eq!(s.to_device(1.0e5), 1000);
        assert_eq!(s.to_device(149.0), 1);
        assert_eq!(s.to_device(151.0), 2);
        assert_eq!(s.to_device(-5.0e4), 0);
        assert_eq!(s.to_device(7.0e5), 6000);
        assert_eq!(s.to_pa(1000), 1.0e5);
    }

    #[test]
    fn errors_name_the_key() {
        for (text, key) in [
            ("backend = \"can\"", "backend"),
            ("timeout = 1", "timeout"),
            ("timeout_s = 0", "valves.timeout_s = 0"),
            ("[scaling]\nscale = -1", "valves.scaling.scale = -1"),
            (
                "[scaling]\ndevice_min = 5\ndevice_max = 5",
                "valves.scaling.device_min = 5",
            ),
            ("max_pressure_pa = -3", "valves.max_pressure_pa = -3"),
            ("[modbus]\npreset = \"sms\"", "valves.modbus.preset"),
            ("[modbus]\nunit = 3", "unit"),
            ("backend = \"serial\"", "valves.serial.port"),
            ("[serial]\nchannels = 65", "valves.serial.channels = 65"),
            (
                "[serial]\nvent_timeout_s = 0.01",
                "valves.serial.vent_timeout_s",
            ),
            (
                "channels = [[0, 1, 2, 3], [4, 5, 6, 7]]",
                "valves.channels has 2 rows",
            ),
            (
                "channels = [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11], [12, 13, 14, 3]]",
                "valves.channels[3][3] = 3 is already used by valves.channels[0][3]",
            ),
            (
                "backend = \"modbus_tcp\"\nchannels = [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11], [12, 13, 14, 16]]",
                "valves.channels[3][3] = 16 must be < the backend's 16 channels",
            ),
            (
                "[modbus.map]\nsetpoint_start = 0\nregister_count = 124",
                "valves.modbus.map.register_count = 124",
            ),
            (
                "[modbus.map]\nsetpoint_start = 65530\nregister_count = 16",
                "valves.modbus.map.setpoint_start = 65530",
            ),
        ] {
            let e = parse(text).expect_err(text).to_string();
            assert!(e.contains(key), "{text:?}: {e}");
        }
    }

    #[test]
    fn slot_maps_are_checked() {
        let base = "setpoint_start = 0\nregister_count = 24\n[slots]\ncount = 8\nstride = 3\ncontrol_offset = 0\napp_id = 3\napp_id_shift = 8\nenable_mask = 1\nacknowledge_mask = 2\n";
        let ok = format!("{base}setpoint_offsets = [1, 2]\n");
        assert_eq!(RegisterMap::from_toml(&ok).unwrap().channel_count(), 16);
        for (offsets, key) in [
            ("[0, 1]", "map.slots.setpoint_offsets[0] = 0"),
            ("[1, 3]", "map.slots.setpoint_offsets[1] = 3"),
            ("[]", "map.slots.setpoint_offsets must name"),
        ] {
            let e = RegisterMap::from_toml(&format!("{base}setpoint_offsets = {offsets}\n"))
                .unwrap_err()
                .to_string();
            assert!(e.contains(key), "{offsets}: {e}");
        }
        let e = RegisterMap::from_toml(&ok.replace("count = 8", "count = 9"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("27 registers exceed map.register_count = 24"),
            "{e}"
        );
    }
}
