//! The emulated arm: a [`SimulatedRig`] advanced in real time behind the two protocols a real
//! arm speaks — a NatNet server streaming its segment bodies ([`NatNetServer`]) and a Modbus TCP
//! server whose holding registers are its valve set-points ([`ModbusServer`]). `puj run`
//! against it closes the loop over real sockets; `docs/emulate.md` describes it.
//!
//! One thread owns the rig. Tick k is due at `t0 + k / mocap_rate_hz` on the monotonic clock
//! (absolute deadlines, no drift; a tick that starts a whole period late skips the slots it
//! missed, counted in [`EmulatorStats::overruns`]). Each tick:
//!
//! 1. the holding registers are decoded through the `[valves]` register map, channel map and
//!    scaling into chamber pressures (a slot terminal's slot counts only while its control word
//!    carries the enable bits), saturated to `[0, actuation.max_pressure_pa]` like a
//!    regulator at the end of its range, the dead chambers
//!    ([`EmulatorOptions::dead_chambers`]) held at 0, and commanded to the rig;
//! 2. the rig is advanced to the elapsed wall time (its valves lag, its rod moves);
//! 3. the newest capture at least `rig.latency_s` old (marker noise, Kabsch fit) becomes a
//!    FRAMEOFDATA: body `i` is `T_w_b = registration⁻¹ · S_i · offset_i` with the `[mocap]`
//!    registration and offsets, so that [`puj_drivers::natnet::NatNetSource`] recovers `S_i`; each
//!    body carries the expected marker residual as its mean error and the tracking-valid flag
//!    (clearable per body, [`Emulator::set_tracked`]);
//! 4. the actual (lagged) pressures go into the read-back input registers.
//!
//! Bodies are named as `[mocap] bodies` (an id there keeps its id and is named `body<id>`;
//! names get the smallest free ids from 1); with no bodies configured they are `base`,
//! `segment1` … `segmentN`.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use puj_core::config::mocap::BodyRef;
use puj_core::config::valves::RegisterMap;
use puj_core::{Config, Pose};
use puj_sim::{RigOptions, SimulatedRig};

use crate::modbus_server::ModbusServer;
use crate::natnet_server::{NatNetServer, NatNetServerOptions};
use puj_drivers::natnet::source::transform_pose;
use puj_drivers::natnet::{
    DataDescription, FrameOfData, ModelDefs, RigidBody, RigidBodyDescription, Version,
};
use puj_drivers::valves::ChannelMap;
use puj_io::clock::monotonic_s;
use puj_io::error::{Error, Result};
use puj_io::runner::{Schedule, Slot};
use puj_io::thread::{StoppableThread, lock};

/// Markers per simulated rigid body (the rig fits four).
const MARKERS: f64 = 4.0;

/// How the emulator listens, streams and simulates.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorOptions {
    /// NatNet command port; 0 = ephemeral (see [`Emulator::ports`]).
    pub command_port: u16,
    /// NatNet data port; 0 = ephemeral.
    pub data_port: u16,
    /// Modbus TCP port; 0 = ephemeral.
    pub modbus_port: u16,
    /// Frames per second streamed (and rig steps per second), > 0.
    pub mocap_rate_hz: f64,
    /// The NatNet version spoken.
    pub natnet_version: Version,
    /// Stream to the multicast group `[mocap] multicast_group` as well as to unicast
    /// subscribers.
    pub multicast: bool,
    /// The simulated arm's measurement and valves (noise, latency, valve lag, loads, seed).
    pub rig: RigOptions,
    /// Chambers `(segment, chamber)` (0-based, of the emulated arm) whose valve is dead: they
    /// stay at 0 Pa whatever their set-point (a bring-up check's fault to find).
    pub dead_chambers: Vec<(usize, usize)>,
}

impl Default for EmulatorOptions {
    /// Ephemeral ports, 120 Hz, NatNet 4.1 unicast, and the rig of `puj run --sim`: 0.2 mm
    /// marker noise, 10 ms latency, 50 ms valves, a capture at each of the emulator's frames.
    fn default() -> Self {
        Self {
            command_port: 0,
            data_port: 0,
            modbus_port: 0,
            mocap_rate_hz: 120.0,
            natnet_version: Version::V4_1,
            multicast: false,
            // The emulator advances the rig on its own frame clock: a capture per advance.
            rig: RigOptions {
                capture_hz: 0.0,
                ..puj_io::session::sim_rig_options(0)
            },
            dead_chambers: Vec::new(),
        }
    }
}

impl EmulatorOptions {
    /// The defaults with the ports and multicast flag of `config`: `[mocap] command_port`,
    /// `data_port`, `multicast` and `[valves.modbus] port`.
    pub fn from_config(config: &Config) -> Self {
        Self {
            command_port: config.mocap.command_port,
            data_port: config.mocap.data_port,
            modbus_port: config.valves.modbus.port,
            multicast: config.mocap.multicast,
            ..Self::default()
        }
    }
}

/// The ports the emulator's servers are bound to (all on 127.0.0.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EmulatorPorts {
    /// NatNet command port.
    pub command: u16,
    /// NatNet data port.
    pub data: u16,
    /// Modbus TCP port.
    pub modbus: u16,
}

/// What the emulator did so far.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EmulatorStats {
    /// Ticks executed.
    pub ticks: u64,
    /// Slots skipped because a tick started a period or more late.
    pub overruns: u64,
    /// Largest lateness of a tick start (s).
    pub max_lateness_s: f64,
    /// Simulated time (s), which follows the wall time since the start.
    pub sim_time_s: f64,
    /// FRAMEOFDATA packets sent (one per destination).
    pub frames_sent: u64,
    /// NatNet unicast subscribers now.
    pub subscribers: usize,
    /// Modbus write requests served.
    pub modbus_writes: u64,
    /// Why the emulation stopped, if it failed (the rig's error).
    pub error: Option<String>,
}

/// Shared between the handle and the emulator thread.
struct Shared {
    rig: SimulatedRig,
    tracked: Vec<bool>,
    streaming: bool,
    stats: EmulatorStats,
}

/// The fixed part of a tick: maps and the frame template.
struct Plan {
    map: RegisterMap,
    channels: ChannelMap,
    max_pa: f64,
    registration_inv: Pose,
    offsets: Vec<Pose>,
    ids: Vec<i32>,
    mean_error_m: f32,
    clock_hz: f64,
    dead: Vec<(usize, usize)>,
}

/// A running emulated arm. [`Emulator::stop`] (or drop) stops the thread and both servers.
pub struct Emulator {
    ports: EmulatorPorts,
    shared: Arc<Mutex<Shared>>,
    modbus: Arc<ModbusServer>,
    natnet: Arc<NatNetServer>,
    thread: StoppableThread,
    names: Vec<String>,
    ids: Vec<i32>,
    channels: ChannelMap,
    map: RegisterMap,
}

impl std::fmt::Debug for Emulator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Emulator")
            .field("ports", &self.ports)
            .field("bodies", &self.names)
            .finish()
    }
}

/// Body names and streaming ids from `[mocap] bodies` (module docs).
pub fn body_names(config: &Config) -> (Vec<String>, Vec<i32>) {
    let n = config.arm.segments;
    let bodies: Vec<BodyRef> = if config.mocap.bodies.is_empty() {
        std::iter::once(BodyRef::Name("base".into()))
            .chain((1..=n).map(|i| BodyRef::Name(format!("segment{i}"))))
            .collect()
    } else {
        config.mocap.bodies.clone()
    };
    let taken: Vec<i32> = bodies
        .iter()
        .filter_map(|b| match b {
            BodyRef::Id(id) => Some(*id),
            BodyRef::Name(_) => None,
        })
        .collect();
    let mut next = 1;
    bodies
        .iter()
        .map(|b| match b {
            BodyRef::Id(id) => (format!("body{id}"), *id),
            BodyRef::Name(name) => {
                while taken.contains(&next) {
                    next += 1;
                }
                next += 1;
                (name.clone(), next - 1)
            }
        })
        .unzip()
}

impl Emulator {
    /// Builds the rig of `config` (at rest at zero pressure, or `opts.rig.start_pressures`),
    /// binds the NatNet server (command and data ports) and the Modbus server on 127.0.0.1, and
    /// starts the real-time thread. Errors name the port or the config key.
    pub fn start(config: &Config, opts: EmulatorOptions) -> Result<Self> {
        if !(opts.mocap_rate_hz.is_finite() && opts.mocap_rate_hz > 0.0) {
            return Err(Error::Input {
                argument: "mocap_rate_hz".into(),
                message: format!("{} must be a finite number > 0", opts.mocap_rate_hz),
            });
        }
        config.validate()?;
        let n = config.arm.segments;
        let (names, ids) = body_names(config);
        if names.len() != n + 1 {
            return Err(puj_core::Error::Config(format!(
                "mocap.bodies has {} entries; the arm has {} frames",
                names.len(),
                n + 1
            ))
            .into());
        }
        if let Some(&(s, c)) = opts.dead_chambers.iter().find(|&&(s, c)| s >= n || c >= 4) {
            return Err(Error::Input {
                argument: "dead_chambers".into(),
                message: format!(
                    "({s}, {c}) (0-based) must name a chamber: segment < {n}, chamber < 4"
                ),
            });
        }
        let map = config.valves.modbus.register_map()?;
        let channels = ChannelMap::new(config, map.channel_count())?;
        let mocap = &config.mocap;
        let offsets: Vec<Pose> = (0..=n)
            .map(|i| {
                mocap
                    .offsets
                    .get(i)
                    .map_or(Pose::identity(), transform_pose)
            })
            .collect();
        let plan = Plan {
            registration_inv: transform_pose(&mocap.registration).inverse(),
            offsets,
            ids: ids.clone(),
            // The RMS residual of a k-marker rigid fit under isotropic noise σ: the residual
            // has 3k − 6 degrees of freedom over k markers.
            mean_error_m: (opts.rig.noise_m * ((3.0 * MARKERS - 6.0) / MARKERS).sqrt()) as f32,
            clock_hz: 10_000_000.0,
            max_pa: config.actuation.max_pressure_pa,
            channels: channels.clone(),
            map: map.clone(),
            dead: opts.dead_chambers.clone(),
        };
        let rig = SimulatedRig::new(config, opts.rig.clone())?;
        let defs = ModelDefs {
            descriptions: names
                .iter()
                .zip(&ids)
                .map(|(name, &id)| {
                    DataDescription::RigidBody(RigidBodyDescription {
                        name: name.clone(),
                        id,
                        parent_id: -1,
                        rotation_offset: [0.0, 0.0, 0.0, 1.0],
                        ..Default::default()
                    })
                })
                .collect(),
        };
        let group = mocap
            .multicast_group
            .parse()
            .unwrap_or(std::net::Ipv4Addr::from(
                puj_drivers::natnet::MULTICAST_GROUP,
            ));
        let natnet = NatNetServer::start(
            NatNetServerOptions {
                version: opts.natnet_version,
                name: "puj emulated arm".into(),
                app_version: [0, 1, 0, 0],
                command_port: opts.command_port,
                data_port: opts.data_port,
                multicast: opts.multicast,
                multicast_group: group,
                clock_frequency_hz: plan.clock_hz as u64,
                ..NatNetServerOptions::default()
            },
            &defs,
        )?;
        let holding = usize::from(map.setpoint_start) + usize::from(map.register_count);
        let input = map
            .actual_start
            .map_or(0, |a| usize::from(a) + map.read_back_count());
        let modbus = ModbusServer::start(opts.modbus_port, holding, input)?;
        let ports = EmulatorPorts {
            command: natnet.command_port(),
            data: natnet.data_port(),
            modbus: modbus.local_addr().port(),
        };
        let shared = Arc::new(Mutex::new(Shared {
            rig,
            tracked: vec![true; n + 1],
            streaming: true,
            stats: EmulatorStats::default(),
        }));
        let (natnet, modbus) = (Arc::new(natnet), Arc::new(modbus));
        let thread = {
            let (shared, natnet, modbus) = (
                Arc::clone(&shared),
                Arc::clone(&natnet),
                Arc::clone(&modbus),
            );
            let period = 1.0 / opts.mocap_rate_hz;
            StoppableThread::spawn("puj-emulator", move |stop| {
                run(plan, period, shared, &natnet, &modbus, stop)
            })
            .map_err(|e| Error::device("emulator", format!("starting its thread: {e}")))?
        };
        Ok(Self {
            ports,
            shared,
            modbus,
            natnet,
            thread,
            names,
            ids,
            channels,
            map,
        })
    }

    /// The bound ports.
    pub fn ports(&self) -> EmulatorPorts {
        self.ports
    }

    /// The bodies' names and streaming ids, base first.
    pub fn bodies(&self) -> (&[String], &[i32]) {
        (&self.names, &self.ids)
    }

    /// The Modbus holding registers (the valve set-points as clients wrote them, device units).
    pub fn registers(&self) -> Vec<u16> {
        self.modbus.holding()
    }

    /// The chamber pressures the holding registers command, decoded as the emulator does each
    /// tick (n × 4, Pa).
    pub fn commanded_from_registers(&self) -> Vec<[f64; 4]> {
        let mut out = Vec::new();
        decode_setpoints(&self.map, &self.channels, &self.registers(), &mut out);
        out
    }

    /// The pressures the rig is commanded now (n × 4, Pa; at most one tick old).
    pub fn commanded(&self) -> Vec<[f64; 4]> {
        lock(&self.shared).rig.commanded().to_vec()
    }

    /// The rig's actual (lagged) chamber pressures (n × 4, Pa).
    pub fn actual(&self) -> Vec<[f64; 4]> {
        lock(&self.shared).rig.actual().to_vec()
    }

    /// The rig's true segment-end frames now (n + 1).
    pub fn true_frames(&self) -> Vec<Pose> {
        lock(&self.shared).rig.true_frames().to_vec()
    }

    /// Counters so far.
    pub fn stats(&self) -> EmulatorStats {
        let mut s = lock(&self.shared).stats.clone();
        let natnet = self.natnet.stats();
        s.subscribers = natnet.subscribers;
        s.frames_sent = natnet.frames_sent;
        s.modbus_writes = self.modbus.writes();
        s
    }

    /// Sets body `index`'s tracking-valid flag in the frames from the next tick on (a cleared
    /// flag streams the body with a zero pose, as Motive does for an untracked body).
    pub fn set_tracked(&self, index: usize, tracked: bool) -> Result<()> {
        let mut s = lock(&self.shared);
        let len = s.tracked.len();
        let slot = s.tracked.get_mut(index).ok_or_else(|| Error::Input {
            argument: "index".into(),
            message: format!("{index} must be < the {len} bodies"),
        })?;
        *slot = tracked;
        Ok(())
    }

    /// Pauses (`false`) or resumes the frame stream; the rig keeps running.
    pub fn set_streaming(&self, on: bool) {
        lock(&self.shared).streaming = on;
    }

    /// Stops the thread, then both servers (their connections close).
    pub fn stop(mut self) {
        self.thread.stop();
    }
}

/// Holding registers → chamber pressures (Pa, not yet saturated).
fn decode_setpoints(
    map: &RegisterMap,
    channels: &ChannelMap,
    holding: &[u16],
    out: &mut Vec<[f64; 4]>,
) {
    let start = usize::from(map.setpoint_start);
    let enabled = |c: usize| match &map.slots {
        None => true,
        Some(s) => {
            let slot = c / s.setpoint_offsets.len().max(1);
            let at = start + slot * usize::from(s.stride) + usize::from(s.control_offset);
            holding
                .get(at)
                .is_some_and(|w| w & s.enable_mask == s.enable_mask)
        }
    };
    channels.decode(
        |c| {
            if enabled(c) {
                holding.get(start + map.setpoint_offset(c)).copied()
            } else {
                Some(channels.device_value(0.0))
            }
        },
        out,
    );
}

fn f32x3(v: &nalgebra::Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

/// The emulator thread.
fn run(
    plan: Plan,
    period: f64,
    shared: Arc<Mutex<Shared>>,
    natnet: &NatNetServer,
    modbus: &ModbusServer,
    stop: &AtomicBool,
) {
    let n_bodies = plan.ids.len();
    let mut frame = FrameOfData {
        rigid_bodies: vec![RigidBody::default(); n_bodies],
        ..Default::default()
    };
    let mut pressures = Vec::with_capacity(n_bodies);
    let mut holding = Vec::new();
    let mut actual_regs = vec![0u16; plan.map.read_back_count()];
    let mut frame_number: i32 = 0;
    let t0 = monotonic_s();
    let mut schedule = Schedule::new(t0, period);
    while !stop.load(Ordering::Relaxed) {
        let left = schedule.next_deadline_s() - monotonic_s();
        if left > 0.0 {
            // Short sleeps so that a stop request is seen within a few ms.
            std::thread::sleep(Duration::from_secs_f64(left.min(0.005)));
            continue;
        }
        let now = monotonic_s();
        let Slot {
            skipped,
            late_s: late,
            ..
        } = schedule.start(now);

        // 1. registers → rig command.
        modbus.holding_into(&mut holding);
        decode_setpoints(&plan.map, &plan.channels, &holding, &mut pressures);
        for p in pressures.iter_mut().flatten() {
            *p = if p.is_finite() {
                p.clamp(0.0, plan.max_pa)
            } else {
                0.0
            };
        }
        for &(seg, c) in &plan.dead {
            pressures[seg][c] = 0.0;
        }
        let mut s = lock(&shared);
        s.stats.ticks += 1;
        s.stats.overruns += skipped;
        s.stats.max_lateness_s = s.stats.max_lateness_s.max(late);
        if s.stats.error.is_some() {
            continue;
        }
        let step = s
            .rig
            .command(&pressures)
            .and_then(|()| s.rig.advance_to(now - t0));
        if let Err(e) = step {
            // The stream stops: clients go stale, a loop on them vents.
            s.stats.error = Some(format!("simulated arm failed: {e}"));
            continue;
        }
        s.stats.sim_time_s = s.rig.time();

        // 3. the capture → a frame.
        let streaming = s.streaming;
        let sim_now = s.rig.time();
        let Shared { rig, tracked, .. } = &mut *s;
        let capture = rig.latest();
        // Frame numbers count slots, like a camera's: a skipped slot is a gap.
        frame_number = frame_number.wrapping_add(1 + skipped as i32);
        frame.frame_number = frame_number;
        for (i, b) in frame.rigid_bodies.iter_mut().enumerate() {
            b.id = plan.ids[i];
            if tracked[i] {
                let t = plan.registration_inv * capture.frames[i] * plan.offsets[i];
                let q = nalgebra::UnitQuaternion::from_rotation_matrix(&t.rotation);
                b.position = f32x3(&t.translation.vector);
                b.rotation = [q.i as f32, q.j as f32, q.k as f32, q.w as f32];
                b.mean_error = plan.mean_error_m;
                b.params = 1;
            } else {
                b.position = [0.0; 3];
                b.rotation = [0.0; 4];
                b.mean_error = 0.0;
                b.params = 0;
            }
        }
        let captured = capture.time_s;
        frame.timestamp_s = captured;
        frame.camera_mid_exposure = (captured * plan.clock_hz) as u64;
        frame.camera_data_received = (sim_now * plan.clock_hz) as u64;
        frame.transmit = frame.camera_data_received;
        frame.precision_s = captured.floor() as u32;
        frame.precision_fraction = (captured.fract() * 4_294_967_296.0) as u32;
        // 4. actual pressures → read-back registers.
        for (row, p) in plan.channels.rows.iter().zip(rig.actual()) {
            for (&ch, &pa) in row.iter().zip(p) {
                if let Some(o) = plan.map.actual_offset(ch) {
                    actual_regs[o] = plan.channels.device_value(pa);
                }
            }
        }
        drop(s);
        if let Some(a) = plan.map.actual_start {
            let _ = modbus.set_input(usize::from(a), &actual_regs);
        }
        if streaming {
            let _ = natnet.send_frame(&frame);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bodies_keep_configured_ids_and_names_get_free_ones() {
        let c = Config::paper_arm()
            .merged("[mocap]\nbodies = [\"base\", 1, \"a\", 3, \"b\"]\n")
            .unwrap();
        let (names, ids) = body_names(&c);
        assert_eq!(names, ["base", "body1", "a", "body3", "b"]);
        assert_eq!(ids, [2, 1, 4, 3, 5]);
        let (names, ids) = body_names(&Config::paper_arm());
        assert_eq!(
            names,
            ["base", "segment1", "segment2", "segment3", "segment4"]
        );
        assert_eq!(ids, [1, 2, 3, 4, 5]);
    }

    /// Set-points decode through the channel map and mbar scaling; a slot terminal's
    /// disabled slot reads 0 Pa.
    #[test]
    fn setpoints_decode_through_map_and_scaling() {
        let c = Config::paper_arm()
            .merged("[valves]\nchannels = [[1, 0, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11], [12, 13, 14, 15]]\n")
            .unwrap();
        let map = c.valves.modbus.register_map().unwrap();
        let ch = ChannelMap::new(&c, map.channel_count()).unwrap();
        let regs: Vec<u16> = (0..16).map(|i| 100 * i).collect();
        let mut out = Vec::new();
        decode_setpoints(&map, &ch, &regs, &mut out);
        assert_eq!(out[0], [1.0e4, 0.0, 2.0e4, 3.0e4]);
        assert_eq!(out[3], [1.2e5, 1.3e5, 1.4e5, 1.5e5]);

        let v = Config::paper_arm()
            .merged("[valves.modbus]\npreset = \"festo_vtem\"\n")
            .unwrap();
        let map = v.valves.modbus.register_map().unwrap();
        let s = map.slots.clone().unwrap();
        let ch = ChannelMap::new(&v, map.channel_count()).unwrap();
        let mut regs = vec![1000u16; usize::from(map.register_count)];
        let on = (s.app_id << s.app_id_shift) | s.enable_mask;
        for k in 0..usize::from(s.count) {
            regs[k * usize::from(s.stride) + usize::from(s.control_offset)] = on;
        }
        regs[usize::from(s.control_offset)] = 0; // slot 0 (channels 0, 1) disabled
        decode_setpoints(&map, &ch, &regs, &mut out);
        assert_eq!(out[0], [0.0, 0.0, 1.0e5, 1.0e5]);
        assert_eq!(out[3], [1.0e5; 4]);
    }
}
