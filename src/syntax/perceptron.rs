//! Averaged perceptron over hashed features.
//!
//! Training keeps, per feature, a short sparse row of (class, weight,
//! running total, last update) — the lazy-averaging trick, so an update
//! costs only the classes it touches. [`Trainer::finish`] averages, prunes
//! near-zero weights and packs the rows into a [`Model`]: a hash from feature
//! to a slice of one flat `(class, weight)` array, compact to store and fast
//! to score.

use std::hash::Hasher;

use rustc_hash::{FxHashMap, FxHasher};
use serde::{Deserialize, Serialize};

/// Hash a string once (per token), for use as a feature part.
#[inline]
pub fn hash_str(s: &str) -> u64 {
    let mut h = FxHasher::default();
    h.write(s.as_bytes());
    h.write_u8(0xff);
    mix(h.finish())
}

/// The splitmix64 finalizer.
#[inline]
pub fn mix(mut x: u64) -> u64 {
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58476d1ce4e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d049bb133111eb);
    x ^ (x >> 31)
}

/// A feature from a template id and already-hashed parts.
#[inline]
pub fn feat(template: u16, parts: &[u64]) -> u64 {
    let mut x = mix(template as u64 + 0x9e3779b97f4a7c15);
    for &p in parts {
        x = mix(x ^ p);
    }
    x
}

#[derive(Debug, Clone, Copy)]
struct Entry {
    class: u16,
    w: f32,
    total: f64,
    stamp: u32,
}

/// Training state.
#[derive(Debug, Default)]
pub struct Trainer {
    n_classes: usize,
    rows: FxHashMap<u64, Vec<Entry>>,
    /// Updates seen (the averaging clock).
    pub instances: u32,
}

impl Trainer {
    /// A trainer for `n_classes` classes.
    pub fn new(n_classes: usize) -> Trainer {
        Trainer {
            n_classes,
            rows: FxHashMap::default(),
            instances: 0,
        }
    }

    /// Scores of every class for a feature set (current weights).
    pub fn scores(&self, feats: &[u64], scores: &mut Vec<f32>) {
        scores.clear();
        scores.resize(self.n_classes, 0.0);
        for f in feats {
            if let Some(row) = self.rows.get(f) {
                for e in row {
                    scores[e.class as usize] += e.w;
                }
            }
        }
    }

    /// Tick the clock once per training instance.
    pub fn tick(&mut self) {
        self.instances += 1;
    }

    /// Move weight from `guess` to `truth` on every feature.
    pub fn update(&mut self, truth: usize, guess: usize, feats: &[u64]) {
        if truth == guess {
            return;
        }
        let now = self.instances;
        for f in feats {
            let row = self.rows.entry(*f).or_default();
            for (class, delta) in [(truth, 1.0f32), (guess, -1.0f32)] {
                let e = match row.iter_mut().position(|e| e.class as usize == class) {
                    Some(i) => &mut row[i],
                    None => {
                        row.push(Entry {
                            class: class as u16,
                            w: 0.0,
                            total: 0.0,
                            stamp: now,
                        });
                        row.last_mut().unwrap()
                    }
                };
                e.total += (now - e.stamp) as f64 * e.w as f64;
                e.stamp = now;
                e.w += delta;
            }
        }
    }

    /// Average the weights, drop those with |w| < `prune`, and pack.
    pub fn finish(&self, prune: f32) -> Model {
        let now = self.instances.max(1);
        let mut keys: Vec<u64> = self.rows.keys().copied().collect();
        keys.sort_unstable();
        let mut rows = Vec::with_capacity(keys.len());
        for k in keys {
            let mut row: Vec<(u16, f32)> = self.rows[&k]
                .iter()
                .map(|e| {
                    let total = e.total + (now - e.stamp) as f64 * e.w as f64;
                    (e.class, (total / now as f64) as f32)
                })
                .filter(|(_, w)| w.abs() >= prune)
                .collect();
            row.sort_by_key(|(c, _)| *c);
            if !row.is_empty() {
                rows.push((k, row));
            }
        }
        Model::from_rows(self.n_classes, rows)
    }
}

/// A trained, averaged model: an open-addressing table from feature hash
/// to a row of `(class, weight)` entries; long rows are also kept dense and
/// summed with SIMD. Scoring prefetches every slot and row before summing,
/// so the memory accesses of one prediction overlap.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(from = "ModelData", into = "ModelData")]
pub struct Model {
    /// Number of classes.
    pub n_classes: usize,
    mask: usize,
    slots: Vec<Slot>,
    entries: Vec<(u16, f32)>,
    dense: Vec<f32>,
    len: usize,
}

/// One table slot (key 0 = empty).
#[derive(Debug, Clone, Copy, Default)]
struct Slot {
    key: u64,
    start: u32,
    len: u32,
    /// Offset of the dense row, or `NO_DENSE`.
    dense: u32,
}

const NO_DENSE: u32 = u32::MAX;
/// Rows with at least this many entries are also stored dense.
const DENSE_MIN: usize = 12;

/// The stored form of a [`Model`]: rows sorted by feature.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct ModelData {
    n_classes: usize,
    keys: Vec<u64>,
    rows: Vec<(u32, u32)>,
    entries: Vec<(u16, f32)>,
}

#[inline]
fn slot_key(k: u64) -> u64 {
    if k == 0 {
        1
    } else {
        k
    }
}

impl From<ModelData> for Model {
    fn from(d: ModelData) -> Model {
        let cap = (d.keys.len() * 2).next_power_of_two().max(16);
        let mask = cap - 1;
        let mut slots = vec![Slot::default(); cap];
        let mut dense = Vec::new();
        let nc = d.n_classes;
        for (k, &(s, n)) in d.keys.iter().zip(&d.rows) {
            let k = slot_key(*k);
            let mut i = (k as usize) & mask;
            while slots[i].key != 0 && slots[i].key != k {
                i = (i + 1) & mask;
            }
            let mut off = NO_DENSE;
            if n as usize >= DENSE_MIN.min(nc.max(1)) {
                off = dense.len() as u32;
                dense.resize(dense.len() + nc, 0.0);
                for &(c, w) in &d.entries[s as usize..(s + n) as usize] {
                    dense[off as usize + c as usize] = w;
                }
            }
            slots[i] = Slot {
                key: k,
                start: s,
                len: n,
                dense: off,
            };
        }
        Model {
            n_classes: nc,
            mask,
            slots,
            entries: d.entries,
            dense,
            len: d.keys.len(),
        }
    }
}

impl From<Model> for ModelData {
    fn from(m: Model) -> ModelData {
        let mut rows: Vec<(u64, u32, u32)> = m
            .slots
            .iter()
            .filter(|s| s.key != 0)
            .map(|s| (s.key, s.start, s.len))
            .collect();
        rows.sort_unstable();
        ModelData {
            n_classes: m.n_classes,
            keys: rows.iter().map(|r| r.0).collect(),
            rows: rows.iter().map(|r| (r.1, r.2)).collect(),
            entries: m.entries,
        }
    }
}

#[inline(always)]
fn prefetch<T>(p: *const T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: prefetching is a hint; any address is allowed.
    unsafe {
        std::arch::x86_64::_mm_prefetch(p as *const i8, std::arch::x86_64::_MM_HINT_T0);
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}

impl Model {
    fn from_rows(n_classes: usize, rows: Vec<(u64, Vec<(u16, f32)>)>) -> Model {
        let mut d = ModelData {
            n_classes,
            ..Default::default()
        };
        for (k, row) in rows {
            d.keys.push(k);
            d.rows.push((d.entries.len() as u32, row.len() as u32));
            d.entries.extend(row);
        }
        d.into()
    }

    #[inline]
    fn find(&self, f: u64) -> Option<Slot> {
        let k = slot_key(f);
        let mut i = (k as usize) & self.mask;
        loop {
            let s = self.slots[i];
            if s.key == k {
                return Some(s);
            }
            if s.key == 0 {
                return None;
            }
            i = (i + 1) & self.mask;
        }
    }

    /// Scores of every class for a feature set.
    #[inline]
    pub fn scores(&self, feats: &[u64], scores: &mut Vec<f32>) {
        let nc = self.n_classes;
        scores.clear();
        scores.resize(nc, 0.0);
        if self.slots.is_empty() {
            return;
        }
        for &f in feats {
            prefetch(&self.slots[(slot_key(f) as usize) & self.mask]);
        }
        let mut rows = [Slot::default(); 128];
        let mut n = 0;
        for &f in feats {
            if let Some(r) = self.find(f) {
                if r.dense != NO_DENSE {
                    prefetch(&self.dense[r.dense as usize]);
                } else {
                    prefetch(&self.entries[r.start as usize]);
                }
                if n < rows.len() {
                    rows[n] = r;
                    n += 1;
                }
            }
        }
        let scores = &mut scores[..nc];
        for r in &rows[..n] {
            if r.dense != NO_DENSE {
                let row = &self.dense[r.dense as usize..r.dense as usize + nc];
                for (s, w) in scores.iter_mut().zip(row) {
                    *s += *w;
                }
            } else {
                for &(c, w) in &self.entries[r.start as usize..(r.start + r.len) as usize] {
                    if let Some(s) = scores.get_mut(c as usize) {
                        *s += w;
                    }
                }
            }
        }
    }

    /// Number of features with weights.
    pub fn n_features(&self) -> usize {
        self.len
    }
}

/// Index of the best score among `allowed` classes (lowest index wins ties).
#[inline]
pub fn argmax(scores: &[f32], allowed: impl Fn(usize) -> bool) -> Option<usize> {
    let mut best: Option<(usize, f32)> = None;
    for (i, &s) in scores.iter().enumerate() {
        if allowed(i) && best.is_none_or(|(_, b)| s > b) {
            best = Some((i, s));
        }
    }
    best.map(|(i, _)| i)
}
