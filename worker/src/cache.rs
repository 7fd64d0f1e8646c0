//! A small bounded cache of decoded experiments, keyed by content hash.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use common::Experiment;
use proto::convert::ExperimentHash;

/// Least-recently-used cache of decoded experiments. A run uses one
/// experiment, so a handful of entries covers several masters at once.
#[derive(Debug)]
pub struct ExperimentCache {
    capacity: usize,
    inner: Mutex<Inner>,
}

#[derive(Debug, Default)]
struct Inner {
    clock: u64,
    entries: HashMap<ExperimentHash, (Arc<Experiment>, u64)>,
}

impl ExperimentCache {
    /// A cache of at most `capacity` experiments (at least 1).
    pub fn new(capacity: usize) -> Self {
        Self {
            capacity: capacity.max(1),
            inner: Mutex::new(Inner::default()),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        // A panic while holding the lock leaves plain data behind; keep going.
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The experiment named `hash`, if held (and marks it recently used).
    pub fn get(&self, hash: &ExperimentHash) -> Option<Arc<Experiment>> {
        let mut inner = self.lock();
        inner.clock += 1;
        let now = inner.clock;
        inner.entries.get_mut(hash).map(|(exp, used)| {
            *used = now;
            exp.clone()
        })
    }

    /// Insert (or refresh) an experiment, evicting the least recently used
    /// one when full. Returns the shared copy held.
    pub fn insert(&self, hash: ExperimentHash, exp: Experiment) -> Arc<Experiment> {
        let mut inner = self.lock();
        inner.clock += 1;
        let now = inner.clock;
        if let Some((held, used)) = inner.entries.get_mut(&hash) {
            *used = now;
            return held.clone();
        }
        if inner.entries.len() >= self.capacity {
            if let Some(oldest) = inner
                .entries
                .iter()
                .min_by_key(|(_, (_, used))| *used)
                .map(|(h, _)| *h)
            {
                inner.entries.remove(&oldest);
            }
        }
        let exp = Arc::new(exp);
        inner.entries.insert(hash, (exp.clone(), now));
        exp
    }

    /// How many experiments are held.
    pub fn len(&self) -> usize {
        self.lock().entries.len()
    }

    /// Whether none is held.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}
