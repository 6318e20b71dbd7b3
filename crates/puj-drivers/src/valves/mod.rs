//! Valve drivers: [`Sink`]s that turn chamber pressures into device set-points.
//!
//! * [`modbus`] (feature `modbus`): a Modbus TCP valve terminal, one FC16 write per tick,
//!   optional FC4 read-back (`[valves.modbus]`, register maps in `configs/valves/`);
//! * [`serial`] and [`frame`] (feature `serial`): puj's serial frame to a microcontroller
//!   (`docs/serial-protocol.md`).
//!
//! Every driver maps chambers to device channels and scales Pa to device units with a
//! [`ChannelMap`] built from `[valves]`: commands are clamped to `[0, limit]` Pa, scaled,
//! rounded and clamped to the device range; a non-finite command is an error and never reaches
//! the device. Channels no chamber is mapped to are held at the device value of 0 Pa.

#[cfg(feature = "serial")]
pub mod frame;
#[cfg(feature = "modbus")]
pub mod modbus;
#[cfg(feature = "serial")]
pub mod serial;

use puj_core::Config;
use puj_core::config::valves::{ValveBackend, ValveScaling};

use puj_io::device::{NullSink, Sink};
use puj_io::error::{Error, Result};

/// Chamber → device channel and Pa → device units, from `[valves]`.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelMap {
    /// Device channel of `(segment, chamber)`.
    pub rows: Vec<[usize; 4]>,
    /// Device channels in all.
    pub channels: usize,
    /// Pa → device units.
    pub scaling: ValveScaling,
    /// Commands are clamped to `[0, limit_pa]` (Pa) before scaling.
    pub limit_pa: f64,
}

impl ChannelMap {
    /// The map of `config` (validated) for a device with `channels` channels.
    pub fn new(config: &Config, channels: usize) -> Result<Self> {
        let v = &config.valves;
        let rows = v.channel_map(config.arm.segments);
        if let Some((s, c, ch)) = rows
            .iter()
            .enumerate()
            .flat_map(|(s, r)| r.iter().enumerate().map(move |(c, &ch)| (s, c, ch)))
            .find(|&(_, _, ch)| ch >= channels)
        {
            return Err(puj_core::Error::Config(format!(
                "valves.channels[{s}][{c}] = {ch} must be < the device's {channels} channels"
            ))
            .into());
        }
        Ok(Self {
            rows,
            channels,
            scaling: v.scaling.clone(),
            limit_pa: v
                .limit_pa(config.actuation.max_pressure_pa)
                .min(config.actuation.max_pressure_pa),
        })
    }

    /// Segments.
    pub fn segments(&self) -> usize {
        self.rows.len()
    }

    /// Device value of one pressure (Pa, finite): clamped to `[0, limit_pa]`, scaled, rounded,
    /// clamped to the device range.
    pub fn device_value(&self, pa: f64) -> u16 {
        self.scaling.to_device(pa.clamp(0.0, self.limit_pa))
    }

    /// Writes the device value of every channel into `out` (`channels` long): mapped chambers
    /// from `pressures` (`segments × 4`, Pa), the others at 0 Pa. Fails on a wrong shape or a
    /// non-finite pressure, naming its index, and then leaves `out` untouched.
    pub fn encode(&self, pressures: &[[f64; 4]], out: &mut [u16]) -> Result<()> {
        if pressures.len() != self.rows.len() {
            return Err(puj_core::Error::Shape {
                argument: "pressures",
                expected: format!("{} × 4", self.rows.len()),
                got: format!("{} × 4", pressures.len()),
            }
            .into());
        }
        for (s, p) in pressures.iter().enumerate() {
            if let Some(c) = p.iter().position(|v| !v.is_finite()) {
                return Err(puj_core::Error::NonFinite {
                    argument: "pressures",
                    index: format!("[{s}][{c}]"),
                    value: p[c],
                }
                .into());
            }
        }
        debug_assert_eq!(out.len(), self.channels);
        out.fill(self.device_value(0.0));
        for (row, p) in self.rows.iter().zip(pressures) {
            for (&ch, &pa) in row.iter().zip(p) {
                out[ch] = self.device_value(pa);
            }
        }
        Ok(())
    }

    /// Chamber pressures (Pa) from per-channel device values: `value(channel)`; a chamber
    /// whose channel has no value reads NaN.
    pub fn decode(&self, value: impl Fn(usize) -> Option<u16>, out: &mut Vec<[f64; 4]>) {
        out.clear();
        out.extend(
            self.rows
                .iter()
                .map(|row| row.map(|ch| value(ch).map_or(f64::NAN, |v| self.scaling.to_pa(v)))),
        );
    }
}

/// The sink `[valves]` asks for: Modbus TCP, serial, or a [`NullSink`] for `backend = "none"`.
/// Connects (or opens the port) now; errors name the device.
pub fn open(config: &Config) -> Result<Box<dyn Sink + Send>> {
    match config.valves.backend {
        ValveBackend::None => Ok(Box::new(NullSink::default())),
        #[cfg(feature = "modbus")]
        ValveBackend::ModbusTcp => Ok(Box::new(modbus::ModbusSink::open(config)?)),
        #[cfg(feature = "serial")]
        ValveBackend::Serial => Ok(Box::new(serial::SerialSink::open(config)?)),
        #[allow(unreachable_patterns)]
        b => Err(Error::device(
            b.name(),
            "this build of puj-io lacks the driver (cargo features modbus, serial)",
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use proptest::test_runner::{Config as PtConfig, RngAlgorithm, TestRng, TestRunner};

    fn map(fragment: &str) -> ChannelMap {
        let c = Config::paper_arm().merged(fragment).unwrap();
        let n = c.valves.channel_count(c.arm.segments).unwrap();
        ChannelMap::new(&c, n).unwrap()
    }

    #[test]
    fn encode_maps_chambers_to_channels_and_scales_to_mbar() {
        let m = map(
            "[valves]\nchannels = [[3, 2, 1, 0], [4, 5, 6, 7], [8, 9, 10, 11], [15, 14, 13, 12]]\n[valves.scaling]\ndevice_max = 2000\n",
        );
        let mut p = vec![[0.0; 4]; 4];
        p[0] = [1.0e5, 0.0, 0.0, 0.5e5]; // 1000 mbar on channel 3, 500 on channel 0
        p[3] = [3.0e5, 0.0, 0.0, -1.0]; // above the 2.5 bar limit; below zero
        let mut out = vec![99; 16];
        m.encode(&p, &mut out).unwrap();
        assert_eq!(out[3], 1000);
        assert_eq!(out[0], 500);
        assert_eq!(
            out[15], 2000,
            "clamped to the device range after the Pa limit"
        );
        assert_eq!(out[12], 0);
        assert_eq!(out.iter().filter(|&&v| v != 0).count(), 3);
    }

    #[test]
    fn encode_rejects_non_finite_and_wrong_shapes_naming_the_index() {
        let m = map("");
        let mut out = vec![7; 16];
        let mut p = vec![[0.0; 4]; 4];
        p[2][1] = f64::NAN;
        let e = m.encode(&p, &mut out).unwrap_err().to_string();
        assert!(e.contains("pressures[2][1]"), "{e}");
        assert!(out.iter().all(|&v| v == 7), "nothing written on error");
        let e = m.encode(&p[..3], &mut out).unwrap_err().to_string();
        assert!(e.contains("pressures") && e.contains("4 × 4"), "{e}");
    }

    #[test]
    fn scaling_matches_the_formula_and_round_trips_within_half_a_unit() {
        // Fixed seed: the same cases on every run.
        let mut runner = TestRunner::new_with_rng(
            PtConfig::with_cases(2000),
            TestRng::from_seed(RngAlgorithm::ChaCha, &[9; 32]),
        );
        runner
            .run(
                &(
                    -1.0e6f64..1.0e6,
                    1e-3f64..1.0,
                    -50.0f64..50.0,
                    0u16..1000,
                    1u16..60000,
                ),
                |(pa, scale, offset, lo, span)| {
                    let s = ValveScaling {
                        scale,
                        offset,
                        device_min: lo,
                        device_max: lo.saturating_add(span),
                    };
                    let v = s.to_device(pa);
                    let exact = pa * scale + offset;
                    let (lo, hi) = (f64::from(s.device_min), f64::from(s.device_max));
                    prop_assert!(f64::from(v) >= lo && f64::from(v) <= hi);
                    if exact >= lo && exact <= hi {
                        prop_assert!((f64::from(v) - exact).abs() <= 0.5 + 1e-9);
                        // Back to Pa within half a device unit.
                        prop_assert!((s.to_pa(v) - pa).abs() <= 0.5 / scale + 1e-6);
                    } else if exact < lo {
                        prop_assert_eq!(v, s.device_min);
                    } else {
                        prop_assert_eq!(v, s.device_max);
                    }
                    Ok(())
                },
            )
            .unwrap();
    }

    #[test]
    fn decode_inverts_the_map() {
        let m = map(
            "[valves]\nchannels = [[1, 0, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11], [12, 13, 14, 15]]\n",
        );
        let mut out = Vec::new();
        m.decode(|ch| (ch != 15).then_some(ch as u16 * 100), &mut out);
        assert_eq!(out[0], [1.0e4, 0.0, 2.0e4, 3.0e4]);
        assert!(out[3][3].is_nan());
    }
}
