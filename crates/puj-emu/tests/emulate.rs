//! The emulated arm over loopback sockets, through the library's own NatNet client and Modbus
//! sink (the drivers `puj run` uses): the bodies and the registration round trip, the valve
//! registers drive the simulated chambers, an untracked body and a paused stream reach the
//! source as invalid and stale, and a stopped emulator is a typed error naming the device.

use std::time::{Duration, Instant};

use puj_core::Config;
use puj_core::config::mocap::BodyRef;
use puj_drivers::natnet::{NatNetClient, NatNetClientConfig, NatNetSource, Version};
use puj_emu::emulate::{Emulator, EmulatorOptions};
use puj_io::{Error, Measurement, Source};
use puj_sim::RigOptions;

/// The paper arm behind NatNet unicast and Modbus on 127.0.0.1, with a mocap world that is
/// Y-up 1.5 m below the base and a 1 cm pivot offset on the tip body.
fn config() -> Config {
    Config::paper_arm()
        .merged(
            r#"
[mocap]
backend = "natnet"
multicast = false
bodies = ["base", "s1", "s2", "s3", "tip"]
stale_after_s = 0.2
registration = { translation_m = [0.0, 0.0, 1.5], rotation_xyzw = [-0.70710678118654752, 0.0, 0.0, 0.70710678118654752] }
offsets = [{}, {}, {}, {}, { translation_m = [0.01, 0.0, 0.0] }]

[valves]
backend = "modbus_tcp"
timeout_s = 0.5

[valves.modbus]
address = "127.0.0.1"
"#,
        )
        .unwrap()
}

/// `config` pointed at the emulator's ports.
fn client_config(emu: &Emulator) -> Config {
    let p = emu.ports();
    config()
        .merged(&format!(
            "[mocap]\ncommand_port = {}\ndata_port = {}\n[valves.modbus]\nport = {}\n",
            p.command, p.data, p.modbus
        ))
        .unwrap()
}

fn quiet_rig() -> EmulatorOptions {
    EmulatorOptions {
        rig: RigOptions {
            noise_m: 0.0,
            latency_s: 0.0,
            ..RigOptions::default()
        },
        ..EmulatorOptions::default()
    }
}

/// Reads until a measurement arrives (at most 3 s).
fn next(src: &mut impl Source, m: &mut Measurement) {
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(3) {
        if src.read(m).unwrap() {
            return;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    panic!("no measurement within 3 s");
}

#[test]
fn client_sees_the_named_bodies_and_the_source_recovers_the_rigs_frames() {
    let emu = Emulator::start(&config(), quiet_rig()).unwrap();
    let p = emu.ports();
    let client = NatNetClient::connect(&NatNetClientConfig {
        command_port: p.command,
        multicast: false,
        ..NatNetClientConfig::default()
    })
    .unwrap();
    assert_eq!(client.version(), Version::V4_1);
    assert_eq!(client.server_info().sender.name, "puj emulated arm");
    let names: Vec<&str> = client
        .model_defs()
        .rigid_bodies()
        .map(|b| b.name.as_str())
        .collect();
    assert_eq!(names, ["base", "s1", "s2", "s3", "tip"]);
    drop(client);

    let cfg = client_config(&emu);
    let mut src = NatNetSource::from_config(&cfg.mocap).unwrap();
    let mut m = Measurement::empty(5);
    // The arm hangs at rest: the frames the source maps back (registration and offset
    // undone) are the rig's true frames, to f32 precision on a 1.5 m lever.
    for _ in 0..5 {
        next(&mut src, &mut m);
        assert!(m.all_valid());
        let truth = emu.true_frames();
        for (i, (a, b)) in m.frames.iter().zip(&truth).enumerate() {
            let d = (a.translation.vector - b.translation.vector).norm();
            let r = (a.rotation.matrix() - b.rotation.matrix()).norm();
            assert!(d < 2e-6 && r < 2e-6, "frame {i}: {d} m, {r}");
        }
        // The tip hangs 0.6 m below the base along +z of the base frame.
        let tip = m.frames[4].translation.vector;
        assert!(
            (tip.z - 0.6).abs() < 0.01 && tip.xy().norm() < 1e-3,
            "{tip}"
        );
    }
    // Device stamps are the capture times on the rig's clock, increasing.
    let first = m.device_stamp_s.unwrap();
    next(&mut src, &mut m);
    assert!(m.device_stamp_s.unwrap() > first);
}

#[test]
fn modbus_registers_drive_the_simulated_valves() {
    let emu = Emulator::start(&config(), quiet_rig()).unwrap();
    let cfg = client_config(&emu);
    let mut sink = puj_drivers::valves::open(&cfg).unwrap();
    // Segment 1, chamber 1 and 3 at 1 bar: the default map puts (s, c) on channel 4 s + c,
    // the default scaling is mbar.
    let mut p = vec![[0.0; 4]; 4];
    p[0] = [1.0e5, 0.0, 0.6e5, 0.0];
    sink.write(&p).unwrap();
    let regs = emu.registers();
    assert_eq!(&regs[..4], &[1000, 0, 600, 0]);
    assert!(regs[4..].iter().all(|&r| r == 0));
    assert_eq!(emu.commanded_from_registers(), p);
    let t0 = Instant::now();
    let before = emu.true_frames()[4].translation.vector;
    // The rig takes the command within a tick, its valves follow with their 50 ms lag.
    while t0.elapsed() < Duration::from_secs(3) && emu.actual()[0][0] < 0.99e5 {
        sink.write(&p).unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(emu.commanded(), p);
    let a = emu.actual();
    assert!(
        (a[0][0] - 1.0e5).abs() < 1e3 && (a[0][2] - 0.6e5).abs() < 1e3,
        "{a:?}"
    );
    // The read-back registers carry the lagged pressures; the sink reports them.
    sink.write(&p).unwrap();
    let back = sink.actual().unwrap();
    assert!((back[0][0] - a[0][0]).abs() < 2e3, "{back:?} vs {a:?}");
    assert!(
        emu.true_frames()[4].translation.vector != before,
        "the arm moved"
    );
    sink.vent().unwrap();
    assert!(emu.registers().iter().all(|&r| r == 0));
    let s = emu.stats();
    assert!(
        s.ticks > 0 && s.modbus_writes >= 3 && s.error.is_none(),
        "{s:?}"
    );
}

/// The emulated arm's own channel map and a dead valve: a client whose map is the default
/// drives the chambers the emulator's map says (a miswired rig), and a dead chamber stays at
/// 0 Pa whatever its set-point.
#[test]
fn the_emulators_channel_map_and_dead_chambers_make_a_miswired_rig() {
    let emulated = config()
        .merged(
            "[valves]\nchannels = [[4, 1, 2, 3], [0, 5, 6, 7], [8, 9, 11, 10], [12, 13, 14, 15]]\n",
        )
        .unwrap();
    let emu = Emulator::start(
        &emulated,
        EmulatorOptions {
            dead_chambers: vec![(3, 3)],
            ..quiet_rig()
        },
    )
    .unwrap();
    let mut sink = puj_drivers::valves::open(&client_config(&emu)).unwrap();
    let mut p = vec![[0.0; 4]; 4];
    p[0][0] = 1.0e5; // channel 0: the emulator's segment 2, chamber 1
    p[2][2] = 0.5e5; // channel 10: its segment 3, chamber 4
    p[3][3] = 0.8e5; // channel 15: dead
    sink.write(&p).unwrap();
    let mut want = vec![[0.0; 4]; 4];
    want[1][0] = 1.0e5;
    want[2][3] = 0.5e5;
    want[3][3] = 0.8e5;
    assert_eq!(emu.commanded_from_registers(), want);
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(3) && emu.actual()[1][0] < 0.99e5 {
        sink.write(&p).unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    want[3][3] = 0.0;
    assert_eq!(emu.commanded(), want);
    assert!(emu.actual()[3][3] == 0.0, "{:?}", emu.actual());
    sink.vent().unwrap();

    let e = Emulator::start(
        &config(),
        EmulatorOptions {
            dead_chambers: vec![(4, 0)],
            ..quiet_rig()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("dead_chambers"), "{e}");
}

#[test]
fn untracked_body_is_invalid_and_a_paused_stream_goes_stale() {
    let emu = Emulator::start(&config(), quiet_rig()).unwrap();
    let cfg = client_config(&emu);
    let mut src = NatNetSource::from_config(&cfg.mocap).unwrap();
    let mut m = Measurement::empty(5);
    next(&mut src, &mut m);
    assert!(m.all_valid());
    emu.set_tracked(2, false).unwrap();
    let t0 = Instant::now();
    while m.valid[2] && t0.elapsed() < Duration::from_secs(3) {
        next(&mut src, &mut m);
    }
    assert_eq!(m.valid, [true, true, false, true, true]);
    assert_eq!(m.frames[2], puj_core::Pose::identity(), "not the last pose");
    assert!(emu.set_tracked(5, false).is_err());
    emu.set_streaming(false);
    // Frames stop: nothing new, then the source's stale deadline is a timeout naming it.
    let t0 = Instant::now();
    let e = loop {
        match src.read(&mut m) {
            Ok(_) if t0.elapsed() < Duration::from_secs(3) => {
                std::thread::sleep(Duration::from_millis(5))
            }
            Ok(_) => panic!("never went stale"),
            Err(e) => break e,
        }
    };
    let name = format!("natnet 127.0.0.1:{}", emu.ports().command);
    assert!(
        matches!(&e, Error::Timeout { device, timeout_s } if *device == name && *timeout_s == 0.2),
        "{e:?}"
    );
}

#[test]
fn stopped_emulator_is_a_typed_error_naming_the_device() {
    let emu = Emulator::start(&config(), quiet_rig()).unwrap();
    let cfg = client_config(&emu);
    let port = emu.ports().modbus;
    let mut sink = puj_drivers::valves::open(&cfg).unwrap();
    sink.write(&[[0.5e5; 4]; 4]).unwrap();
    emu.stop();
    let e = sink.write(&[[0.5e5; 4]; 4]).unwrap_err();
    assert!(
        matches!(&e, Error::Disconnected { device, .. } | Error::Timeout { device, .. }
            if *device == format!("modbus 127.0.0.1:{port}")),
        "{e:?}"
    );
    assert!(sink.vent().is_err(), "nobody to vent to");
}

#[test]
fn ports_in_use_and_bad_options_are_errors() {
    let a = Emulator::start(&config(), quiet_rig()).unwrap();
    let e = Emulator::start(
        &config(),
        EmulatorOptions {
            modbus_port: a.ports().modbus,
            ..quiet_rig()
        },
    )
    .unwrap_err();
    assert!(
        e.to_string()
            .contains(&format!("127.0.0.1:{}", a.ports().modbus)),
        "{e}"
    );
    let e = Emulator::start(
        &config(),
        EmulatorOptions {
            mocap_rate_hz: 0.0,
            ..quiet_rig()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("mocap_rate_hz"), "{e}");
    let mut c = config();
    c.mocap.bodies.push(BodyRef::Id(9));
    assert!(Emulator::start(&c, quiet_rig()).is_err());
}

/// The loop of `puj run` on drivers, in Rust: the runner on the NatNet source and the Modbus
/// sink on the wall clock, against the emulator. The tip approaches the target on fresh, valid
/// measurements every tick, and the end of the run leaves the registers at zero.
#[test]
fn runner_closes_the_loop_over_loopback() {
    use puj_io::clock::WallClock;
    use puj_io::runner::{Devices, RunOptions, Runner};
    use puj_io::safety::SafetyState;

    let emu = Emulator::start(&config(), EmulatorOptions::default()).unwrap();
    let cfg = client_config(&emu);
    let mut source = NatNetSource::from_config(&cfg.mocap).unwrap();
    source.wait_for_frame(2.0).unwrap();
    let mut sink = puj_drivers::valves::open(&cfg).unwrap();
    let mut runner = Runner::new(&cfg).unwrap();
    // A target the arm can reach: the tip at the static equilibrium of known pressures.
    let mut sim = puj_sim::SoftArmSim::from_config(&cfg).unwrap();
    let loads = sim.loads();
    let eq = sim
        .solve_static(&[[6.0e4, 1.0e4, 7.0e4, 0.0]; 4], &loads)
        .unwrap();
    let target = eq.frames[4].translation.vector;
    let start_error = (emu.true_frames()[4].translation.vector - target).norm();
    let mut reference = puj_core::control::Target::Position(target);
    let mut ticks = Ticks(Vec::new());
    let report = runner
        .run(
            Devices {
                source: &mut source,
                sink: sink.as_mut(),
                clock: &mut WallClock::default(),
            },
            &mut reference,
            RunOptions::for_duration(3.0),
            Some(&mut ticks),
            None,
        )
        .unwrap();
    assert_eq!(report.fault, None, "{:?}", report.events);
    assert!(
        report.trace.state.iter().all(|s| *s == SafetyState::Run),
        "{:?}",
        report.events
    );
    // Under a fifth of the starting error after 3 s (kp = 0.8/s: e^(−2.4) ≈ 0.09 if linear).
    assert!(
        report.final_error_m < 0.2 * start_error,
        "{} of {start_error}",
        report.final_error_m
    );
    assert!(emu.registers().iter().all(|&r| r == 0), "vented at the end");
    // The wall-clock run replays bit for bit on its recorded ticks.
    let (check, _) = puj_io::replay::check(&mut Runner::new(&cfg).unwrap(), ticks.0).unwrap();
    assert!(check.exact(), "{check:?}");
}

/// Keeps every tick record (what the recorder writes).
struct Ticks(Vec<puj_io::TickRecord>);

impl puj_io::Observer for Ticks {
    fn tick(&mut self, record: &puj_io::TickRecord) -> puj_io::Result<()> {
        self.0.push(record.clone());
        Ok(())
    }
    fn event(&mut self, _event: &puj_io::Event) -> puj_io::Result<()> {
        Ok(())
    }
}
