//! The optional real-time mode of the robot threads (`deploy run --realtime`): SCHED_FIFO
//! priority, locked memory (`mlockall`), CPU affinity, and an absolute-deadline sleeper
//! (`clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)` to the deadline − a short spin, then a
//! spin on the monotonic clock).
//!
//! [`enter`] applies a [`RealtimeRequest`] to the calling thread and returns a
//! [`RealtimeGuard`] whose [`RealtimeReport`] says what actually took effect; dropping the
//! guard puts the thread (and the process's memory locking) back as it was.
//!
//! All or nothing for the scheduling part: a request that is invalid (priority outside
//! 1–99, a CPU that does not exist or that this process may not use) or that the OS refuses
//! (no root / CAP_SYS_NICE, `ulimit -r` too low) leaves the thread in normal mode, with one
//! `warn!` line and the reason in the report. Locking memory is best effort on top of a
//! granted SCHED_FIFO: without CAP_IPC_LOCK or an unlimited `ulimit -l` it is skipped
//! (`MCL_FUTURE` under a finite limit would make later allocations fail), reported, and
//! counted in the same single `warn!` line. Linux only; elsewhere every request is refused
//! as not supported (normal mode).

use serde::Serialize;
use std::time::{Duration, Instant};
use thiserror::Error;

/// Highest SCHED_FIFO priority accepted (Linux: 1–99).
pub const MAX_PRIORITY: i32 = 99;
/// Longest spin accepted before a deadline (µs): one 1 kHz period.
pub const MAX_SPIN_US: u32 = 1000;
/// How far below the 1 kHz thread the policy thread runs ([`RealtimeRequest::policy_thread`]).
pub const POLICY_PRIORITY_GAP: i32 = 10;

/// What real-time treatment to ask for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct RealtimeRequest {
    /// SCHED_FIFO priority (1–99; higher runs first).
    pub priority: i32,
    /// Pin the thread to this CPU (None: wherever the process may run).
    pub cpu: Option<usize>,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`: no page faults on the loop's memory.
    pub lock_memory: bool,
    /// The sleeper wakes this long before a deadline and spins the rest (µs).
    pub spin_us: u32,
}

impl Default for RealtimeRequest {
    /// Priority 80, no pinning, memory locked, 50 µs spin.
    fn default() -> Self {
        Self {
            priority: 80,
            cpu: None,
            lock_memory: true,
            spin_us: 50,
        }
    }
}

/// The real-time flags of `deploy run` and `bench-robot` (`--rt-priority`, `--rt-cpu`,
/// `--rt-spin-us`), flattened into their clap arguments.
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct RealtimeArgs {
    /// SCHED_FIFO priority of the 1 kHz thread in real-time mode (the policy thread runs
    /// 10 below).
    #[arg(long, default_value_t = 80, value_parser = clap::value_parser!(i32).range(1..=99))]
    pub rt_priority: i32,
    /// Pin the 1 kHz thread to this CPU in real-time mode.
    #[arg(long)]
    pub rt_cpu: Option<usize>,
    /// Spin before each 1 kHz deadline in real-time mode (µs).
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u32).range(0..=1000))]
    pub rt_spin_us: u32,
}

impl RealtimeArgs {
    /// The request these flags make (memory locked).
    pub fn request(&self) -> RealtimeRequest {
        RealtimeRequest {
            priority: self.rt_priority,
            cpu: self.rt_cpu,
            lock_memory: true,
            spin_us: self.rt_spin_us,
        }
    }
}

impl RealtimeRequest {
    /// The spin before each deadline.
    pub fn spin(&self) -> Duration {
        Duration::from_micros(self.spin_us as u64)
    }

    /// Checks that do not need the OS: priority range, CPU index, spin length.
    pub fn validate(&self) -> Result<(), RealtimeRefusal> {
        if !(1..=MAX_PRIORITY).contains(&self.priority) {
            return Err(RealtimeRefusal::Priority(self.priority));
        }
        if let Some(cpu) = self.cpu {
            if cpu >= MAX_CPUS {
                return Err(RealtimeRefusal::CpuIndex(cpu));
            }
        }
        if self.spin_us > MAX_SPIN_US {
            return Err(RealtimeRefusal::Spin(self.spin_us));
        }
        Ok(())
    }

    /// What the 100 Hz policy thread asks for when this request was granted to the 1 kHz
    /// thread: SCHED_FIFO [`POLICY_PRIORITY_GAP`] below it (at least 1), so the 1 kHz tick
    /// preempts inference but a training run beside the robot (SCHED_OTHER) cannot delay
    /// the policy output into a stale-policy fault; not pinned (on a 2-core box the kernel
    /// can run inference on the other core instead of between two ticks); no memory
    /// locking of its own (`mlockall` is process-wide); no spin (a 10 ms period with a
    /// 3-period timeout does not need one). None when the 1 kHz priority is 1 (no room
    /// below it: the policy thread stays normal).
    pub fn policy_thread(&self) -> Option<RealtimeRequest> {
        (self.priority > 1).then(|| RealtimeRequest {
            priority: (self.priority - POLICY_PRIORITY_GAP).max(1),
            cpu: None,
            lock_memory: false,
            spin_us: 0,
        })
    }
}

/// Why (part of) a request did not take effect.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum RealtimeRefusal {
    /// Priority outside 1–99.
    #[error("SCHED_FIFO priority {0} outside 1-99")]
    Priority(i32),
    /// CPU index beyond what a CPU set can hold.
    #[error("CPU {0} is beyond what a CPU set can hold")]
    CpuIndex(usize),
    /// CPU not in the set this process may run on.
    #[error("CPU {0} is not among the CPUs this process may use ({1})")]
    CpuNotAllowed(usize, String),
    /// Spin longer than one period.
    #[error("spin of {0} us longer than one 1 kHz period (1000 us)")]
    Spin(u32),
    /// A system call failed.
    #[error("{call} failed: {error}{hint}")]
    Os {
        /// The call.
        call: &'static str,
        /// The OS error.
        error: String,
        /// How to allow it (may be empty).
        hint: &'static str,
    },
    /// Memory locking would risk later allocation failures.
    #[error("memory not locked: RLIMIT_MEMLOCK is {0} KiB and no CAP_IPC_LOCK (MCL_FUTURE under a finite limit makes later allocations fail; raise `ulimit -l` to unlimited or LimitMEMLOCK=infinity)")]
    MemlockLimit(u64),
    /// Not Linux.
    #[error("real-time mode is only supported on Linux")]
    Unsupported,
}

/// The scheduling a thread actually ran with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum RealtimeMode {
    /// The OS's default time sharing (SCHED_OTHER), relative sleeps.
    Normal,
    /// SCHED_FIFO with the absolute-deadline sleeper.
    Realtime,
}

impl RealtimeMode {
    /// `"normal"` or `"realtime"`.
    pub fn name(self) -> &'static str {
        match self {
            RealtimeMode::Normal => "normal",
            RealtimeMode::Realtime => "realtime",
        }
    }
}

/// What took effect on one thread.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct RealtimeReport {
    /// What was asked for (None: normal mode was asked for).
    pub requested: Option<RealtimeRequest>,
    /// What ran.
    pub mode: RealtimeMode,
    /// SCHED_FIFO priority in effect.
    pub priority: Option<i32>,
    /// CPU the thread is pinned to.
    pub cpu: Option<usize>,
    /// Process memory locked by this request.
    pub mlock: bool,
    /// Spin before each deadline in effect (µs).
    pub spin_us: Option<u32>,
    /// Why (part of) the request did not take effect.
    pub refused: Option<String>,
}

impl RealtimeReport {
    /// Normal mode, nothing asked for.
    pub fn normal() -> Self {
        Self {
            requested: None,
            mode: RealtimeMode::Normal,
            priority: None,
            cpu: None,
            mlock: false,
            spin_us: None,
            refused: None,
        }
    }

    fn refused(req: &RealtimeRequest, why: &RealtimeRefusal) -> Self {
        Self {
            requested: Some(*req),
            refused: Some(why.to_string()),
            ..Self::normal()
        }
    }
}

/// The real-time treatment of the calling thread, undone on drop (scheduling policy and
/// priority, CPU affinity, memory locking). Not `Send`: it belongs to the thread it was
/// entered on.
pub struct RealtimeGuard {
    report: RealtimeReport,
    #[cfg(target_os = "linux")]
    restore: Option<linux::Saved>,
    _not_send: std::marker::PhantomData<*const ()>,
}

impl RealtimeGuard {
    /// What took effect.
    pub fn report(&self) -> &RealtimeReport {
        &self.report
    }

    /// True when SCHED_FIFO is in effect.
    pub fn is_realtime(&self) -> bool {
        self.report.mode == RealtimeMode::Realtime
    }

    /// The spin before each deadline when real-time (None: normal mode, relative sleeps).
    pub fn spin(&self) -> Option<Duration> {
        self.is_realtime()
            .then(|| Duration::from_micros(self.report.spin_us.unwrap_or(0) as u64))
    }

    fn normal(report: RealtimeReport) -> Self {
        Self {
            report,
            #[cfg(target_os = "linux")]
            restore: None,
            _not_send: std::marker::PhantomData,
        }
    }
}

impl Drop for RealtimeGuard {
    fn drop(&mut self) {
        #[cfg(target_os = "linux")]
        if let Some(s) = self.restore.take() {
            linux::restore(&s);
        }
    }
}

/// CPU indices a CPU set can hold.
#[cfg(target_os = "linux")]
const MAX_CPUS: usize = libc::CPU_SETSIZE as usize;
/// CPU indices a CPU set can hold.
#[cfg(not(target_os = "linux"))]
const MAX_CPUS: usize = 1024;

/// Apply `req` to the calling thread (None: normal mode, nothing changes). Never fails: a
/// refusal is one `warn!` line and a report in normal mode (or, for memory locking only,
/// in real-time mode without the lock).
pub fn enter(req: Option<&RealtimeRequest>) -> RealtimeGuard {
    let Some(req) = req else {
        return RealtimeGuard::normal(RealtimeReport::normal());
    };
    let guard = enter_checked(req);
    let r = &guard.report;
    match (&r.refused, r.mode) {
        (Some(why), RealtimeMode::Normal) => tracing::warn!(
            thread = std::thread::current().name(),
            reason = %why,
            "real-time mode refused: running in normal mode"
        ),
        (Some(why), RealtimeMode::Realtime) => tracing::warn!(
            thread = std::thread::current().name(),
            priority = r.priority,
            cpu = r.cpu,
            reason = %why,
            "real-time mode on, but memory not locked"
        ),
        (None, _) => tracing::info!(
            thread = std::thread::current().name(),
            priority = r.priority,
            cpu = r.cpu,
            mlock = r.mlock,
            spin_us = r.spin_us,
            "real-time mode on (SCHED_FIFO)"
        ),
    }
    guard
}

fn enter_checked(req: &RealtimeRequest) -> RealtimeGuard {
    if let Err(why) = req.validate() {
        return RealtimeGuard::normal(RealtimeReport::refused(req, &why));
    }
    #[cfg(target_os = "linux")]
    {
        linux::enter(req)
    }
    #[cfg(not(target_os = "linux"))]
    {
        RealtimeGuard::normal(RealtimeReport::refused(req, &RealtimeRefusal::Unsupported))
    }
}

/// Sleep until `deadline` and return no earlier: on Linux `clock_nanosleep(CLOCK_MONOTONIC,
/// TIMER_ABSTIME)` to `deadline − spin` (an absolute deadline: no drift from the time spent
/// computing how long to sleep, and a signal just resumes the same sleep), then a spin on
/// the monotonic clock (`Instant`, CLOCK_MONOTONIC on Linux) to absorb the wake-up
/// latency. A deadline in the past returns at once. Does not allocate.
pub fn sleep_until(deadline: Instant, spin: Duration) {
    let now = Instant::now();
    if deadline <= now {
        return;
    }
    if let Some(wake) = deadline.checked_sub(spin) {
        if wake > now {
            #[cfg(target_os = "linux")]
            linux::sleep_abs(now, wake);
            #[cfg(not(target_os = "linux"))]
            std::thread::sleep(wake - now);
        }
    }
    while Instant::now() < deadline {
        std::hint::spin_loop();
    }
}

#[cfg(target_os = "linux")]
mod linux {
    //! The Linux system calls behind [`super::enter`] and [`super::sleep_until`].

    use super::{RealtimeGuard, RealtimeMode, RealtimeRefusal, RealtimeReport, RealtimeRequest};
    use std::time::Instant;

    const NICE_HINT: &str =
        " (needs root or CAP_SYS_NICE with `ulimit -r` >= the priority, or systemd LimitRTPRIO)";
    /// CAP_IPC_LOCK's bit in /proc/self/status CapEff.
    const CAP_IPC_LOCK: u32 = 14;

    /// What to put back on drop.
    pub(super) struct Saved {
        policy: libc::c_int,
        param: libc::sched_param,
        affinity: Option<libc::cpu_set_t>,
        unlock: bool,
    }

    fn os(call: &'static str, err: i32, hint: &'static str) -> RealtimeRefusal {
        RealtimeRefusal::Os {
            call,
            error: std::io::Error::from_raw_os_error(err).to_string(),
            hint,
        }
    }

    fn last_errno() -> i32 {
        std::io::Error::last_os_error().raw_os_error().unwrap_or(0)
    }

    fn get_affinity() -> Result<libc::cpu_set_t, i32> {
        // SAFETY: cpu_set_t is plain bits (all-zero is the empty set); the size passed is
        // the size of the set the kernel writes into; pid 0 is the calling thread.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
                return Err(last_errno());
            }
            Ok(set)
        }
    }

    fn set_affinity(set: &libc::cpu_set_t) -> Result<(), i32> {
        // SAFETY: `set` is a valid cpu_set_t of the size passed; pid 0 is the calling thread.
        let rc = unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), set) };
        if rc != 0 {
            return Err(last_errno());
        }
        Ok(())
    }

    fn allowed_cpus(set: &libc::cpu_set_t) -> String {
        let cpus: Vec<String> = (0..super::MAX_CPUS)
            // SAFETY: cpu < CPU_SETSIZE, within the set's bits.
            .filter(|&c| unsafe { libc::CPU_ISSET(c, set) })
            .map(|c| c.to_string())
            .collect();
        cpus.join(",")
    }

    fn get_sched() -> Result<(libc::c_int, libc::sched_param), i32> {
        let mut policy: libc::c_int = 0;
        // SAFETY: sched_param is a plain C struct (all-zero valid); both pointers are to
        // live locals; pthread_self() is the calling thread.
        unsafe {
            let mut param: libc::sched_param = std::mem::zeroed();
            let rc = libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param);
            if rc != 0 {
                return Err(rc);
            }
            Ok((policy, param))
        }
    }

    fn set_sched(policy: libc::c_int, priority: i32) -> Result<(), i32> {
        // SAFETY: sched_param is a plain C struct (all-zero valid), passed by pointer to a
        // live local; pthread_self() is the calling thread.
        let rc = unsafe {
            let mut param: libc::sched_param = std::mem::zeroed();
            param.sched_priority = priority;
            libc::pthread_setschedparam(libc::pthread_self(), policy, &param)
        };
        if rc != 0 {
            return Err(rc);
        }
        Ok(())
    }

    /// CAP_IPC_LOCK in the effective set (from /proc/self/status; false when unreadable).
    fn has_cap_ipc_lock() -> bool {
        let Ok(s) = std::fs::read_to_string("/proc/self/status") else {
            return false;
        };
        s.lines()
            .find_map(|l| l.strip_prefix("CapEff:"))
            .and_then(|h| u64::from_str_radix(h.trim(), 16).ok())
            .is_some_and(|caps| caps & (1 << CAP_IPC_LOCK) != 0)
    }

    /// RLIMIT_MEMLOCK's soft limit in bytes (None: unlimited or unreadable).
    fn memlock_limit() -> Option<u64> {
        // SAFETY: rlimit is a plain C struct (all-zero valid), written by the kernel
        // through a pointer to a live local.
        unsafe {
            let mut r: libc::rlimit = std::mem::zeroed();
            if libc::getrlimit(libc::RLIMIT_MEMLOCK, &mut r) != 0
                || r.rlim_cur == libc::RLIM_INFINITY
            {
                return None;
            }
            Some(r.rlim_cur)
        }
    }

    fn lock_memory() -> Result<(), RealtimeRefusal> {
        if !has_cap_ipc_lock() {
            if let Some(limit) = memlock_limit() {
                return Err(RealtimeRefusal::MemlockLimit(limit / 1024));
            }
        }
        // SAFETY: mlockall takes flags only and changes no memory contents.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
            return Err(os(
                "mlockall",
                last_errno(),
                " (needs CAP_IPC_LOCK or `ulimit -l unlimited` / LimitMEMLOCK=infinity)",
            ));
        }
        Ok(())
    }

    pub(super) fn enter(req: &RealtimeRequest) -> RealtimeGuard {
        let refused =
            |why: RealtimeRefusal| RealtimeGuard::normal(RealtimeReport::refused(req, &why));
        let (policy, param) = match get_sched() {
            Ok(s) => s,
            Err(e) => return refused(os("pthread_getschedparam", e, "")),
        };
        // Affinity first (it can be put back unprivileged), then the priority.
        let mut affinity = None;
        if let Some(cpu) = req.cpu {
            let old = match get_affinity() {
                Ok(s) => s,
                Err(e) => return refused(os("sched_getaffinity", e, "")),
            };
            // SAFETY: cpu < CPU_SETSIZE (validated), within the set's bits.
            if !unsafe { libc::CPU_ISSET(cpu, &old) } {
                return refused(RealtimeRefusal::CpuNotAllowed(cpu, allowed_cpus(&old)));
            }
            // SAFETY: cpu_set_t is plain bits (all-zero is the empty set); cpu < CPU_SETSIZE.
            let set = unsafe {
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                libc::CPU_SET(cpu, &mut set);
                set
            };
            if let Err(e) = set_affinity(&set) {
                return refused(os("sched_setaffinity", e, ""));
            }
            affinity = Some(old);
        }
        if let Err(e) = set_sched(libc::SCHED_FIFO, req.priority) {
            if let Some(old) = &affinity {
                let _ = set_affinity(old);
            }
            return refused(os("pthread_setschedparam(SCHED_FIFO)", e, NICE_HINT));
        }
        let (mlock, refused_mlock) = if req.lock_memory {
            match lock_memory() {
                Ok(()) => (true, None),
                Err(why) => (false, Some(why.to_string())),
            }
        } else {
            (false, None)
        };
        RealtimeGuard {
            report: RealtimeReport {
                requested: Some(*req),
                mode: RealtimeMode::Realtime,
                priority: Some(req.priority),
                cpu: req.cpu,
                mlock,
                spin_us: Some(req.spin_us),
                refused: refused_mlock,
            },
            restore: Some(Saved {
                policy,
                param,
                affinity,
                unlock: mlock,
            }),
            _not_send: std::marker::PhantomData,
        }
    }

    pub(super) fn restore(s: &Saved) {
        // SAFETY: `s.param` is the thread's own earlier parameter block; lowering the
        // priority or going back to the previous policy is always permitted.
        let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), s.policy, &s.param) };
        if rc != 0 {
            tracing::warn!(error = %std::io::Error::from_raw_os_error(rc), "restoring the thread's scheduling failed");
        }
        if let Some(old) = &s.affinity {
            let _ = set_affinity(old);
        }
        if s.unlock {
            // SAFETY: munlockall takes no arguments and changes no memory contents.
            unsafe { libc::munlockall() };
        }
    }

    /// `clock_nanosleep` to the monotonic time of `wake` (given `now` read just before).
    pub(super) fn sleep_abs(now: Instant, wake: Instant) {
        // SAFETY: timespec is a plain C struct (all-zero valid) written by the kernel
        // through a pointer to a live local.
        let mut ts: libc::timespec = unsafe { std::mem::zeroed() };
        // SAFETY: as above; CLOCK_MONOTONIC always exists on Linux.
        if unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) } != 0 {
            std::thread::sleep(wake.saturating_duration_since(Instant::now()));
            return;
        }
        // Instant is CLOCK_MONOTONIC: the target is the clock now + (wake − now), with the
        // few ns between the two reads absorbed by the caller's spin.
        let d = wake.saturating_duration_since(now);
        let mut nsec = ts.tv_nsec as i64 + d.subsec_nanos() as i64;
        let mut sec = ts.tv_sec as i64 + d.as_secs() as i64;
        if nsec >= 1_000_000_000 {
            nsec -= 1_000_000_000;
            sec += 1;
        }
        ts.tv_sec = sec as libc::time_t;
        ts.tv_nsec = nsec as _;
        loop {
            // SAFETY: `ts` is a valid timespec; with TIMER_ABSTIME the remainder pointer
            // is unused and may be null.
            let rc = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &ts,
                    std::ptr::null_mut(),
                )
            };
            match rc {
                0 => return,
                libc::EINTR => continue, // same absolute deadline
                _ => {
                    std::thread::sleep(wake.saturating_duration_since(Instant::now()));
                    return;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// (policy, priority) of the calling thread.
    #[cfg(target_os = "linux")]
    fn sched() -> (i32, i32) {
        let mut policy = 0;
        // SAFETY: sched_param is plain data; pointers to live locals; the calling thread.
        unsafe {
            let mut p: libc::sched_param = std::mem::zeroed();
            assert_eq!(
                libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut p),
                0
            );
            (policy, p.sched_priority)
        }
    }

    #[cfg(target_os = "linux")]
    fn affinity() -> Vec<usize> {
        // SAFETY: plain bits; the size passed is the set's; pid 0 is the calling thread.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            assert_eq!(
                libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set),
                0
            );
            (0..MAX_CPUS)
                .filter(|&c| libc::CPU_ISSET(c, &set))
                .collect()
        }
    }

    fn assert_refused(req: RealtimeRequest, what: &str) {
        #[cfg(target_os = "linux")]
        let before = (sched(), affinity());
        let g = enter(Some(&req));
        let r = g.report();
        assert_eq!(r.mode, RealtimeMode::Normal, "{what}: {r:?}");
        assert!(!g.is_realtime() && g.spin().is_none(), "{what}");
        assert_eq!(r.requested, Some(req));
        assert_eq!((r.priority, r.cpu, r.mlock), (None, None, false), "{what}");
        let why = r.refused.as_deref().unwrap_or_default();
        assert!(why.contains(what), "{what}: reason {why:?}");
        // Still the same thread as before, running normally.
        #[cfg(target_os = "linux")]
        assert_eq!((sched(), affinity()), before, "{what}");
        drop(g);
        #[cfg(target_os = "linux")]
        assert_eq!((sched(), affinity()), before, "{what}");
    }

    #[test]
    fn invalid_requests_are_refused_and_change_nothing() {
        let ok = RealtimeRequest {
            lock_memory: false,
            ..RealtimeRequest::default()
        };
        let unsupported = cfg!(not(target_os = "linux"));
        for (req, what) in [
            (RealtimeRequest { priority: 0, ..ok }, "priority 0"),
            (
                RealtimeRequest {
                    priority: 200,
                    ..ok
                },
                "priority 200",
            ),
            (RealtimeRequest { priority: -5, ..ok }, "priority -5"),
            (
                RealtimeRequest {
                    cpu: Some(4096),
                    ..ok
                },
                "CPU 4096",
            ),
            (
                RealtimeRequest {
                    spin_us: 5000,
                    ..ok
                },
                "spin of 5000",
            ),
        ] {
            assert_refused(req, if unsupported { "Linux" } else { what });
        }
        // A CPU index a set can hold but this process may not use.
        #[cfg(target_os = "linux")]
        if let Some(cpu) = (0..MAX_CPUS).find(|c| !affinity().contains(c)) {
            assert_refused(
                RealtimeRequest {
                    cpu: Some(cpu),
                    ..ok
                },
                "not among the CPUs",
            );
        }
    }

    #[test]
    fn no_request_is_normal_mode() {
        let g = enter(None);
        assert_eq!(*g.report(), RealtimeReport::normal());
        assert!(g.spin().is_none());
    }

    #[test]
    fn policy_thread_runs_below_the_tick() {
        let r = RealtimeRequest::default();
        let p = r.policy_thread().unwrap();
        assert_eq!(p.priority, r.priority - POLICY_PRIORITY_GAP);
        assert_eq!((p.cpu, p.lock_memory, p.spin_us), (None, false, 0));
        let low = RealtimeRequest { priority: 5, ..r };
        assert_eq!(low.policy_thread().unwrap().priority, 1);
        assert_eq!(RealtimeRequest { priority: 1, ..r }.policy_thread(), None);
    }

    /// Granted or refused, the report matches the thread's real scheduling, and drop puts
    /// it back (this box may or may not allow SCHED_FIFO).
    #[cfg(target_os = "linux")]
    #[test]
    fn granted_or_refused_the_report_matches_the_thread() {
        let before = (sched(), affinity());
        let cpu = *before.1.last().unwrap();
        let req = RealtimeRequest {
            priority: 42,
            cpu: Some(cpu),
            lock_memory: false,
            spin_us: 20,
        };
        let g = enter(Some(&req));
        let r = g.report().clone();
        match r.mode {
            RealtimeMode::Realtime => {
                assert_eq!(sched(), (libc::SCHED_FIFO, 42));
                assert_eq!(affinity(), vec![cpu]);
                assert_eq!(
                    (r.priority, r.cpu, r.spin_us),
                    (Some(42), Some(cpu), Some(20))
                );
                assert_eq!(g.spin(), Some(Duration::from_micros(20)));
                assert_eq!(r.refused, None);
            }
            RealtimeMode::Normal => {
                assert_eq!((sched(), affinity()), before);
                assert!(r.refused.is_some());
            }
        }
        drop(g);
        assert_eq!((sched(), affinity()), before);
    }

    #[test]
    fn sleeper_never_returns_before_its_deadline() {
        let period = Duration::from_millis(1);
        // 300 µs: longer than the wake-up latency plus a normal thread's 50 µs timer
        // slack, so returning before the deadline would show if the spin were missing.
        for spin in [
            Duration::ZERO,
            Duration::from_micros(50),
            Duration::from_micros(300),
        ] {
            let start = Instant::now();
            let mut next = start;
            for k in 0..200 {
                next += period;
                sleep_until(next, spin);
                let now = Instant::now();
                assert!(now >= next, "iteration {k}: woke {:?} early", next - now);
            }
            // The last deadline is 200 periods after the start.
            assert!(start.elapsed() >= 200 * period);
        }
    }

    #[test]
    fn past_deadline_returns_at_once() {
        let past = Instant::now();
        std::thread::sleep(Duration::from_millis(2));
        let t0 = Instant::now();
        for _ in 0..1000 {
            sleep_until(past, Duration::from_micros(50));
        }
        // 1000 calls well under one sleep's worth each.
        assert!(
            t0.elapsed() < Duration::from_millis(50),
            "{:?}",
            t0.elapsed()
        );
    }
}
