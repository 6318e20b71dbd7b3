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

/// Applies `options` to the calling thread (memory: the whole process).
#[cfg(target_os = "linux")]
pub fn apply(options: &RealtimeOptions) -> RealtimeReport {
    // SAFETY: plain system calls on this process/thread with valid arguments; no memory is
    // handed to the kernel except the local structs, which outlive the calls.
    let memory = unsafe {
        if !options.lock_memory {
            Step::Refused("not requested".into())
        } else if libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) == 0 {
            Step::Applied("memory locked (current and future pages)".into())
        } else {
            let (code, text) = errno_text();
            Step::Refused(format!(
                "not permitted ({text}){}",
                if code == libc::EPERM || code == libc::ENOMEM {
                    "; needs CAP_IPC_LOCK or a larger RLIMIT_MEMLOCK (ulimit -l)"
                } else {
                    ""
                }
            ))
        }
    };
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
                Step::Applied(format!("SCHED_FIFO priority {}", options.priority))
            } else {
                let (code, text) = errno_text();
                Step::Refused(format!(
                    "SCHED_FIFO priority {} not permitted ({text}){}",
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
