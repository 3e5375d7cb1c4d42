//! Assembly helpers: seeded random streams, the object sample of a commands
//! prompt, and `objects_on_table` (used objects plus 1 or 3 distractors).
//!
//! Every stream is derived from the run's seed and a label, never from the
//! order in which answers arrive, so the dataset does not depend on timing.

use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A random stream for `(seed, label, a, b)`.
pub fn stream(seed: u64, label: &str, a: u64, b: u64) -> ChaCha8Rng {
    let mut h: u64 = 0xcbf29ce484222325 ^ seed;
    for byte in label.bytes().chain(a.to_le_bytes()).chain(b.to_le_bytes()) {
        h ^= u64::from(byte);
        h = h.wrapping_mul(0x100000001b3);
    }
    ChaCha8Rng::seed_from_u64(h ^ seed.rotate_left(17))
}

/// `n` distinct names of `names` in random order (all when fewer).
pub fn sample_names(rng: &mut ChaCha8Rng, names: &[String], n: usize) -> Vec<String> {
    let idx = rand::seq::index::sample(rng, names.len(), n.min(names.len()));
    idx.iter().map(|i| names[i].clone()).collect()
}

/// The objects in front of the robot for command `index`: the used objects
/// plus `k` distractors (`k` drawn from `counts`) from `pool`, shuffled.
pub fn objects_on_table(
    seed: u64,
    index: usize,
    used: &[String],
    pool: &[String],
    counts: &[usize],
) -> Vec<String> {
    let mut rng = stream(seed, "table", index as u64, 0);
    let k = counts[rng.random_range(0..counts.len())];
    let mut candidates: Vec<&String> = pool
        .iter()
        .filter(|p| !used.iter().any(|u| u.eq_ignore_ascii_case(p)))
        .collect();
    candidates.shuffle(&mut rng);
    let mut table: Vec<String> = used.to_vec();
    table.extend(candidates.into_iter().take(k).cloned());
    table.shuffle(&mut rng);
    table
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_is_seeded_and_adds_distractors() {
        let pool: Vec<String> = (0..10).map(|i| format!("O{i}")).collect();
        let used = vec!["O1".to_string(), "O2".to_string()];
        let a = objects_on_table(7, 3, &used, &pool, &[1, 3]);
        let b = objects_on_table(7, 3, &used, &pool, &[1, 3]);
        assert_eq!(a, b);
        assert!(a.len() == 3 || a.len() == 5);
        assert!(used.iter().all(|u| a.contains(u)));
        let mut lens = std::collections::BTreeSet::new();
        for i in 0..50 {
            lens.insert(objects_on_table(7, i, &used, &pool, &[1, 3]).len());
        }
        assert_eq!(lens.into_iter().collect::<Vec<_>>(), vec![3, 5]);
        let mut r = stream(1, "x", 0, 0);
        let s = sample_names(&mut r, &pool, 4);
        assert_eq!(s.len(), 4);
        assert_eq!(sample_names(&mut r, &pool[..2], 4).len(), 2);
    }
}
