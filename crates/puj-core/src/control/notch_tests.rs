//! Tests of the feed-forward's notch at the arm's first mode (`pid::Notch`,
//! `controller.feedforward_notch_hz`): the filter against the analog notch through the bilinear
//! map, its delay, its design at any rate, the controller's command on time below the mode, and
//! the notch where the closed loop rings.

use super::feedforward_tests::bent_state;
use super::tests::{LinearPlant, config};
use super::*;
use crate::config::Parametrization;
use crate::testing::runner;
use proptest::prelude::*;

/// The notch of the test config at `f` Hz and width `zeta`, at 20 Hz. With `kp = 0` the loop does not move the mode, so the notch sits on `f` itself.
fn notch(f: f64, zeta: f64) -> pid::Notch {
    let mut c = config(Task::Position, ControlModel::Puj, Parametrization::Paper).controller;
    (c.rate_hz, c.feedforward_notch_hz, c.feedforward_notch_width) = (20.0, f, zeta);
    c.kp = 0.0;
    pid::Notch::new(&c).unwrap()
}

/// The notch's steady response to `x_k = sin(Ω k T)` on every row, after 2000 ticks: its gain
/// and phase (rad), from the least-squares fit `y ≈ s sin + c cos` over the next 2000 ticks.
fn notch_response(n: &pid::Notch, f_in: f64) -> (f64, f64) {
    let (dt, w) = (0.05, std::f64::consts::TAU * f_in);
    let mut m = [Vector6::zeros(); 4];
    let (mut normal, mut rhs) = (nalgebra::Matrix2::zeros(), nalgebra::Vector2::zeros());
    for k in 0..4000 {
        let (sin, cos) = (w * k as f64 * dt).sin_cos();
        let (y, next) = n.step(&Vector6::repeat(sin), &m, k == 0);
        m = next;
        if k >= 2000 {
            let basis = nalgebra::Vector2::new(sin, cos);
            normal += basis * basis.transpose();
            rhs += basis * y[3];
        }
    }
    let sc = normal.lu().solve(&rhs).unwrap();
    (sc[0].hypot(sc[1]), sc[1].atan2(sc[0]))
}

/// The notch is the analog `(s² + ω²)/(s² + 2ζ_w ω s + ω²)` through the bilinear map, which
/// takes the digital frequency Ω to `ω tan(ΩT/2)/tan(ωT/2)`: its steady gain and phase on
/// sines at 20 Hz equal the analog prototype's at the mapped frequency (1e-6), it takes out
/// its own frequency (1e-9 of the input) and passes a constant from the first tick, exactly.
#[test]
fn the_notch_is_the_analog_notch_through_the_bilinear_map() {
    let dt = 0.05;
    for (f, zeta) in [(1.55, 0.2), (0.7, 0.05), (3.0, 1.0), (9.0, 0.3)] {
        let n = notch(f, zeta);
        let w = std::f64::consts::TAU * f;
        for f_in in [0.05, 0.3, 1.0, 0.8 * f, f, 1.25 * f, 6.0] {
            let wa = w * (std::f64::consts::PI * f_in * dt).tan() / (0.5 * w * dt).tan();
            let (re, im) = (w * w - wa * wa, 2.0 * zeta * w * wa);
            let (gain, phase) = notch_response(&n, f_in);
            let want_gain = re.abs() / re.hypot(im);
            assert!(
                (gain - want_gain).abs() < 1e-6,
                "f {f} ζ {zeta} at {f_in} Hz: gain {gain}, analog {want_gain}"
            );
            if want_gain > 1e-3 {
                let want_phase = -im.atan2(re) + if re < 0.0 { std::f64::consts::PI } else { 0.0 };
                let d = (phase - want_phase + std::f64::consts::PI)
                    .rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI;
                assert!(
                    d.abs() < 1e-6,
                    "f {f} ζ {zeta} at {f_in} Hz: phase {phase}, analog {want_phase}"
                );
            }
        }
        assert!(
            notch_response(&n, f).0 < 1e-9,
            "f {f}: its own frequency passes"
        );
        let x = Vector6::new(0.1, -0.2, 0.3, 0.0, 0.01, -0.02);
        let (mut y, mut m) = n.step(&x, &[Vector6::zeros(); 4], true);
        for _ in 0..50 {
            assert!(
                (y - x).amax() < 1e-15,
                "f {f}: a constant is not passed: {y} for {x}"
            );
            (y, m) = n.step(&x, &m, false);
        }
    }
}

/// `Notch::delay_s` is the notch's lag on a ramp: after the transient, a ramp comes out
/// `delay_s` late (1e-9 s). That is the analog notch's `2ζ_w/ω` times the bilinear map's
/// slope at rest, `(ωT/2)/tan(ωT/2)`: `ζ_w T/tan(ωT/2)` (1e-12 s).
#[test]
fn the_notch_delay_is_its_lag_on_a_ramp() {
    let dt = 0.05;
    for (f, zeta) in [(1.55, 0.2), (0.7, 0.05), (3.0, 1.0)] {
        let n = notch(f, zeta);
        let mut m = [Vector6::zeros(); 4];
        let mut lag = 0.0;
        for k in 0..3000 {
            let t = k as f64 * dt;
            let (y, next) = n.step(&Vector6::repeat(t), &m, k == 0);
            m = next;
            lag = t - y[0];
        }
        assert!(
            (lag - n.delay_s).abs() < 1e-9,
            "f {f} ζ {zeta}: lag {lag} s, delay_s {}",
            n.delay_s
        );
        let mapped = zeta * dt / (0.5 * std::f64::consts::TAU * f * dt).tan();
        assert!(
            (n.delay_s - mapped).abs() < 1e-12,
            "f {f}: {} against {mapped}",
            n.delay_s
        );
    }
}

/// What the notch passes is not late: on a reference whose velocity ramps (constant
/// acceleration, well below the mode), the controller with the notch commands, tick for tick
/// once the notch has settled, the pressures of the one without it (1e-6 of a tick's change).
#[test]
fn the_notched_feed_forward_is_on_time_below_the_mode() {
    let c = config(Task::Position, ControlModel::Puj, Parametrization::Paper);
    let mut off = c.clone();
    off.controller.feedforward_notch_hz = 0.0;
    let mut on = c.clone();
    on.controller.feedforward_notch_hz = 1.55;
    let run = |c: &Config| {
        let ctl = TaskSpaceController::from_config(c).unwrap();
        let state = bent_state(&ctl);
        let frames = LinearPlant::new(c).observe(&state.torques).to_vec();
        let target = Target::Position(frames[4].translation.vector);
        let (mut s, mut scratch) = (state, ctl.scratch());
        let mut steps = Vec::new();
        for k in 0..200 {
            let v = Vector6::new(1e-4, -5e-5, 2e-5, 0.0, 0.0, 0.0) * (k as f64 * 0.05);
            let before = s.pressures.clone();
            ctl.update(&mut s, &mut scratch, &frames, &target, Some(&v), 0.05)
                .unwrap();
            let step: Vec<f64> = s
                .pressures
                .as_flattened()
                .iter()
                .zip(before.as_flattened())
                .map(|(a, b)| a - b)
                .collect();
            steps.push(step);
        }
        steps
    };
    let (a, b) = (run(&on), run(&off));
    for k in 160..200 {
        let scale = b[k].iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let d = a[k]
            .iter()
            .zip(&b[k])
            .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
        assert!(
            scale > 1.0,
            "tick {k}: the reference moves the command ({scale} Pa)"
        );
        assert!(d < 1e-6 * scale, "tick {k}: {d} Pa apart of {scale} Pa");
    }
}

/// For any rate, mode below Nyquist and width (seeded): the notch is at rest on a constant, takes
/// out a sine at its own frequency once its transient has died (1e-8 of the input), and lags a
/// ramp by `delay_s = ζ_w T/tan(ωT/2)` (1e-9 of the period).
#[test]
fn the_notch_holds_its_design_at_any_rate() {
    let designs = (5.0..1000.0f64, 0.02..0.45f64, 0.05..2.0f64);
    runner(48, 47)
        .run(&designs, |(rate, fraction, zeta)| {
            let f = fraction * rate;
            let mut c =
                config(Task::Position, ControlModel::Puj, Parametrization::Paper).controller;
            (c.rate_hz, c.feedforward_notch_hz, c.feedforward_notch_width) = (rate, f, zeta);
            c.kp = 0.0; // the notch on `f` itself (the loop's shift: the next test)
            let n = pid::Notch::new(&c).unwrap();
            let (t, w) = (1.0 / rate, std::f64::consts::TAU * f);
            // The analog poles `s = ω(−ζ_w ± √(ζ_w² − 1))` land on `z = (k + s)/(k − s)`; the
            // transient dies by the larger |z| per tick: 30 of its time constants.
            let k = w / (0.5 * w * t).tan();
            let root = nalgebra::Complex::new(zeta * zeta - 1.0, 0.0).sqrt();
            let radius = [1.0, -1.0]
                .map(|sign| {
                    let s = (root * sign - zeta) * w;
                    ((s + k) / (-s + k)).norm()
                })
                .into_iter()
                .fold(0.0f64, f64::max);
            let settle = (30.0 / -radius.ln()).ceil() as usize;
            let (mut m, mut worst) = ([Vector6::zeros(); 4], 0.0f64);
            for k in 0..settle + 200 {
                let x = Vector6::repeat((w * k as f64 * t).sin());
                let (y, next) = n.step(&x, &m, k == 0);
                m = next;
                if k >= settle {
                    worst = worst.max(y[0].abs());
                }
            }
            prop_assert!(worst < 1e-8, "rate {rate} f {f} ζ {zeta}: {worst} passes");
            let mut m = [Vector6::zeros(); 4];
            let mut lag = 0.0;
            for k in 0..settle + 10 {
                let (y, next) = n.step(&Vector6::repeat(k as f64 * t), &m, k == 0);
                m = next;
                lag = k as f64 * t - y[0];
            }
            let want = zeta * t / (0.5 * w * t).tan();
            prop_assert!(
                (lag - want).abs() < 1e-9 * t,
                "rate {rate} f {f} ζ {zeta}: lag {lag}, {want}"
            );
            prop_assert!((n.delay_s - want).abs() < 1e-9 * t);
            Ok(())
        })
        .unwrap();
}

/// The steady amplitude of `x` in a loop that integrates its error at `kp` into a command
/// (held over the period `t`, acting through a first-order lag `lag`) that drives a mode
/// `ẍ + 2ζω ẋ + ω² x = ω² a`, measured `latency` late, when the reference is `sin(w_in t)`:
/// by the least-squares fit of a sine and a cosine over the last 40 s of 100 (RK4, 100 steps
/// per period).
fn closed_loop_gain(
    mode: (f64, f64),
    kp: f64,
    (latency, t, lag): (f64, f64, f64),
    w_in: f64,
) -> f64 {
    let (w, zeta) = mode;
    let h = t / 100.0;
    let deriv = |s: [f64; 3], c: f64| {
        [
            s[1],
            w * w * (s[2] - s[0]) - 2.0 * zeta * w * s[1],
            (c - s[2]) / lag,
        ]
    };
    let (mut s, mut c) = ([0.0f64; 3], 0.0);
    let delay = (latency / h).round() as usize;
    let mut past = std::collections::VecDeque::from(vec![0.0; delay + 1]);
    let (mut normal, mut rhs) = (nalgebra::Matrix2::zeros(), nalgebra::Vector2::zeros());
    let steps = (100.0 / h) as usize;
    for i in 0..steps {
        if i % 100 == 0 {
            let r = (w_in * i as f64 * h).sin();
            c += kp * (r - past[0]) * t;
        }
        let k1 = deriv(s, c);
        let at = |k: [f64; 3], f: f64| std::array::from_fn(|j| s[j] + f * h * k[j]);
        let k2 = deriv(at(k1, 0.5), c);
        let k3 = deriv(at(k2, 0.5), c);
        let k4 = deriv(at(k3, 1.0), c);
        s = std::array::from_fn(|j| s[j] + h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]));
        past.pop_front();
        past.push_back(s[0]);
        let time = (i + 1) as f64 * h;
        if time > 60.0 {
            let basis = nalgebra::Vector2::new((w_in * time).sin(), (w_in * time).cos());
            normal += basis * basis.transpose();
            rhs += basis * s[0];
        }
    }
    normal.lu().solve(&rhs).unwrap().norm()
}

/// The notch sits where the loop rings ([`pid::ringing_rad_s`]): on a lightly damped mode
/// behind the loop's latency, held command and valve lag, the closed loop's resonance (the peak
/// of the tip's response to a sine, found on a 0.1 % grid) lies within 1 % of it (the first
/// order leaves 0.5 %), while the open-loop mode is 2–6 % away.
#[test]
fn the_notch_sits_where_the_loop_rings() {
    let delays = (0.01, 0.05, 0.05);
    for (f, zeta, kp) in [(1.60, 0.045, 0.8), (1.55, 0.09, 1.6), (1.23, 0.04, 0.6)] {
        let mut c = config(Task::Position, ControlModel::Puj, Parametrization::Paper).controller;
        (c.rate_hz, c.kp, c.feedforward_notch_hz) = (20.0, kp, f);
        (c.measurement_latency_s, c.actuation_lag_s) = (delays.0, delays.2);
        let w = std::f64::consts::TAU * f;
        let want = pid::ringing_rad_s(&c);
        let mode = (w, zeta);
        let peak = (0..=120)
            .map(|i| w * (0.90 + 0.001 * i as f64))
            .map(|w_in| (w_in, closed_loop_gain(mode, kp, delays, w_in)))
            .fold((0.0, 0.0), |best, x| if x.1 > best.1 { x } else { best });
        assert!(
            (peak.0 / want - 1.0).abs() < 0.01,
            "f {f} ζ {zeta} kp {kp}: the loop peaks at {:.4} rad/s, the notch at {want:.4}",
            peak.0
        );
        let off = want / w - 1.0;
        assert!(
            (-0.06..-0.02).contains(&off),
            "f {f}: the loop moves the mode by {off:.4}"
        );
    }
}
