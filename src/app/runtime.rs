//! The daemon's tokio runtime and its shutdown signals (shared by `fly` and `demo`).

use anyhow::{Context, Result};

/// Ctrl-C or SIGTERM.
pub async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                tokio::signal::ctrl_c().await.ok();
            }
        }
    }
    #[cfg(not(unix))]
    {
        tokio::signal::ctrl_c().await.ok();
    }
}

/// The daemon's runtime: by default a 2-worker multi-thread runtime; `ADP_BRIDGE_RUNTIME=current`
/// for a current-thread one. The latency bench measures both: on this 2-core machine the
/// current-thread runtime misses a few 1 kHz cycles in 30 s (the receive task and the control
/// loop share the one thread, so a brief hold-up of either delays both), the multi-thread one
/// none.
pub fn runtime() -> Result<tokio::runtime::Runtime> {
    let current = std::env::var("ADP_BRIDGE_RUNTIME").is_ok_and(|v| v == "current");
    let mut b = if current {
        tokio::runtime::Builder::new_current_thread()
    } else {
        let mut b = tokio::runtime::Builder::new_multi_thread();
        b.worker_threads(2);
        b
    };
    b.enable_all().build().context("starting the tokio runtime")
}
