//! Decode-once RAM cache of episodes with a byte budget. Episodes are decoded on first use and kept
//! as uint8 frames; beyond the budget the least recently used are dropped. Shared by the sampler's
//! worker threads.

use std::collections::HashMap;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use crate::error::Result;
use crate::reader::{EpisodeData, EpisodeReader};

pub struct EpisodeCache {
    budget: usize,
    inner: Mutex<Inner>,
    hits: AtomicU64,
    misses: AtomicU64,
}

#[derive(Default)]
struct Inner {
    entries: HashMap<usize, (Arc<EpisodeData>, u64)>,
    bytes: usize,
    clock: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CacheStats {
    pub hits: u64,
    pub misses: u64,
    pub resident: usize,
    pub bytes: usize,
}

impl EpisodeCache {
    /// `budget` in bytes. A budget smaller than one episode still works: that episode is kept
    /// until the next one is needed.
    pub fn new(budget: usize) -> Self {
        EpisodeCache {
            budget,
            inner: Mutex::new(Inner::default()),
            hits: AtomicU64::new(0),
            misses: AtomicU64::new(0),
        }
    }

    /// The episode with key `key`, decoding `path` on a miss.
    pub fn get(&self, key: usize, path: &Path) -> Result<Arc<EpisodeData>> {
        {
            let mut g = self.inner.lock().expect("cache lock");
            g.clock += 1;
            let now = g.clock;
            if let Some((data, used)) = g.entries.get_mut(&key) {
                *used = now;
                self.hits.fetch_add(1, Ordering::Relaxed);
                return Ok(data.clone());
            }
        }
        self.misses.fetch_add(1, Ordering::Relaxed);
        // Decode outside the lock so other workers keep sampling from resident episodes.
        let data = Arc::new(EpisodeReader::open(path)?.decode()?);
        let mut g = self.inner.lock().expect("cache lock");
        g.clock += 1;
        let now = g.clock;
        if let Some((existing, used)) = g.entries.get_mut(&key) {
            *used = now;
            return Ok(existing.clone());
        }
        g.bytes += data.bytes();
        g.entries.insert(key, (data.clone(), now));
        while g.bytes > self.budget && g.entries.len() > 1 {
            let (&victim, _) = g
                .entries
                .iter()
                .filter(|(k, _)| **k != key)
                .min_by_key(|(_, (_, used))| *used)
                .expect("more than one entry");
            let (d, _) = g.entries.remove(&victim).expect("victim exists");
            g.bytes -= d.bytes();
        }
        Ok(data)
    }

    pub fn stats(&self) -> CacheStats {
        let g = self.inner.lock().expect("cache lock");
        CacheStats {
            hits: self.hits.load(Ordering::Relaxed),
            misses: self.misses.load(Ordering::Relaxed),
            resident: g.entries.len(),
            bytes: g.bytes,
        }
    }
}
