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

/// The epochs of the last few jobs, prepared (mazes and noise tables): the
/// batches of one generation carry the same epochs, so a worker prepares
/// them once per generation rather than once per batch. Batches of one
/// generation that arrive together wait for the first one's preparation
/// instead of repeating it.
#[derive(Debug)]
pub struct PreparedCache {
    capacity: usize,
    entries: Mutex<std::collections::VecDeque<PreparedEntry>>,
}

/// `None` in the cell: the preparation failed (each caller then prepares
/// again to get its own error).
type PreparedCell = Arc<std::sync::OnceLock<Option<Arc<Vec<common::PreparedEpoch>>>>>;

type PreparedEntry = (ExperimentHash, Vec<common::EpochDesc>, PreparedCell);

impl PreparedCache {
    /// Keeps the `capacity` (at least 1) most recently used epoch sets.
    pub fn new(capacity: usize) -> Self {
        Self {
            capacity: capacity.max(1),
            entries: Mutex::new(std::collections::VecDeque::new()),
        }
    }

    /// The prepared `epochs` of experiment `hash`, from the cache or
    /// prepared now (outside the lock) and kept.
    pub fn get_or_prepare(
        &self,
        hash: ExperimentHash,
        exp: &Experiment,
        epochs: &[common::EpochDesc],
    ) -> Result<Arc<Vec<common::PreparedEpoch>>, common::EvalError> {
        // Serial on purpose (the in-process pool prepares in parallel): a
        // rayon join inside `get_or_init` below could steal another
        // request's task on this thread, which would wait on the same cell.
        let prepare = |spare| {
            common::PreparedEpoch::all_in(exp.spec(), epochs, spare)
                .map_err(common::EvalError::from)
        };
        let (cell, evicted) = {
            let mut entries = self.entries.lock().unwrap_or_else(|p| p.into_inner());
            let found = entries
                .iter()
                .position(|(h, e, _)| *h == hash && e.as_slice() == epochs);
            let entry = match found {
                Some(i) => entries.remove(i).expect("index in range"),
                None => (hash, epochs.to_vec(), PreparedCell::default()),
            };
            let cell = entry.2.clone();
            entries.push_front(entry);
            (cell, self.evict(&mut entries))
        };
        match cell.get_or_init(|| prepare(recycle(evicted)).ok().map(Arc::new)) {
            Some(prepared) => Ok(prepared.clone()),
            None => prepare(Vec::new()).map(Arc::new),
        }
    }

    /// The entries beyond the capacity, taken out of the cache.
    fn evict(&self, entries: &mut std::collections::VecDeque<PreparedEntry>) -> Vec<PreparedEntry> {
        entries.drain(self.capacity.min(entries.len())..).collect()
    }

    /// Prepare `epochs` of experiment `hash` ahead of the request that will
    /// use them (a request's `next_epochs`), unless the cache already holds
    /// them or another thread is preparing them: then return at once rather
    /// than wait. Whether this ran changes no result, only whether that
    /// request waits for the preparation. Returns whether it prepared.
    pub fn prefetch(
        &self,
        hash: ExperimentHash,
        exp: &Experiment,
        epochs: &[common::EpochDesc],
    ) -> bool {
        let (cell, evicted) = {
            let mut entries = self.entries.lock().unwrap_or_else(|p| p.into_inner());
            if entries
                .iter()
                .any(|(h, e, _)| *h == hash && e.as_slice() == epochs)
            {
                return false;
            }
            let cell = PreparedCell::default();
            entries.push_front((hash, epochs.to_vec(), cell.clone()));
            (cell, self.evict(&mut entries))
        };
        cell.get_or_init(|| {
            common::PreparedEpoch::all_in(exp.spec(), epochs, recycle(evicted))
                .ok()
                .map(Arc::new)
        });
        true
    }
}

/// The memory of an evicted set of epochs that nothing else holds any more
/// (no request evaluates on it), for the next preparation to rebuild its
/// epochs in; empty when there is none.
fn recycle(evicted: Vec<PreparedEntry>) -> Vec<common::PreparedEpoch> {
    evicted
        .into_iter()
        .find_map(|(_, _, cell)| {
            let set = Arc::try_unwrap(cell).ok()?.into_inner().flatten()?;
            Arc::try_unwrap(set).ok()
        })
        .unwrap_or_default()
}

#[cfg(test)]
mod prepared_tests {
    use super::*;

    #[test]
    fn the_same_epochs_are_prepared_once_and_equal_a_fresh_preparation() {
        let spec = common::ExperimentSpec::default();
        let exp = Experiment::new(spec.clone(), 1).expect("experiment");
        let hash = ExperimentHash::of(&exp);
        let a = common::epoch::epochs(&spec, 1, "t", 0, 3);
        let b = common::epoch::epochs(&spec, 1, "t", 1, 3);
        let cache = PreparedCache::new(2);
        let first = cache.get_or_prepare(hash, &exp, &a).expect("prepare");
        let again = cache.get_or_prepare(hash, &exp, &a).expect("cached");
        assert!(Arc::ptr_eq(&first, &again));
        assert_eq!(
            *first,
            common::PreparedEpoch::all(&spec, &a).expect("fresh")
        );
        let other = cache.get_or_prepare(hash, &exp, &b).expect("prepare");
        assert!(!Arc::ptr_eq(&first, &other));
        assert_ne!(*first, *other);
    }

    #[test]
    fn an_evicted_set_no_one_holds_is_rebuilt_in_place_and_a_held_one_is_left_alone() {
        let spec = common::ExperimentSpec::default();
        let exp = Experiment::new(spec.clone(), 1).expect("experiment");
        let hash = ExperimentHash::of(&exp);
        let descs = |g| common::epoch::epochs(&spec, 1, "t", g, 3);
        let cache = PreparedCache::new(1);
        // Evicted and no longer held: the next set lives in its memory
        // (a longer epoch's: its noise table keeps that capacity, which a
        // new table would not have).
        let mut long_spec = spec.clone();
        long_spec.epoch.steps = 300;
        let long = Experiment::new(long_spec.clone(), 1).expect("experiment");
        let long_descs = common::epoch::epochs(&long_spec, 1, "t", 0, 3);
        let first = cache
            .get_or_prepare(ExperimentHash::of(&long), &long, &long_descs)
            .expect("prepare");
        drop(first);
        let second = cache
            .get_or_prepare(hash, &exp, &descs(1))
            .expect("prepare");
        assert_eq!(second[0].noise.motor.capacity(), 300, "rebuilt in place");
        assert_eq!(
            *second,
            common::PreparedEpoch::all(&spec, &descs(1)).expect("fresh")
        );
        // Evicted but still held (a request evaluating on it): left alone.
        let before = (*second).clone();
        assert!(cache.prefetch(hash, &exp, &descs(2)));
        assert_eq!(*second, before);
        let third = cache.get_or_prepare(hash, &exp, &descs(2)).expect("cached");
        assert_eq!(third[0].noise.motor.capacity(), 200, "a new set");
        assert_eq!(
            *third,
            common::PreparedEpoch::all(&spec, &descs(2)).expect("fresh")
        );
    }

    #[test]
    fn prefetched_epochs_are_what_the_next_request_gets_and_are_prepared_once() {
        let spec = common::ExperimentSpec::default();
        let exp = Experiment::new(spec.clone(), 1).expect("experiment");
        let hash = ExperimentHash::of(&exp);
        let a = common::epoch::epochs(&spec, 1, "t", 0, 3);
        let b = common::epoch::epochs(&spec, 1, "t", 1, 3);
        let cache = PreparedCache::new(4);
        assert!(cache.prefetch(hash, &exp, &b), "not yet held: prepared");
        assert!(!cache.prefetch(hash, &exp, &b), "held: not prepared again");
        let cell = {
            let entries = cache.entries.lock().expect("lock");
            entries
                .iter()
                .find(|(h, e, _)| *h == hash && *e == b)
                .map(|(_, _, c)| c.clone())
                .expect("the prefetch left an entry")
        };
        let held = cell.get().cloned().flatten().expect("filled by prefetch");
        let got = cache.get_or_prepare(hash, &exp, &b).expect("cached");
        assert!(Arc::ptr_eq(&held, &got), "the request used the prefetch");
        assert_eq!(*got, common::PreparedEpoch::all(&spec, &b).expect("fresh"));
        // Epochs a request already prepared are not prepared again either,
        // and a prefetch under another experiment's hash is its own entry.
        cache.get_or_prepare(hash, &exp, &a).expect("prepare");
        assert!(!cache.prefetch(hash, &exp, &a));
        let other = ExperimentHash([7; 32]);
        assert!(cache.prefetch(other, &exp, &a));
    }
}
