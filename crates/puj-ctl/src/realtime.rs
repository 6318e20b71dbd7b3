//! `--realtime`: lock memory, ask for `SCHED_FIFO` and pin the loop's thread to one CPU. Each
//! step that the system refuses is reported with what would permit it, and the run continues.
//!
//! Applied on the loop's thread after the devices and the recorder started their threads, so
//! only the loop runs at real-time priority on the chosen CPU (`mlockall` is process-wide).

/// What `--realtime` asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RealtimeOptions {
    /// `SCHED_FIFO` priority (1–99).
    pub priority: i32,
    /// The CPU to pin the loop to; `None`: the highest-numbered CPU the process may use.
    pub cpu: Option<usize>,
    /// Whether to lock the process's memory (`mlockall`).
    pub lock_memory: bool,
}

impl Default for RealtimeOptions {
    fn default() -> Self {
        Self {
            priority: 50,
            cpu: None,
            lock_memory: true,
        }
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

/// The outcome of `--realtime`: memory lock, scheduler, CPU.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RealtimeReport {
    pub memory: Step,
    pub scheduler: Step,
    pub cpu: Step,
}

impl RealtimeReport {
    /// The three steps with their names.
    pub fn steps(&self) -> [(&'static str, &Step); 3] {
        [
            ("mlockall", &self.memory),
            ("SCHED_FIFO", &self.scheduler),
            ("CPU affinity", &self.cpu),
        ]
    }

    /// Whether every step was applied.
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
    let memory = if options.lock_memory {
        lock_memory()
    } else {
        Step::Refused("not requested".into())
    };
    // SAFETY: plain system calls on this thread with valid arguments; no memory is handed to
    // the kernel except the local structs, which outlive the calls.
    let scheduler = unsafe {
        let (lo, hi) = (
            libc::sched_get_priority_min(libc::SCHED_FIFO),
            libc::sched_get_priority_max(libc::SCHED_FIFO),
        );
        if options.priority < lo || options.priority > hi {
            Step::Refused(format!(
                "priority {} is outside [{lo}, {hi}]",
                options.priority
            ))
        } else {
            let param = libc::sched_param {
                sched_priority: options.priority,
            };
            if libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 {
                Step::Applied(format!("priority {}", options.priority))
            } else {
                let (code, text) = errno_text();
                Step::Refused(format!(
                    "priority {} not permitted ({text}){}",
                    options.priority,
                    if code == libc::EPERM {
                        "; needs CAP_SYS_NICE (setcap cap_sys_nice+ep on the binary) or an RLIMIT_RTPRIO at least this high (ulimit -r)"
                    } else {
                        ""
                    }
                ))
            }
        }
    };
    // SAFETY: as above; `cpu_set_t` is plain data, zeroed is its empty set.
    let cpu = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        let size = std::mem::size_of::<libc::cpu_set_t>();
        if libc::sched_getaffinity(0, size, &mut set) != 0 {
            let (_, text) = errno_text();
            Step::Refused(format!("cannot read the CPU set ({text})"))
        } else {
            let allowed: Vec<usize> = (0..libc::CPU_SETSIZE as usize)
                .filter(|&c| libc::CPU_ISSET(c, &set))
                .collect();
            let want = options.cpu.or(allowed.last().copied());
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
    };
    RealtimeReport {
        memory,
        scheduler,
        cpu,
    }
}

/// Applies `options`: not supported off Linux (every step refused, the run continues).
#[cfg(not(target_os = "linux"))]
pub fn apply(_options: &RealtimeOptions) -> RealtimeReport {
    let no = || Step::Refused("not supported on this operating system".into());
    RealtimeReport {
        memory: no(),
        scheduler: no(),
        cpu: no(),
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
                priority: 1000,
                cpu: Some(100_000),
                lock_memory: false,
            })
        })
        .join()
        .unwrap();
        assert!(!r.scheduler.applied());
        assert!(r.scheduler.text().contains("1000"), "{r:?}");
        assert!(!r.cpu.applied());
        assert!(r.cpu.text().contains("100000"), "{r:?}");
        assert!(!r.complete());
    }
}
