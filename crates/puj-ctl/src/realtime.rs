//! The loop thread's real-time options, each on its own (`--mlock`, `--rt-priority`, `--cpu`)
//! or all three (`--realtime`): lock memory, ask for `SCHED_FIFO`, pin the loop's thread to one
//! CPU. Each step that the system refuses is reported with what would permit it, and the run
//! continues. Also the loop thread's CPU use over a run ([`ThreadUsage`]), the cost of a wait
//! that spins.
//!
//! Applied on the loop's thread after the devices and the recorder started their threads, so
//! only the loop runs at real-time priority on the chosen CPU (`mlockall` is process-wide).

/// Which CPU to pin the loop to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pin {
    /// The highest-numbered CPU the process may use.
    Highest,
    /// This CPU.
    Cpu(usize),
}

/// What to apply; each step only when asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RealtimeOptions {
    /// Lock the process's memory (`mlockall`).
    pub lock_memory: bool,
    /// `SCHED_FIFO` at this priority (1–99).
    pub priority: Option<i32>,
    /// Pin the loop's thread.
    pub cpu: Option<Pin>,
}

impl RealtimeOptions {
    /// What `--realtime` asks for: all three, `SCHED_FIFO` at `priority`, pinned to `cpu`
    /// (default the highest-numbered allowed CPU).
    pub fn all(priority: i32, cpu: Option<usize>) -> Self {
        Self {
            lock_memory: true,
            priority: Some(priority),
            cpu: Some(cpu.map_or(Pin::Highest, Pin::Cpu)),
        }
    }

    /// Whether any step is asked for.
    pub fn any(&self) -> bool {
        self.lock_memory || self.priority.is_some() || self.cpu.is_some()
    }
}

/// The outcome of one step.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Step {
    /// Done; what was set.
    Applied(String),
    /// Refused or impossible; why, and what would permit it.
    Refused(String),
}

impl Step {
    /// Whether the step was applied.
    pub fn applied(&self) -> bool {
        matches!(self, Self::Applied(_))
    }

    /// The text.
    pub fn text(&self) -> &str {
        match self {
            Self::Applied(s) | Self::Refused(s) => s,
        }
    }
}

/// The outcome of the steps asked for (`None`: not asked for).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RealtimeReport {
    pub memory: Option<Step>,
    pub scheduler: Option<Step>,
    pub cpu: Option<Step>,
}

impl RealtimeReport {
    /// The steps asked for, with their names.
    pub fn steps(&self) -> Vec<(&'static str, &Step)> {
        [
            ("mlockall", &self.memory),
            ("SCHED_FIFO", &self.scheduler),
            ("CPU affinity", &self.cpu),
        ]
        .into_iter()
        .filter_map(|(name, s)| s.as_ref().map(|s| (name, s)))
        .collect()
    }

    /// Whether every step asked for was applied.
    pub fn complete(&self) -> bool {
        self.steps().iter().all(|(_, s)| s.applied())
    }
}

#[cfg(target_os = "linux")]
fn errno_text() -> (i32, String) {
    let e = std::io::Error::last_os_error();
    (e.raw_os_error().unwrap_or(0), e.to_string())
}

/// Whether this process holds `CAP_IPC_LOCK` (bit 14 of `CapEff` in `/proc/self/status`):
/// then `RLIMIT_MEMLOCK` does not bound what it locks.
#[cfg(target_os = "linux")]
fn has_ipc_lock() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("CapEff:"))
                .and_then(|v| u64::from_str_radix(v.trim(), 16).ok())
        })
        .is_some_and(|caps| caps & (1 << 14) != 0)
}

/// Locks the process's memory. Future pages too (`MCL_FUTURE`) only when nothing bounds the
/// locked total (`CAP_IPC_LOCK`, or an unlimited `RLIMIT_MEMLOCK` after raising the soft limit
/// to the hard one): under a finite limit, locking future pages would make later allocations
/// of the recorder and drivers fail once the limit is reached. Then only the current pages are
/// locked — everything the loop touches, since it allocates nothing after start-up.
#[cfg(target_os = "linux")]
fn lock_memory() -> Step {
    // SAFETY: getrlimit/setrlimit/mlockall with valid pointers to local structs.
    unsafe {
        let mut lim: libc::rlimit = std::mem::zeroed();
        let unlimited = if libc::getrlimit(libc::RLIMIT_MEMLOCK, &mut lim) == 0 {
            if lim.rlim_cur != lim.rlim_max {
                let raised = libc::rlimit {
                    rlim_cur: lim.rlim_max,
                    rlim_max: lim.rlim_max,
                };
                if libc::setrlimit(libc::RLIMIT_MEMLOCK, &raised) == 0 {
                    lim = raised;
                }
            }
            lim.rlim_cur == libc::RLIM_INFINITY
        } else {
            false
        };
        let future = unlimited || has_ipc_lock();
        let flags = if future {
            libc::MCL_CURRENT | libc::MCL_FUTURE
        } else {
            libc::MCL_CURRENT
        };
        if libc::mlockall(flags) == 0 {
            if future {
                Step::Applied("memory locked (current and future pages)".into())
            } else {
                Step::Applied(format!(
                    "current pages locked; future pages not (RLIMIT_MEMLOCK {} KiB without CAP_IPC_LOCK; the loop allocates nothing after start-up)",
                    lim.rlim_cur / 1024
                ))
            }
        } else {
            let (code, text) = errno_text();
            Step::Refused(format!(
                "not permitted ({text}){}",
                if code == libc::EPERM || code == libc::ENOMEM {
                    format!(
                        "; needs CAP_IPC_LOCK or an RLIMIT_MEMLOCK (ulimit -l) above the {} KiB allowed",
                        lim.rlim_cur / 1024
                    )
                } else {
                    String::new()
                }
            ))
        }
    }
}

/// Applies `options` to the calling thread (memory: the whole process).
#[cfg(target_os = "linux")]
pub fn apply(options: &RealtimeOptions) -> RealtimeReport {
    RealtimeReport {
        memory: options.lock_memory.then(lock_memory),
        scheduler: options.priority.map(fifo),
        cpu: options.cpu.map(pin),
    }
}

/// `SCHED_FIFO` at `priority` for the calling thread.
#[cfg(target_os = "linux")]
fn fifo(priority: i32) -> Step {
    // SAFETY: plain system calls on this thread with valid arguments; no memory is handed to
    // the kernel except the local struct, which outlives the call.
    unsafe {
        let (lo, hi) = (
            libc::sched_get_priority_min(libc::SCHED_FIFO),
            libc::sched_get_priority_max(libc::SCHED_FIFO),
        );
        if priority < lo || priority > hi {
            return Step::Refused(format!("priority {priority} is outside [{lo}, {hi}]"));
        }
        let param = libc::sched_param {
            sched_priority: priority,
        };
        if libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 {
            Step::Applied(format!("priority {priority}"))
        } else {
            let (code, text) = errno_text();
            Step::Refused(format!(
                "priority {priority} not permitted ({text}){}",
                if code == libc::EPERM {
                    "; needs CAP_SYS_NICE (setcap cap_sys_nice+ep on the binary) or an RLIMIT_RTPRIO at least this high (ulimit -r)"
                } else {
                    ""
                }
            ))
        }
    }
}

/// Pins the calling thread to one CPU.
#[cfg(target_os = "linux")]
fn pin(which: Pin) -> Step {
    // SAFETY: as above; `cpu_set_t` is plain data, zeroed is its empty set.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        let size = std::mem::size_of::<libc::cpu_set_t>();
        if libc::sched_getaffinity(0, size, &mut set) != 0 {
            let (_, text) = errno_text();
            return Step::Refused(format!("cannot read the CPU set ({text})"));
        }
        let allowed: Vec<usize> = (0..libc::CPU_SETSIZE as usize)
            .filter(|&c| libc::CPU_ISSET(c, &set))
            .collect();
        let want = match which {
            Pin::Cpu(c) => Some(c),
            Pin::Highest => allowed.last().copied(),
        };
        match want {
            Some(c) if allowed.contains(&c) => {
                let mut one: libc::cpu_set_t = std::mem::zeroed();
                libc::CPU_SET(c, &mut one);
                if libc::sched_setaffinity(0, size, &one) == 0 {
                    Step::Applied(format!("pinned to CPU {c}"))
                } else {
                    let (_, text) = errno_text();
                    Step::Refused(format!("CPU {c} refused ({text})"))
                }
            }
            Some(c) => Step::Refused(format!(
                "CPU {c} is not one this process may use ({allowed:?})"
            )),
            None => Step::Refused("no CPU in this process's set".into()),
        }
    }
}

/// Applies `options`: not supported off Linux (every step refused, the run continues).
#[cfg(not(target_os = "linux"))]
pub fn apply(options: &RealtimeOptions) -> RealtimeReport {
    let no = || Step::Refused("not supported on this operating system".into());
    RealtimeReport {
        memory: options.lock_memory.then(no),
        scheduler: options.priority.map(|_| no()),
        cpu: options.cpu.map(|_| no()),
    }
}

/// The calling thread's CPU time and context switches (`getrusage(RUSAGE_THREAD)`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ThreadUsage {
    /// User + system CPU time (s).
    pub cpu_s: f64,
    /// Times the thread gave up its CPU (slept, waited).
    pub voluntary_switches: u64,
    /// Times the scheduler took its CPU away (preempted).
    pub involuntary_switches: u64,
}

impl ThreadUsage {
    /// Now, for the calling thread; `None` off Linux or if the call fails.
    pub fn now() -> Option<Self> {
        #[cfg(target_os = "linux")]
        {
            // SAFETY: getrusage with a valid pointer to a local struct.
            let mut u: libc::rusage = unsafe { std::mem::zeroed() };
            if unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut u) } != 0 {
                return None;
            }
            let s = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
            Some(Self {
                cpu_s: s(u.ru_utime) + s(u.ru_stime),
                voluntary_switches: u.ru_nvcsw as u64,
                involuntary_switches: u.ru_nivcsw as u64,
            })
        }
        #[cfg(not(target_os = "linux"))]
        None
    }

    /// What was used between `earlier` and `self`.
    pub fn since(&self, earlier: &Self) -> Self {
        Self {
            cpu_s: self.cpu_s - earlier.cpu_s,
            voluntary_switches: self.voluntary_switches - earlier.voluntary_switches,
            involuntary_switches: self.involuntary_switches - earlier.involuntary_switches,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_impossible_priority_and_cpu_are_refused_with_the_reason_and_nothing_breaks() {
        // Run on a thread of its own: whatever is applied stays on that thread.
        let r = std::thread::spawn(|| {
            apply(&RealtimeOptions {
                lock_memory: false,
                priority: Some(1000),
                cpu: Some(Pin::Cpu(100_000)),
            })
        })
        .join()
        .unwrap();
        let scheduler = r.scheduler.as_ref().unwrap();
        assert!(!scheduler.applied());
        assert!(scheduler.text().contains("1000"), "{r:?}");
        let cpu = r.cpu.as_ref().unwrap();
        assert!(!cpu.applied());
        assert!(cpu.text().contains("100000"), "{r:?}");
        assert!(r.memory.is_none());
        assert!(!r.complete());
        let names: Vec<_> = r.steps().iter().map(|(n, _)| *n).collect();
        assert_eq!(names, ["SCHED_FIFO", "CPU affinity"]);
    }

    /// Each option alone applies (or refuses) that step only.
    #[test]
    fn each_step_is_applied_only_when_asked_for() {
        let r = std::thread::spawn(|| {
            apply(&RealtimeOptions {
                cpu: Some(Pin::Highest),
                ..RealtimeOptions::default()
            })
        })
        .join()
        .unwrap();
        assert!(r.memory.is_none() && r.scheduler.is_none());
        // Pinning to a CPU of the process's own set is always permitted.
        let cpu = r.cpu.as_ref().unwrap();
        assert!(
            cpu.applied() && cpu.text().starts_with("pinned to CPU "),
            "{r:?}"
        );
        assert!(r.complete());
        let none = apply(&RealtimeOptions::default());
        assert!(none.steps().is_empty() && !RealtimeOptions::default().any());
        assert_eq!(
            RealtimeOptions::all(50, None),
            RealtimeOptions {
                lock_memory: true,
                priority: Some(50),
                cpu: Some(Pin::Highest)
            }
        );
    }

    /// A thread that spins for a while used CPU time; one that sleeps as long used little of it
    /// and gave its CPU up.
    #[cfg(target_os = "linux")]
    #[test]
    fn thread_usage_tells_spinning_from_sleeping() {
        let measure = |spin: bool| {
            std::thread::spawn(move || {
                let a = ThreadUsage::now().unwrap();
                let t = std::time::Instant::now();
                while t.elapsed() < std::time::Duration::from_millis(60) {
                    if spin {
                        std::hint::spin_loop();
                    } else {
                        std::thread::sleep(std::time::Duration::from_millis(5));
                    }
                }
                ThreadUsage::now().unwrap().since(&a)
            })
            .join()
            .unwrap()
        };
        let (spun, slept) = (measure(true), measure(false));
        assert!(spun.cpu_s > slept.cpu_s, "{spun:?} vs {slept:?}");
        assert!(slept.voluntary_switches >= 10, "{slept:?}");
    }
}
