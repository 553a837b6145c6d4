//! The operating system calls of the rig, through `libc`: the monotonic clock, the
//! termination flag set by SIGINT, SIGTERM and SIGHUP, dying with the parent, CPU affinity,
//! `SCHED_FIFO` and locked memory, a thread's scheduler statistics, and signals to other
//! processes.
//!
//! Linux only (`prctl`, `sched_setaffinity`): the rig runs on Linux hosts.

use std::sync::atomic::{AtomicBool, Ordering};

/// A system call that failed, with what was asked.
#[derive(Debug, thiserror::Error)]
#[error("{what}: {source}")]
pub struct SysError {
    /// What was asked.
    pub what: String,
    /// The error the kernel gave.
    pub source: std::io::Error,
}

fn check(r: libc::c_int, what: impl FnOnce() -> String) -> Result<(), SysError> {
    if r == 0 {
        Ok(())
    } else {
        Err(SysError {
            what: what(),
            source: std::io::Error::last_os_error(),
        })
    }
}

/// Monotonic time (ns) on this host (`CLOCK_MONOTONIC`): the clock of every `sent_ns`
/// and of the realtime plant's ticks, shared by all processes of one host.
pub fn now_ns() -> u64 {
    clock_ns(libc::CLOCK_MONOTONIC)
}

/// CPU time this thread has used (ns, `CLOCK_THREAD_CPUTIME_ID`): what a cycle cost
/// in compute, without the time it was preempted.
pub fn thread_cpu_ns() -> u64 {
    clock_ns(libc::CLOCK_THREAD_CPUTIME_ID)
}

/// The kernel's clock ticks per second (`_SC_CLK_TCK`): the unit of `/proc/stat`'s times.
pub fn clock_ticks_per_second() -> u64 {
    // SAFETY: sysconf only reads a constant of the system.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    hz.max(1) as u64
}

/// The time of `clock` (ns).
fn clock_ns(clock: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec into the valid memory it is given; the
    // monotonic and the thread CPU clocks always exist on Linux, so it cannot fail.
    unsafe {
        libc::clock_gettime(clock, &mut ts);
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

static TERMINATE: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_sig: libc::c_int) {
    TERMINATE.store(true, Ordering::SeqCst);
}

/// Installs handlers for SIGINT, SIGTERM and SIGHUP (its terminal gone, as when an `ssh
/// -tt` session is closed) that set the termination flag (and nothing else: the process
/// stops at its next check of [`termination_requested`]).
pub fn install_termination_handler() {
    for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
        // SAFETY: the handler only stores to an atomic, which is async-signal-safe; the
        // sigaction struct is fully initialised (zeroed, then the handler and flags set).
        // SA_RESTART is not set, so a blocking wait returns EINTR and the caller sees the
        // flag at once.
        unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
            libc::sigemptyset(&mut sa.sa_mask);
            libc::sigaction(sig, &sa, std::ptr::null_mut());
        }
    }
}

/// Whether SIGINT, SIGTERM or SIGHUP was received.
pub fn termination_requested() -> bool {
    TERMINATE.load(Ordering::SeqCst)
}

/// Sets the termination flag, as SIGTERM would.
pub fn request_termination() {
    TERMINATE.store(true, Ordering::SeqCst);
}

/// Asks the kernel to send SIGTERM to this process when its parent dies, so no process of
/// the rig outlives `float up`. Call first thing in `main`.
pub fn die_with_parent() {
    // SAFETY: prctl(PR_SET_PDEATHSIG) only sets a flag of this process; getppid cannot fail.
    unsafe {
        libc::prctl(
            libc::PR_SET_PDEATHSIG,
            libc::SIGTERM as libc::c_ulong,
            0,
            0,
            0,
        );
        if libc::getppid() == 1 {
            // The parent died before the flag was set.
            request_termination();
        }
    }
}

/// Signals a process may be sent by [`send_signal`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Signal {
    /// Ask to stop (the rig's processes stop in order on it).
    Term,
    /// Kill at once.
    Kill,
}

/// Sends `sig` to process `pid`; false if there is no such process (it already ended).
pub fn send_signal(pid: u32, sig: Signal) -> bool {
    let s = match sig {
        Signal::Term => libc::SIGTERM,
        Signal::Kill => libc::SIGKILL,
    };
    let Ok(pid) = libc::pid_t::try_from(pid) else {
        return false;
    };
    // SAFETY: kill(2) with a pid and a signal number has no memory effects.
    unsafe { libc::kill(pid, s) == 0 }
}

/// Sends `sig` to the process group `pid` leads (a child started in a group of its
/// own): the child and whatever it started, such as a driver behind a wrapper script;
/// false if there is no such group.
pub fn signal_group(pid: u32, sig: Signal) -> bool {
    let s = match sig {
        Signal::Term => libc::SIGTERM,
        Signal::Kill => libc::SIGKILL,
    };
    let Ok(pid) = libc::pid_t::try_from(pid) else {
        return false;
    };
    // SAFETY: kill(2) with a negative pid (a group) and a signal number has no memory
    // effects.
    unsafe { libc::kill(-pid, s) == 0 }
}

/// For a child between fork and exec (`CommandExt::pre_exec`): it gets SIGTERM when the
/// parent dies, whatever program it then runs (a driver of any language). Makes only
/// async-signal-safe calls; an error if the parent is already gone.
pub fn child_dies_with_parent() -> std::io::Result<()> {
    // SAFETY: prctl(PR_SET_PDEATHSIG) only sets a flag of this process; getppid cannot
    // fail; both are async-signal-safe.
    unsafe {
        libc::prctl(
            libc::PR_SET_PDEATHSIG,
            libc::SIGTERM as libc::c_ulong,
            0,
            0,
            0,
        );
        if libc::getppid() == 1 {
            return Err(std::io::Error::other(
                "the parent died before the child started",
            ));
        }
    }
    Ok(())
}

/// The scheduler's statistics of one thread (`/proc/thread-self/schedstat`), kept open so
/// that each reading is one `pread`.
pub struct SchedStat(std::fs::File);

/// One reading of [`SchedStat`]: totals since the thread started.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SchedTimes {
    /// Time spent running on a CPU (ns), as of the thread's last switch or timer tick:
    /// for the calling thread it lags (take [`thread_cpu_ns`] for an exact figure).
    pub cpu_ns: u64,
    /// Time spent runnable on a run queue, waiting for a CPU (ns); brought up to date
    /// each time the thread gets a CPU, so exact for the calling thread.
    pub runq_ns: u64,
}

impl SchedStat {
    /// Opens the statistics of the calling thread.
    pub fn open() -> std::io::Result<Self> {
        std::fs::File::open("/proc/thread-self/schedstat").map(Self)
    }

    /// Reads the totals now (None if the file cannot be read or parsed).
    pub fn read(&self) -> Option<SchedTimes> {
        use std::os::unix::fs::FileExt;
        let mut b = [0u8; 96];
        let n = self.0.read_at(&mut b, 0).ok()?;
        let text = std::str::from_utf8(&b[..n]).ok()?;
        let mut f = text.split_ascii_whitespace().map(|x| x.parse::<u64>());
        Some(SchedTimes {
            cpu_ns: f.next()?.ok()?,
            runq_ns: f.next()?.ok()?,
        })
    }
}

/// The CPUs this thread may run on, ascending (all of 0..N if the kernel does not say).
pub fn allowed_cpus() -> Vec<usize> {
    // SAFETY: a zeroed cpu_set_t is an empty set; the kernel writes at most its size.
    let (r, set) = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        let r = libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set);
        (r, set)
    };
    if r != 0 {
        let n = std::thread::available_parallelism().map_or(1, |n| n.get());
        return (0..n).collect();
    }
    (0..libc::CPU_SETSIZE as usize)
        // SAFETY: CPU_ISSET reads the set within its size.
        .filter(|&c| unsafe { libc::CPU_ISSET(c, &set) })
        .collect()
}

/// Lowers the calling process's CPU priority by `nice` (0-19): for work that must yield
/// to the control path on a shared core (the recorder).
pub fn lower_priority(nice: i32) -> Result<(), SysError> {
    // SAFETY: sets the calling process's own nice value.
    let r = unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, nice.clamp(0, 19)) };
    check(r, || format!("nice {nice}"))
}

/// Limits every file the process writes to `bytes` (`RLIMIT_FSIZE`): a write past it
/// fails with `EFBIG` ("File too large"), as on a full disk, instead of the default
/// `SIGXFSZ` that would kill the process (it is ignored here, so the writer reports it).
pub fn limit_file_size(bytes: u64) -> Result<(), SysError> {
    // SAFETY: ignoring a signal and setting a resource limit of the calling process.
    let r = unsafe {
        if libc::signal(libc::SIGXFSZ, libc::SIG_IGN) == libc::SIG_ERR {
            -1
        } else {
            let lim = libc::rlimit {
                rlim_cur: bytes as libc::rlim_t,
                rlim_max: bytes as libc::rlim_t,
            };
            libc::setrlimit(libc::RLIMIT_FSIZE, &lim)
        }
    };
    check(r, || format!("limit files to {bytes} bytes"))
}

/// Pins the calling thread to `cpu` (threads it starts later inherit it).
pub fn pin_to_cpu(cpu: usize) -> Result<(), SysError> {
    if cpu >= libc::CPU_SETSIZE as usize {
        return Err(SysError {
            what: format!("pin to CPU {cpu}"),
            source: std::io::Error::new(std::io::ErrorKind::InvalidInput, "CPU out of range"),
        });
    }
    // SAFETY: the set is initialised empty, one bit is set within its size, and the
    // kernel only reads it.
    let r = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    check(r, || format!("pin to CPU {cpu}"))
}

/// Puts the calling thread under `SCHED_FIFO` at `priority` (1-99); threads it starts
/// later inherit it.
pub fn set_fifo(priority: u8) -> Result<(), SysError> {
    set_scheduler(libc::SCHED_FIFO, priority, || {
        format!("SCHED_FIFO at priority {priority}")
    })
}

/// Puts the calling thread under the normal time-sharing policy (`SCHED_OTHER`), below
/// every `SCHED_FIFO` thread: for work of a real-time process that must not delay its
/// tick.
pub fn set_normal() -> Result<(), SysError> {
    set_scheduler(libc::SCHED_OTHER, 0, || "SCHED_OTHER".into())
}

/// The calling thread's scheduling policy and priority (`sched_setscheduler`).
fn set_scheduler(
    policy: libc::c_int,
    priority: u8,
    what: impl FnOnce() -> String,
) -> Result<(), SysError> {
    let param = libc::sched_param {
        sched_priority: libc::c_int::from(priority),
    };
    // SAFETY: sched_setscheduler reads the valid parameter it is given.
    let r = unsafe { libc::sched_setscheduler(0, policy, &param) };
    check(r, what)
}

/// Locks the process's current and future memory in RAM (`mlockall`).
pub fn lock_memory() -> Result<(), SysError> {
    // SAFETY: mlockall takes flags only.
    let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    check(r, || "mlockall".into())
}

/// `0-3,6` style text of a CPU set.
pub fn cpu_list_text(cpus: &[usize]) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut i = 0;
    while i < cpus.len() {
        let mut j = i;
        while j + 1 < cpus.len() && cpus[j + 1] == cpus[j] + 1 {
            j += 1;
        }
        parts.push(if j > i {
            format!("{}-{}", cpus[i], cpus[j])
        } else {
            cpus[i].to_string()
        });
        i = j + 1;
    }
    if parts.is_empty() {
        "none".into()
    } else {
        parts.join(",")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedstat_counts_this_threads_cpu_time() {
        let s = SchedStat::open().unwrap();
        let a = s.read().unwrap();
        // Spin until the thread's CPU clock says 5 ms more (10 s at most): schedstat
        // must have counted them too.
        let c0 = thread_cpu_ns();
        let t = std::time::Instant::now();
        let mut x = 0u64;
        while thread_cpu_ns() < c0 + 5_000_000 && t.elapsed().as_secs() < 10 {
            x = std::hint::black_box(x.wrapping_add(1));
        }
        // A switch brings the running thread's CPU total up to date.
        std::thread::sleep(std::time::Duration::from_millis(1));
        let b = s.read().unwrap();
        assert!(b.cpu_ns >= a.cpu_ns + 4_000_000, "{a:?} -> {b:?}");
        assert!(b.runq_ns >= a.runq_ns);
    }

    #[test]
    fn this_thread_can_be_pinned_to_a_cpu_it_may_use() {
        let cpus = allowed_cpus();
        assert!(!cpus.is_empty());
        // In a thread of its own, so the test harness's other threads keep their CPUs.
        let c = cpus[cpus.len() - 1];
        let got = std::thread::spawn(move || {
            pin_to_cpu(c).unwrap();
            allowed_cpus()
        })
        .join()
        .unwrap();
        assert_eq!(got, vec![c]);
        assert!(pin_to_cpu(5000).is_err());
    }

    #[test]
    fn the_clocks_move_forward() {
        let (a, ca) = (now_ns(), thread_cpu_ns());
        let mut x = 0u64;
        for i in 0..200_000u64 {
            x = x.wrapping_mul(31).wrapping_add(i);
        }
        std::hint::black_box(x);
        assert!(now_ns() > a);
        assert!(thread_cpu_ns() > ca);
    }

    #[test]
    fn cpu_lists_read_as_ranges() {
        assert_eq!(cpu_list_text(&[0, 1, 2, 3, 6]), "0-3,6");
        assert_eq!(cpu_list_text(&[]), "none");
        assert_eq!(cpu_list_text(&[5]), "5");
    }

    #[test]
    fn a_signal_to_no_process_says_so() {
        // pid_t max is 2^22 on Linux by default; a pid beyond i32 cannot exist.
        assert!(!send_signal(u32::MAX, Signal::Term));
    }
}
