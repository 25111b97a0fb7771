//! Per-geometry-snapshot device data (pooling indices, test-time views), built once.

use std::sync::{Arc, Mutex};

/// How many geometry snapshots keep their uploaded data.
const CAPACITY: usize = 8;

/// Per-snapshot device data, keyed by [`Geometry::id`], the oldest dropped beyond
/// [`CAPACITY`].
#[derive(Debug)]
pub(crate) struct SnapshotCache<T>(Mutex<Vec<(u64, Arc<T>)>>);

impl<T> SnapshotCache<T> {
    /// An empty cache.
    pub(crate) fn new() -> Self {
        Self(Mutex::new(Vec::new()))
    }

    /// The cached value of snapshot `id`, or `make`'s, cached unless it failed.
    pub(crate) fn get_or_try_insert<E>(
        &self,
        id: u64,
        make: impl FnOnce() -> Result<T, E>,
    ) -> Result<Arc<T>, E> {
        let mut cache = self.0.lock().unwrap_or_else(|p| p.into_inner());
        if let Some((_, value)) = cache.iter().find(|(key, _)| *key == id) {
            return Ok(value.clone());
        }
        let value = Arc::new(make()?);
        if cache.len() >= CAPACITY {
            cache.remove(0);
        }
        cache.push((id, value.clone()));
        Ok(value)
    }
}
