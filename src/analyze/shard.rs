//! Shards: one corpus split into `N` disjoint parts that can be analysed
//! apart (on `N` machines, a Slurm array) and merged exactly.
//!
//! Items are dealt by position: the `k`-th item a reader yields (0-based,
//! counting every item it yields, in file order) belongs to shard
//! `k % N`. Readers never yield empty items (each item is trimmed and an
//! empty one is no item), so empty lines or records count in no shard, and
//! a shard's items are the same whatever the format the corpus is read
//! from, provided the reader yields the same items. Every item is in
//! exactly one shard, so the shards' accumulators merge into the whole
//! corpus's, exactly.

use std::fmt;
use std::str::FromStr;

use crate::corpus::{CorpusSpec, ReadOptions};
use crate::error::{Error, Result};

use super::{run_spec, CorpusResult, Settings};

/// Shard `index` of `count` (`0 <= index < count`): the items at
/// positions `k` with `k % count == index`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Shard {
    /// 0-based shard number.
    pub index: u32,
    /// Number of shards.
    pub count: u32,
}

impl Shard {
    /// Shard `index` of `count`; a usage error unless `0 <= index < count`.
    pub fn new(index: u32, count: u32) -> Result<Shard> {
        if count == 0 {
            return Err(Error::Usage(
                "shard `I/N`: N must be at least 1".to_string(),
            ));
        }
        if index >= count {
            return Err(Error::Usage(format!(
                "shard `{index}/{count}`: I must be below N (shards are 0 to {})",
                count - 1
            )));
        }
        Ok(Shard { index, count })
    }

    /// Whether the item at 0-based `position` belongs to this shard.
    pub fn takes(&self, position: u64) -> bool {
        position % u64::from(self.count) == u64::from(self.index)
    }
}

impl FromStr for Shard {
    type Err = Error;
    /// `I/N`, e.g. `3/64` (decimal, no sign); a usage error otherwise.
    fn from_str(s: &str) -> Result<Shard> {
        let bad = || {
            Error::Usage(format!(
                "shard `{s}`: expected I/N with 0 <= I < N (e.g. 0/4)"
            ))
        };
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let num = |t: &str| -> Result<u32> {
            let t = t.trim();
            if t.is_empty() || !t.bytes().all(|b| b.is_ascii_digit()) {
                return Err(bad());
            }
            t.parse().map_err(|_| bad())
        };
        Shard::new(num(i)?, num(n)?)
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// [`super::analyze_spec`] over one shard of the corpus (all of it with
/// `None`). The reader reads the whole corpus (skipped records are
/// reported as by a whole run) and only the shard's items are analysed.
/// A shard may be empty (more shards than items); the corpus may not.
pub fn analyze_shard(
    spec: &CorpusSpec,
    opts: &ReadOptions,
    settings: &Settings,
    shard: Option<Shard>,
    quiet: bool,
) -> Result<CorpusResult> {
    run_spec(spec, opts, settings, quiet, None, shard)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_rejects() {
        assert_eq!(
            "3/7".parse::<Shard>().unwrap(),
            Shard { index: 3, count: 7 }
        );
        assert_eq!("0/1".parse::<Shard>().unwrap().to_string(), "0/1");
        for bad in [
            "", "3", "3/", "/3", "7/7", "8/7", "0/0", "-1/3", "a/3", "1/b", "1/2/3", "+1/2",
        ] {
            let e = bad.parse::<Shard>().unwrap_err();
            assert!(matches!(e, Error::Usage(_)), "{bad}: {e:?}");
            assert_eq!(e.exit_code(), 2);
        }
    }

    #[test]
    fn every_position_is_in_exactly_one_shard() {
        for n in 1..9u32 {
            for k in 0..100u64 {
                let owners = (0..n).filter(|&i| Shard::new(i, n).unwrap().takes(k));
                assert_eq!(owners.count(), 1);
            }
        }
        assert!(Shard::new(2, 3).unwrap().takes(5));
        assert!(!Shard::new(2, 3).unwrap().takes(4));
    }
}
