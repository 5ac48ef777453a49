//! SIGINT / SIGTERM as a stop flag, for the `actor` and `learner` binaries (a module of
//! those binaries, not of the `actor` library): a tokio signal thread sets the flag, the
//! caller's loop checks it between steps and finishes cleanly.

use anyhow::Result;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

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
