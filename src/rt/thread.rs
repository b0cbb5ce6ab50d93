//! Making the current thread fit to run the loop: SCHED_FIFO, memory
//! locked, optionally pinned, 1 ns timer slack, stack pre-faulted; and,
//! for a realtime loop, CPU idle states limited to those that wake at once
//! ([`CpuWakeLatencyRequest`]).
//!
//! Every step that the system refuses becomes an [`RtWarning`] instead of
//! an error: the estimator is still useful on a desktop or in CI without
//! privileges, only its deadlines are not guaranteed. The caller logs the
//! warnings before the loop starts (the loop itself never logs).

use std::fmt;
use std::io;

use crate::config::RtSection;

/// The PM QoS interface of the CPU idle governor (see the kernel's
/// Documentation/power/pm_qos_interface.rst).
pub const CPU_DMA_LATENCY: &str = "/dev/cpu_dma_latency";

/// The loop thread's stack: room for [`PREFAULT_STACK_BYTES`] and far
/// more than a tick uses. With `mlockall(MCL_FUTURE)` every byte of a
/// thread's stack is locked, so none is larger than its work needs.
pub const LOOP_STACK_BYTES: usize = 1024 * 1024;

/// The stack of the receive thread (its own current-thread tokio runtime
/// and one future per bus).
pub const RECEIVE_STACK_BYTES: usize = 512 * 1024;

/// The stack of the threads that only sleep, poll and write (notify,
/// record, log).
pub const HELPER_STACK_BYTES: usize = 256 * 1024;

/// One malloc arena for the whole process instead of glibc's one per
/// thread under contention: each arena reserves 64 MiB of address space,
/// which `mlockall` counts as locked (VmLck) even where it is never
/// touched. The loop never allocates, and the other threads allocate
/// rarely, so the shared arena's lock costs nothing that matters. Call it
/// before any thread is spawned.
pub fn one_malloc_arena() {
    // SAFETY: mallopt only sets a malloc parameter; no pointer involved.
    let _ = unsafe { libc::mallopt(libc::M_ARENA_MAX, 1) };
}

/// How much stack [`setup_current_thread`] touches so the loop never
/// page-faults on it: far more than a tick uses, a quarter of
/// [`LOOP_STACK_BYTES`].
pub const PREFAULT_STACK_BYTES: usize = 256 * 1024;

/// A step of the setup that the system refused.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum RtWarning {
    /// SCHED_FIFO at `requested` was not permitted; the loop runs at
    /// `granted` (the RLIMIT_RTPRIO ceiling) or, when `None`, under the
    /// normal scheduler.
    FifoNotPermitted { requested: i32, granted: Option<i32> },
    /// SCHED_FIFO failed for another reason.
    FifoFailed { priority: i32, errno: i32 },
    /// mlockall failed: page faults may delay ticks.
    MemoryNotLocked { errno: i32 },
    /// The CPU could not be used for pinning.
    NotPinned { cpu: usize, errno: i32 },
    /// PR_SET_TIMERSLACK failed: a non-realtime loop wakes up to 50 µs late.
    TimerSlack { errno: i32 },
    /// /dev/cpu_dma_latency could not be held: idle CPUs may sleep in
    /// states that take tens of microseconds to leave.
    CpuIdleNotLimited { errno: i32 },
}

fn strerror(errno: i32) -> String {
    io::Error::from_raw_os_error(errno).to_string()
}

impl fmt::Display for RtWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RtWarning::FifoNotPermitted { requested, granted: Some(g) } => write!(
                f,
                "[rt] priority = {requested}: SCHED_FIFO at {requested} not permitted, running at {g} \
                 (RLIMIT_RTPRIO); grant CAP_SYS_NICE or LimitRTPRIO={requested}"
            ),
            RtWarning::FifoNotPermitted { requested, granted: None } => write!(
                f,
                "[rt] priority = {requested}: SCHED_FIFO not permitted, the loop runs under the normal \
                 scheduler and may miss deadlines; grant CAP_SYS_NICE or LimitRTPRIO={requested}"
            ),
            RtWarning::FifoFailed { priority, errno } => {
                write!(f, "[rt] priority = {priority}: SCHED_FIFO failed: {}", strerror(*errno))
            }
            RtWarning::MemoryNotLocked { errno } => write!(
                f,
                "[rt] lock_memory: mlockall failed ({}), page faults may delay ticks; grant CAP_IPC_LOCK \
                 or LimitMEMLOCK=infinity",
                strerror(*errno)
            ),
            RtWarning::NotPinned { cpu, errno } => {
                write!(f, "[rt] cpu = {cpu}: cannot pin the loop thread: {}", strerror(*errno))
            }
            RtWarning::TimerSlack { errno } => {
                write!(f, "[rt] cannot set the loop thread's timer slack: {}", strerror(*errno))
            }
            RtWarning::CpuIdleNotLimited { errno } => write!(
                f,
                "{CPU_DMA_LATENCY}: {}; idle CPUs may sleep in deep states and wake the loop late \
                 unless idle states are limited system-wide",
                strerror(*errno)
            ),
        }
    }
}

/// The scheduling the loop thread got.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scheduling {
    Fifo(i32),
    /// SCHED_OTHER: `priority = 0`, or SCHED_FIFO was refused.
    Normal,
}

/// What the setup achieved, and what it could not.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ThreadSetup {
    pub scheduling: Scheduling,
    pub memory_locked: bool,
    pub cpu: Option<usize>,
    /// The CPU wake-up latency held through [`CPU_DMA_LATENCY`], µs.
    pub cpu_wake_latency_us: Option<u32>,
    /// Why a realtime loop holds no wake-up latency, if it does not.
    pub idle_not_limited: Option<RtWarning>,
    pub warnings: Vec<RtWarning>,
}

impl ThreadSetup {
    /// Logs each warning through tracing (the caller's subscriber).
    pub fn log_warnings(&self) {
        for w in &self.warnings {
            tracing::warn!("{w}");
        }
    }
}

/// Sets up the calling thread for the loop, in the order that matters:
/// pin first (so the stack and the pages locked next are local to that
/// CPU's node), then timer slack, SCHED_FIFO, mlockall, and last the stack
/// pre-fault, which mlockall's MCL_FUTURE then keeps resident.
pub fn setup_current_thread(rt: &RtSection) -> ThreadSetup {
    let mut warnings = Vec::new();

    let cpu = rt.cpu.and_then(|cpu| match pin_to_cpu(cpu) {
        Ok(()) => Some(cpu),
        Err(errno) => {
            warnings.push(RtWarning::NotPinned { cpu, errno });
            None
        }
    });

    // A SCHED_OTHER thread's sleeps may be extended by up to the timer
    // slack (50 µs by default) for the sake of timer coalescing; the kernel
    // ignores the slack of realtime threads, but the fallback needs it.
    if let Err(e) = nix::sys::prctl::set_timerslack(1) {
        warnings.push(RtWarning::TimerSlack { errno: e as i32 });
    }

    let scheduling = if rt.priority > 0 {
        match set_fifo(rt.priority) {
            Ok(()) => Scheduling::Fifo(rt.priority),
            Err(libc::EPERM) => {
                // An unprivileged user may still have an RLIMIT_RTPRIO
                // below the configured priority: use what it allows.
                let ceiling = rtprio_limit().filter(|&c| c > 0 && c < rt.priority);
                let granted = ceiling.filter(|&c| set_fifo(c).is_ok());
                warnings.push(RtWarning::FifoNotPermitted { requested: rt.priority, granted });
                granted.map_or(Scheduling::Normal, Scheduling::Fifo)
            }
            Err(errno) => {
                warnings.push(RtWarning::FifoFailed { priority: rt.priority, errno });
                Scheduling::Normal
            }
        }
    } else {
        Scheduling::Normal
    };

    let memory_locked = rt.lock_memory && {
        use nix::sys::mman::{MlockAllFlags, mlockall};
        match mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE) {
            Ok(()) => true,
            Err(e) => {
                warnings.push(RtWarning::MemoryNotLocked { errno: e as i32 });
                false
            }
        }
    };

    prefault_stack();

    ThreadSetup {
        scheduling,
        memory_locked,
        cpu,
        cpu_wake_latency_us: None,
        idle_not_limited: None,
        warnings,
    }
}

/// A PM QoS request that keeps every CPU out of idle states slower to
/// leave than `max_us`, for as long as it is held (the kernel drops it
/// when the file is closed). With 0, an idle CPU polls instead of halting,
/// so the timer interrupt that ends the loop's sleep is taken at once —
/// what cyclictest does by default, and worth tens of microseconds on a
/// virtual machine (haltpoll) or a laptop-class CPU. It costs power:
/// idle CPUs spin. The file is root's by default; a sandboxed service
/// gets a [`RtWarning::CpuIdleNotLimited`] instead, which the loop reports
/// at info (`ThreadSetup::idle_not_limited`).
#[derive(Debug)]
pub struct CpuWakeLatencyRequest {
    _file: std::fs::File,
    max_us: u32,
}

impl CpuWakeLatencyRequest {
    /// Opens [`CPU_DMA_LATENCY`] and writes `max_us` (a binary i32).
    pub fn hold(max_us: u32) -> Result<CpuWakeLatencyRequest, RtWarning> {
        use std::io::Write;
        let warn = |e: io::Error| RtWarning::CpuIdleNotLimited { errno: e.raw_os_error().unwrap_or(0) };
        let mut file = std::fs::OpenOptions::new().write(true).open(CPU_DMA_LATENCY).map_err(warn)?;
        let value = i32::try_from(max_us).unwrap_or(i32::MAX);
        file.write_all(&value.to_ne_bytes()).map_err(warn)?;
        Ok(CpuWakeLatencyRequest { _file: file, max_us })
    }

    pub fn max_us(&self) -> u32 {
        self.max_us
    }
}

/// SCHED_FIFO at `priority` for the calling thread; the error number on failure.
pub fn set_fifo(priority: i32) -> Result<(), i32> {
    let param = libc::sched_param { sched_priority: priority };
    // SAFETY: the calling thread's own handle and a valid sched_param;
    // pthread_setschedparam returns the error number.
    match unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) } {
        0 => Ok(()),
        e => Err(e),
    }
}

fn rtprio_limit() -> Option<i32> {
    let (soft, _hard) = nix::sys::resource::getrlimit(nix::sys::resource::Resource::RLIMIT_RTPRIO).ok()?;
    Some(soft.min(99) as i32)
}

/// Pins the calling thread to `cpu` (the receive thread's `[rt] rx_cpu`);
/// the errno when refused.
pub fn pin_to_cpu(cpu: usize) -> Result<(), i32> {
    use nix::sched::{CpuSet, sched_setaffinity};
    let mut set = CpuSet::new();
    set.set(cpu).map_err(|e| e as i32)?;
    // Pid 0: the calling thread.
    sched_setaffinity(nix::unistd::Pid::from_raw(0), &set).map_err(|e| e as i32)
}

/// Touches [`PREFAULT_STACK_BYTES`] of stack below the caller's frame (or
/// half the thread's stack, if that is smaller), so that the pages the
/// loop will use are mapped, and locked by MCL_FUTURE, before it starts.
#[inline(never)]
fn prefault_stack() {
    let bytes = PREFAULT_STACK_BYTES.min(stack_size().map_or(PREFAULT_STACK_BYTES, |s| s / 2));
    // One page per frame of a recursion: a single array would do as well
    // but cannot be sized at run time.
    touch(bytes.div_ceil(4096));
}

/// Zeroes one page-sized frame per level; the frame is still read after
/// the recursive call, so no level can be turned into a jump.
#[inline(never)]
fn touch(pages: usize) -> u8 {
    let mut page = [0u8; 4096];
    std::hint::black_box(&mut page);
    let below = if pages > 1 { touch(pages - 1) } else { 0 };
    std::hint::black_box(page[page.len() - 1].wrapping_add(below))
}

/// The calling thread's stack size, when the system says.
fn stack_size() -> Option<usize> {
    // SAFETY: pthread_getattr_np initialises `attr`, which is destroyed
    // after the stack is read from it.
    unsafe {
        let mut attr: libc::pthread_attr_t = std::mem::zeroed();
        if libc::pthread_getattr_np(libc::pthread_self(), &mut attr) != 0 {
            return None;
        }
        let mut addr: *mut libc::c_void = std::ptr::null_mut();
        let mut size: libc::size_t = 0;
        let r = libc::pthread_attr_getstack(&attr, &mut addr, &mut size);
        libc::pthread_attr_destroy(&mut attr);
        (r == 0).then_some(size)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn priority_zero_runs_under_the_normal_scheduler_without_warnings() {
        let rt =
            RtSection { period_us: 1000, priority: 0, cpu: None, lock_memory: false, ..RtSection::default() };
        let setup = std::thread::spawn(move || setup_current_thread(&rt)).join().unwrap();
        assert_eq!(setup.scheduling, Scheduling::Normal);
        assert!(!setup.memory_locked);
        assert!(setup.warnings.is_empty(), "{:?}", setup.warnings);
    }

    #[test]
    fn an_impossible_cpu_is_a_warning_not_an_error() {
        let rt = RtSection {
            period_us: 1000,
            priority: 0,
            cpu: Some(100_000),
            lock_memory: false,
            ..RtSection::default()
        };
        let setup = std::thread::spawn(move || setup_current_thread(&rt)).join().unwrap();
        assert_eq!(setup.cpu, None);
        assert!(matches!(setup.warnings[..], [RtWarning::NotPinned { cpu: 100_000, .. }]));
        assert!(setup.warnings[0].to_string().contains("cpu = 100000"));
    }

    #[test]
    fn warnings_name_the_key_and_the_remedy() {
        let w = RtWarning::FifoNotPermitted { requested: 80, granted: None };
        assert!(w.to_string().contains("[rt] priority = 80") && w.to_string().contains("LimitRTPRIO"));
        let w = RtWarning::MemoryNotLocked { errno: libc::ENOMEM };
        assert!(w.to_string().contains("lock_memory") && w.to_string().contains("LimitMEMLOCK"));
    }
}
