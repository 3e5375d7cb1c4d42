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

use crate::syntax::hugebuf::HugeBuf;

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

/// A trained, averaged model: open-addressing tables from feature hash to
/// a row of `(class, weight)` entries.
///
/// For scoring, the weights are fixed-point: `i16` with one scale per model
/// (`32767 / max |w|`, a resolution of about 0.1 % of the median weight),
/// summed exactly in `i32`, so the sums do not depend on the order of
/// addition, and a prediction touches half the memory of `f32` weights
/// (the parser reads ~35 dense rows per transition). Long rows (frequent
/// features: mostly tag templates) are kept dense and summed 16 classes at
/// a time. Scoring prefetches every slot and row before summing, so the
/// memory accesses of one prediction overlap. The stored form keeps the
/// `f32` weights.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(from = "ModelData", into = "ModelData")]
pub struct Model {
    /// Number of classes.
    pub n_classes: usize,
    /// Feature → row.
    table: Table,
    /// The averaged weights, as stored.
    entries: Vec<(u16, f32)>,
    /// `entries` in fixed point.
    q_entries: HugeBuf<(u16, i16)>,
    /// Dense rows in fixed point, `stride` each.
    q_dense: HugeBuf<i16>,
    /// `n_classes` rounded up to a multiple of [`LANES`].
    stride: usize,
    /// Weight of one fixed-point unit.
    unit: f32,
    /// For each dense row, where its entries start in `entries`.
    dense_src: Vec<u32>,
    len: usize,
}

/// One table slot (key 0 = empty): a sparse row of `len` entries at
/// `start` of `q_entries` or, with the [`DENSE`] bit in `len`, a dense row
/// at `start` of `q_dense`.
#[derive(Debug, Clone, Copy, Default)]
struct Slot {
    key: u64,
    start: u32,
    len: u32,
}

/// Slots per bucket: four 16-byte slots, one 64-byte cache line.
const BUCKET: usize = 4;

/// Hash table of slots, at most a quarter full, probed a bucket (one
/// cache line) at a time: a key lives in the first bucket from its home
/// that had a free slot when it was inserted, and a bucket fills in slot
/// order. So a lookup compares the four keys of its home bucket at once,
/// without branching on the outcome, and only a key absent from a full
/// home bucket (well under 1 % of the buckets at this load) goes on to the
/// next bucket.
///
/// Measured with `analyze` of LIMA (whole process, median of 7 runs
/// alternating with the old table), against linear probing one slot at a
/// time at half load: the buckets alone were 4 % faster, a quarter load
/// alone 6 %, both 8 %. Linear probing at 0.6 load (a 16 MB parser table
/// instead of 32 MB) was 25 % slower: the probe steps, branches the CPU
/// cannot predict, cost more than the cache the smaller table saves.
/// 8-byte slots (a 32-bit key tag, eight to a bucket, a 16 MB table) were
/// slower than the old table.
#[derive(Debug, Clone, Default)]
struct Table {
    /// Number of slots − 1 (a power of two, at least 16).
    mask: usize,
    slots: HugeBuf<Slot>,
}

impl Table {
    fn with_keys(n: usize) -> Table {
        let cap = (n * 4).next_power_of_two().max(16);
        Table {
            mask: cap - 1,
            slots: HugeBuf::filled(cap, Slot::default()),
        }
    }

    /// The first slot of `k`'s home bucket.
    #[inline(always)]
    fn home(&self, k: u64) -> usize {
        (k as usize).wrapping_mul(BUCKET) & self.mask
    }

    fn insert(&mut self, s: Slot) {
        let mut b = self.home(s.key);
        loop {
            for i in b..b + BUCKET {
                if self.slots[i].key == 0 || self.slots[i].key == s.key {
                    self.slots[i] = s;
                    return;
                }
            }
            b = (b + BUCKET) & self.mask;
        }
    }

    #[inline(always)]
    fn prefetch(&self, k: u64) {
        prefetch(&self.slots[self.home(k)]);
    }

    /// The slot of `k`, or an empty slot (`len` 0) when it has none.
    #[inline(always)]
    fn find(&self, k: u64) -> Slot {
        let b = self.home(k);
        let bucket: &[Slot; BUCKET] = self.slots[b..b + BUCKET].try_into().expect("one bucket");
        let hits = bucket
            .iter()
            .enumerate()
            .fold(0u32, |m, (i, s)| m | (((s.key == k) as u32) << i));
        if hits == 0 && bucket[BUCKET - 1].key != 0 {
            return self.find_beyond(k, b);
        }
        let s = bucket[(hits.trailing_zeros() as usize) & (BUCKET - 1)];
        Slot {
            len: if hits != 0 { s.len } else { 0 },
            ..s
        }
    }

    /// [`Table::find`] past a full home bucket starting at `b`.
    #[cold]
    #[inline(never)]
    fn find_beyond(&self, k: u64, mut b: usize) -> Slot {
        loop {
            b = (b + BUCKET) & self.mask;
            for s in &self.slots[b..b + BUCKET] {
                if s.key == k {
                    return *s;
                }
                if s.key == 0 {
                    return Slot::default();
                }
            }
        }
    }

    fn iter(&self) -> impl Iterator<Item = &Slot> {
        self.slots.iter().filter(|s| s.key != 0)
    }
}

/// Marks a dense row in [`Slot::len`].
const DENSE: u32 = 1 << 31;
/// Rows with at least this many entries are stored dense.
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
        let nc = d.n_classes;
        let stride = nc.div_ceil(LANES) * LANES;
        let max = d.entries.iter().map(|e| e.1.abs()).fold(0.0f32, f32::max);
        let unit = if max > 0.0 { max / 32767.0 } else { 1.0 };
        let q = |w: f32| (w / unit).round().clamp(-32767.0, 32767.0) as i16;
        let q_entries: Vec<(u16, i16)> = d.entries.iter().map(|&(c, w)| (c, q(w))).collect();
        let is_dense = |&(s, n): &(u32, u32)| {
            n as usize >= DENSE_MIN.min(nc.max(1))
                && d.entries[s as usize..(s + n) as usize]
                    .iter()
                    .all(|e| (e.0 as usize) < nc)
        };
        let mut table = Table::with_keys(d.keys.len());
        let mut q_dense = Vec::new();
        let mut dense_src = Vec::new();
        for (i, (k, &(s, n))) in d.keys.iter().zip(&d.rows).enumerate() {
            // the inserts land at random: start fetching a later one's bucket
            if let Some(&ahead) = d.keys.get(i + 16) {
                table.prefetch(slot_key(ahead));
            }
            let key = slot_key(*k);
            if is_dense(&(s, n)) {
                let off = q_dense.len();
                dense_src.push(s);
                q_dense.resize(off + stride, 0);
                for &(c, w) in &d.entries[s as usize..(s + n) as usize] {
                    q_dense[off + c as usize] = q(w);
                }
                table.insert(Slot {
                    key,
                    start: off as u32,
                    len: n | DENSE,
                });
            } else {
                table.insert(Slot {
                    key,
                    start: s,
                    len: n,
                });
            }
        }
        Model {
            n_classes: nc,
            table,
            entries: d.entries,
            q_entries: HugeBuf::from_slice(&q_entries),
            q_dense: HugeBuf::from_slice(&q_dense),
            stride,
            unit,
            dense_src,
            len: d.keys.len(),
        }
    }
}

impl From<Model> for ModelData {
    fn from(m: Model) -> ModelData {
        let stride = m.stride.max(1) as u32;
        let mut rows: Vec<(u64, u32, u32)> = m
            .table
            .iter()
            .map(|s| {
                if s.len & DENSE != 0 {
                    let src = m.dense_src[(s.start / stride) as usize];
                    (s.key, src, s.len & !DENSE)
                } else {
                    (s.key, s.start, s.len)
                }
            })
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

/// Prefetch hints (the values of `_MM_HINT_T0` and `_MM_HINT_T1`).
const TO_L1: i32 = 3;
const TO_L2: i32 = 2;

#[inline(always)]
fn prefetch_to<const HINT: i32, T>(p: *const T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: prefetching is a hint; any address is allowed.
    unsafe {
        std::arch::x86_64::_mm_prefetch::<HINT>(p as *const i8);
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}

#[inline(always)]
fn prefetch<T>(p: *const T) {
    prefetch_to::<TO_L1, T>(p)
}

/// Prefetch into L2 only (the dense rows: they are summed last, and
/// keeping them out of L1 leaves its fill buffers to the slots).
#[inline(always)]
fn prefetch_l2<T>(p: *const T) {
    prefetch_to::<TO_L2, T>(p)
}

/// Most features one prediction may use (the rest are ignored).
const MAX_FEATS: usize = 128;
/// Classes summed together (the width of a dense block).
const LANES: usize = 16;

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

    /// Fixed-point scores of every class for a feature set (exact sums;
    /// one unit is [`Model::unit`]).
    #[inline]
    pub fn scores_fixed(&self, feats: &[u64], acc: &mut Vec<i32>) {
        // no clearing: `sum` writes every lane before adding to any
        acc.resize(self.stride.max(self.n_classes), 0);
        if self.len == 0 {
            acc.fill(0);
        } else {
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2 (checked just above).
                unsafe { self.sum_avx2(feats, acc) };
                acc.truncate(self.n_classes);
                return;
            }
            self.sum(feats, acc);
        }
        acc.truncate(self.n_classes);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn sum_avx2(&self, feats: &[u64], acc: &mut [i32]) {
        self.sum(feats, acc)
    }

    #[inline(always)]
    fn sum(&self, feats: &[u64], acc: &mut [i32]) {
        let stride = self.stride;
        let feats = &feats[..feats.len().min(MAX_FEATS)];
        for &f in feats {
            self.table.prefetch(slot_key(f));
        }
        let mut dense = [0u32; MAX_FEATS];
        let mut nd = 0;
        let mut sparse = [(0u32, 0u32); MAX_FEATS];
        let mut ns = 0;
        // without branches on the outcome: a miss is a sparse row of no
        // entries, which is not kept
        for &f in feats {
            let r = self.table.find(slot_key(f));
            let is_dense = r.len & DENSE != 0;
            dense[nd] = r.start;
            sparse[ns] = (r.start, r.len);
            nd += is_dense as usize;
            ns += (!is_dense && r.len != 0) as usize;
            let row = if is_dense {
                self.q_dense.as_ptr().wrapping_add(r.start as usize) as *const u8
            } else {
                self.q_entries.as_ptr().wrapping_add(r.start as usize) as *const u8
            };
            prefetch(row);
        }
        for &s in &dense[..nd] {
            for off in (32..stride).step_by(32) {
                prefetch_l2(&self.q_dense[s as usize + off]);
            }
        }
        // dense rows, 16 classes at a time: the partial sums stay in
        // registers while every row is added, and then set every lane of
        // `acc` (so it needs no clearing)
        for b in (0..stride).step_by(LANES) {
            let mut a = [0i32; LANES];
            for &s in &dense[..nd] {
                let s = s as usize + b;
                let w: &[i16; LANES] = self.q_dense[s..s + LANES].try_into().expect("16 lanes");
                for (x, &y) in a.iter_mut().zip(w) {
                    *x += y as i32;
                }
            }
            acc[b..b + LANES].copy_from_slice(&a);
        }
        for &(s, n) in &sparse[..ns] {
            for &(c, w) in &self.q_entries[s as usize..(s + n) as usize] {
                if let Some(a) = acc.get_mut(c as usize) {
                    *a += w as i32;
                }
            }
        }
    }

    /// The weight of one fixed-point unit of [`Model::scores_fixed`].
    pub fn unit(&self) -> f32 {
        self.unit
    }

    /// Number of features with weights.
    pub fn n_features(&self) -> usize {
        self.len
    }
}

/// Index of the best fixed-point score among `allowed` classes (lowest
/// index wins ties).
#[inline]
pub fn argmax_fixed(scores: &[i32], allowed: impl Fn(usize) -> bool) -> Option<usize> {
    best_of(scores, allowed)
}

/// Index of the best score among `allowed` classes (lowest index wins ties).
#[inline]
pub fn argmax(scores: &[f32], allowed: impl Fn(usize) -> bool) -> Option<usize> {
    best_of(scores, allowed)
}

#[inline]
fn best_of<S: Copy + PartialOrd>(scores: &[S], allowed: impl Fn(usize) -> bool) -> Option<usize> {
    let mut best: Option<(usize, S)> = None;
    for (i, &s) in scores.iter().enumerate() {
        if allowed(i) && best.is_none_or(|(_, b)| s > b) {
            best = Some((i, s));
        }
    }
    best.map(|(i, _)| i)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    /// A model with dense rows (features updated for many classes) and
    /// sparse ones, and the exact `f32` scores of its stored weights.
    fn model() -> (Model, Vec<Vec<u64>>) {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let n_classes = 40;
        let mut t = Trainer::new(n_classes);
        let sets: Vec<Vec<u64>> = (0..300)
            .map(|_| {
                let mut f: Vec<u64> = (0..6).map(|_| rng.random_range(0..20u64)).collect();
                f.extend((0..10).map(|_| rng.random_range(0..5000u64)));
                f
            })
            .collect();
        for _ in 0..20 {
            for f in &sets {
                t.tick();
                t.update(
                    rng.random_range(0..n_classes),
                    rng.random_range(0..n_classes),
                    f,
                );
            }
        }
        (t.finish(0.0), sets)
    }

    fn exact(m: &Model, feats: &[u64]) -> Vec<f64> {
        let d: ModelData = m.clone().into();
        let mut s = vec![0f64; m.n_classes];
        for f in feats {
            if let Ok(i) = d.keys.binary_search(&slot_key(*f)) {
                let (a, n) = d.rows[i];
                for &(c, w) in &d.entries[a as usize..(a + n) as usize] {
                    s[c as usize] += w as f64;
                }
            }
        }
        s
    }

    #[test]
    fn fixed_point_scores_are_the_weights_within_half_a_unit_each() {
        let (m, sets) = model();
        assert!(m.dense_src.len() > 5, "the test needs dense rows");
        let mut acc = Vec::new();
        for f in &sets {
            m.scores_fixed(f, &mut acc);
            let want = exact(&m, f);
            assert_eq!(acc.len(), m.n_classes);
            for (a, w) in acc.iter().zip(&want) {
                let err = (*a as f64 * m.unit() as f64 - w).abs();
                assert!(err <= f.len() as f64 * m.unit() as f64 * 0.51, "{a} vs {w}");
            }
        }
    }

    #[test]
    fn the_table_finds_every_key_past_full_buckets_and_no_other() {
        // 620 keys in a 4,096-slot table (1,024 buckets): 200 of them share
        // one home bucket (so it and the 49 buckets after it overflow), 20
        // share the last one (and wrap around to the first), the rest
        // spread
        let mut keys: Vec<u64> = (0..200u64).map(|i| (i + 1) << 32 | 5).collect();
        keys.extend((0..20u64).map(|i| (i + 1) << 32 | 1023));
        keys.extend((0..400u64).map(|i| mix(i + 1000)));
        let mut t = Table::with_keys(keys.len());
        assert_eq!(t.mask + 1, 4096);
        for (i, &k) in keys.iter().enumerate() {
            t.insert(Slot {
                key: k,
                start: i as u32,
                len: 1,
            });
        }
        for (i, &k) in keys.iter().enumerate() {
            let s = t.find(k);
            assert_eq!((s.key, s.start, s.len), (k, i as u32, 1), "key {k:#x}");
        }
        // absent keys with the crowded homes, and elsewhere
        let crowded = (500..700u64).flat_map(|i| [i << 32 | 5, i << 32 | 1023]);
        for k in crowded.chain((0..1000).map(|i| mix(i + 9000))) {
            assert_eq!(t.find(k).len, 0, "absent key {k:#x} found");
        }
    }

    #[test]
    fn a_stored_model_loads_back_identical() {
        let (m, sets) = model();
        let bytes = bincode::serialize(&m).unwrap();
        let back: Model = bincode::deserialize(&bytes).unwrap();
        assert_eq!(bincode::serialize(&back).unwrap(), bytes);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for f in &sets {
            m.scores_fixed(f, &mut a);
            back.scores_fixed(f, &mut b);
            assert_eq!(a, b);
        }
    }
}
