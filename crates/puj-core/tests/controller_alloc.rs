//! The controller tick allocates nothing (DESIGN.md §7): a counting global allocator around
//! [`TaskSpaceController::update`] for both models and both tasks, in steady state and while the
//! pressure and slew limits are active.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use nalgebra::{Vector3, Vector6};
use puj_core::control::{ControlModel, Target, Task, TaskSpaceController};
use puj_core::{Arm, Config, Parametrization, Pose};

struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Counts allocations made by `f` (this test binary runs one test, so no other thread counts).
fn allocations(f: impl FnOnce()) -> usize {
    ALLOCATIONS.store(0, Ordering::SeqCst);
    COUNTING.store(true, Ordering::SeqCst);
    f();
    COUNTING.store(false, Ordering::SeqCst);
    ALLOCATIONS.load(Ordering::SeqCst)
}

#[test]
fn controller_tick_does_not_allocate() {
    // The counter itself works.
    assert!(allocations(|| drop(std::hint::black_box(vec![0u8; 16]))) >= 1);
    for (task, model, rate) in [
        (Task::Position, ControlModel::Puj, 5e5),
        (Task::Pose, ControlModel::Puj, 5e5),
        (Task::Pose, ControlModel::Puj, 1e3),
        (Task::Position, ControlModel::Pcc, 5e5),
        (Task::Pose, ControlModel::Pcc, 1e3),
    ] {
        let mut config = Config::with_segments(4, Parametrization::Paper).unwrap();
        config.controller.task = task;
        config.controller.model = model;
        config.controller.ki = 0.5;
        config.controller.kd = 0.05;
        config.controller.max_pressure_rate_pa_s = rate;
        let ctl = TaskSpaceController::from_config(&config).unwrap();
        let arm = Arm::from_config(&config).unwrap();
        let mut state = ctl.state();
        let mut scratch = ctl.scratch();
        let mut frames = vec![Pose::identity(); 5];
        let q = [
            0.07, 0.3, -0.2, 0.08, 0.08, -0.4, 0.1, 0.07, 0.075, 0.2, 0.3, 0.075, 0.07, 0.0, -0.5,
            0.08,
        ];
        arm.forward_into(&q, &mut frames).unwrap();
        // Far away: the limits are active on many ticks.
        let far = Target::Position(Vector3::new(0.9, 0.4, 0.1));
        let mut pose = frames[4];
        pose.translation.vector.x += 0.02;
        let near = Target::Pose(pose);
        let v = Vector6::new(0.01, 0.0, -0.01, 0.0, 0.01, 0.0);
        // Warm up once outside the count (nothing should be lazily allocated, but be fair).
        ctl.update(&mut state, &mut scratch, &frames, &near, None, 0.05)
            .unwrap();
        let mut bad = frames.clone();
        bad[3].translation.vector.y = f64::NAN;
        let n = allocations(|| {
            for k in 0..200 {
                let target = if k % 50 < 25 { &far } else { &near };
                let vel = if k % 3 == 0 { Some(&v) } else { None };
                let dt = [0.05, 0.01, 0.2][k % 3];
                ctl.update(&mut state, &mut scratch, &frames, target, vel, dt)
                    .unwrap();
            }
        });
        assert_eq!(n, 0, "{task:?} {model:?}: {n} allocations in 200 ticks");
        assert!(state.ticks > 200);
        // The error path may format a message, but the state must stay as it was.
        let saved = state.clone();
        assert!(
            ctl.update(&mut state, &mut scratch, &bad, &near, None, 0.05)
                .is_err()
        );
        assert_eq!(state, saved);
    }
}
