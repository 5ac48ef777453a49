//! SIGINT / SIGTERM as a stop flag, for the `actor` and `learner` binaries (a module of
//! those binaries, not of the `actor` library): a tokio signal thread sets the flag, the
//! caller's loop checks it between steps and finishes cleanly. An actor started by
//! `learner local` also stops when that learner is gone, however it ended
//! ([`stop_when_parent_exits`]).

use anyhow::Result;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// A flag that SIGINT or SIGTERM sets (watched by a thread named `signals`).
pub fn stop_on_signals() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let s = stop.clone();
    std::thread::Builder::new()
        .name("signals".into())
        .spawn(move || {
            rt.block_on(async move {
                use tokio::signal::unix::{signal, SignalKind};
                let (Ok(mut term), Ok(mut int)) = (
                    signal(SignalKind::terminate()),
                    signal(SignalKind::interrupt()),
                ) else {
                    return;
                };
                tokio::select! {
                    _ = term.recv() => {},
                    _ = int.recv() => {},
                }
                s.store(true, Ordering::Relaxed);
            })
        })?;
    Ok(stop)
}

/// The stop flag of an actor process: [`stop_on_signals`], and with `parent_pid` also
/// [`stop_when_parent_exits`] (`--parent-pid` of `actor` and `learner actor`).
pub fn actor_stop(parent_pid: Option<u32>) -> Result<Arc<AtomicBool>> {
    let stop = stop_on_signals()?;
    if let Some(pid) = parent_pid {
        stop_when_parent_exits(stop.clone(), pid)?;
    }
    Ok(stop)
}

/// Set `stop` once this process's parent is no longer `parent` (the parent exited, even by
/// SIGKILL, and the process was re-parented), checked every 250 ms by a thread named
/// `parent-watch`. A process that has not ended 10 s after that exits with status 1: an
/// actor has nothing to save, and one left waiting for a learner that is gone would run
/// forever.
pub fn stop_when_parent_exits(stop: Arc<AtomicBool>, parent: u32) -> Result<()> {
    std::thread::Builder::new()
        .name("parent-watch".into())
        .spawn(move || {
            while std::os::unix::process::parent_id() == parent {
                std::thread::sleep(Duration::from_millis(250));
            }
            tracing::warn!(
                parent,
                "the process that started this one is gone: stopping"
            );
            stop.store(true, Ordering::Relaxed);
            std::thread::sleep(Duration::from_secs(10));
            tracing::error!("still running 10 s after the parent exited: exiting");
            std::process::exit(1);
        })?;
    Ok(())
}
