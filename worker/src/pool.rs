//! The CPU pool: simulation runs here, never on tokio's threads.

use std::future::Future;
use std::panic::{catch_unwind, AssertUnwindSafe};

/// A dedicated rayon pool. [`CpuPool::run`] ships a closure to it and awaits
/// its result without blocking the async runtime.
#[derive(Debug)]
pub struct CpuPool {
    pool: rayon::ThreadPool,
    threads: usize,
}

/// The closure panicked (a bug in the simulator; the worker keeps serving).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("evaluation panicked: {0}")]
pub struct Panicked(pub String);

impl CpuPool {
    /// A pool of `threads` threads (at least 1), named `eval-<i>`.
    pub fn new(threads: usize) -> Result<Self, rayon::ThreadPoolBuildError> {
        let threads = threads.max(1);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("eval-{i}"))
            .build()?;
        Ok(Self { pool, threads })
    }

    /// Threads in the pool.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Run `f` on the pool (it may use rayon's parallel iterators, which
    /// stay on this pool); a panic in `f` comes back as [`Panicked`].
    pub fn run<T, F>(&self, f: F) -> impl Future<Output = Result<T, Panicked>>
    where
        T: Send + 'static,
        F: FnOnce() -> T + Send + 'static,
    {
        let (tx, rx) = tokio::sync::oneshot::channel();
        self.pool.spawn(move || {
            let out = catch_unwind(AssertUnwindSafe(f)).map_err(|p| {
                let msg = p
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| p.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "unknown panic".to_string());
                Panicked(msg)
            });
            // The receiver is gone only if the request was cancelled.
            let _ = tx.send(out);
        });
        async move {
            rx.await
                .unwrap_or_else(|_| Err(Panicked("the pool dropped the task".into())))
        }
    }

    /// Queue `f` on the pool without waiting for it (work that only warms
    /// a cache); a panic in `f` is logged and the worker keeps serving.
    pub fn spawn<F>(&self, f: F)
    where
        F: FnOnce() + Send + 'static,
    {
        self.pool.spawn(move || {
            if catch_unwind(AssertUnwindSafe(f)).is_err() {
                tracing::warn!("a background task panicked");
            }
        });
    }

    /// Run `f` on the pool synchronously (for in-process callers).
    pub fn install<T: Send, F: FnOnce() -> T + Send>(&self, f: F) -> T {
        self.pool.install(f)
    }
}
