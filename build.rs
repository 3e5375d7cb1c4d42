//! Compiles `models/cmudict_syllables.tsv` into static lookup tables, so a
//! process does not parse and hash 126k lines before its first word.
//!
//! Output (in `OUT_DIR`):
//! - `cmudict_short.bin`: open-addressing table of the headwords of 1–8
//!   bytes, one 16-byte slot each (the word's bytes packed little-endian
//!   into a `u64`, then the count as a `u64`; key 0 = empty), in the
//!   target's byte order;
//! - `cmudict_mid.bin`: headwords of 9–16 bytes, one 32-byte slot each
//!   (the packed word as a `u128`, then the count as a `u128`);
//! - `cmudict_table.rs`: the tables' sizes and the other headwords (empty
//!   or longer than 16 bytes) as a sorted array searched by binary search.
//!
//! It also links the `corplex` executable position-dependent (`-no-pie`)
//! on Linux/glibc: the binary's 77k relative relocations (vtables, panic
//! locations, string tables of the dependencies) are then resolved at link
//! time instead of by the dynamic loader in every process, which wrote
//! 1.8 MB of `.data.rel.ro` (copy-on-write page faults) before `main` —
//! half of a small run (measured: 3.6 ms to start against 5.9–7.1 ms for a
//! PIE with packed relocations). The cost: the executable's own image is
//! not address-randomized (its libraries still are). `CORPLEX_PIE=1` builds
//! a PIE with packed relative relocations (`-z pack-relative-relocs`,
//! DT_RELR: glibc 2.36, binutils 2.38); `CORPLEX_PIE=plain` a PIE with no
//! extra flag (older toolchains).
//!
//! The slot of a packed key `k` is `hash(k) & (slots - 1)` and on, linearly;
//! `hash` is [`slot_hash`] here and `slot_hash` in `src/text/syllables.rs`
//! (the test `compiled_table_matches_tsv` checks the two agree on every
//! entry).

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::PathBuf;

const TSV: &str = "models/cmudict_syllables.tsv";

/// Same as `slot_hash` in `src/text/syllables.rs`.
fn slot_hash(key: u128) -> u64 {
    let mix = (key as u64) ^ ((key >> 64) as u64).rotate_left(29);
    mix.wrapping_mul(0x9E37_79B9_7F4A_7C15)
}

/// Same as `Dict::pack` in `src/text/syllables.rs`.
fn pack(w: &[u8]) -> u128 {
    w.iter().rev().fold(0u128, |k, &c| (k << 8) | c as u128)
}

/// Slots (log2) for `n` keys: load factor at most 0.7.
fn bits_for(n: usize) -> u32 {
    let mut bits = 4;
    while (1usize << bits) * 7 < n * 10 {
        bits += 1;
    }
    bits
}

/// Linear-probing table of `(packed key, count)`; slots in order.
fn table(entries: &[(u128, u8)]) -> (u32, Vec<(u128, u8)>) {
    let bits = bits_for(entries.len());
    let mask = (1usize << bits) - 1;
    let mut slots = vec![(0u128, 0u8); 1 << bits];
    for &(k, n) in entries {
        debug_assert_ne!(k, 0);
        let mut i = (slot_hash(k) >> (64 - bits)) as usize;
        while slots[i].0 != 0 {
            i = (i + 1) & mask;
        }
        slots[i] = (k, n);
    }
    (bits, slots)
}

fn main() {
    println!("cargo:rerun-if-changed={TSV}");
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-env-changed=CORPLEX_PIE");
    let os = std::env::var("CARGO_CFG_TARGET_OS").unwrap_or_default();
    let env = std::env::var("CARGO_CFG_TARGET_ENV").unwrap_or_default();
    if os == "linux" && env == "gnu" {
        match std::env::var("CORPLEX_PIE").as_deref() {
            Err(_) => println!("cargo:rustc-link-arg-bins=-no-pie"),
            Ok("plain") => {}
            Ok(_) => println!("cargo:rustc-link-arg-bins=-Wl,-z,pack-relative-relocs"),
        }
    }
    let text = std::fs::read_to_string(TSV).expect("models/cmudict_syllables.tsv");
    let big_endian = std::env::var("CARGO_CFG_TARGET_ENDIAN").as_deref() == Ok("big");
    let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("OUT_DIR"));

    // The same parse the table had at run time: `#` lines and empty lines
    // skipped, `word<TAB>count`, counts that are not a u8 skipped, the
    // first entry of a word wins.
    let mut seen: HashMap<&str, u8> = HashMap::new();
    let mut order: Vec<&str> = Vec::new();
    for line in text.lines() {
        if line.starts_with('#') || line.is_empty() {
            continue;
        }
        if let Some((w, n)) = line.split_once('\t') {
            if let Ok(n) = n.parse::<u8>() {
                if !seen.contains_key(w) {
                    seen.insert(w, n);
                    order.push(w);
                }
            }
        }
    }

    let (mut short, mut mid, mut other) = (Vec::new(), Vec::new(), Vec::new());
    for &w in &order {
        let b = w.as_bytes();
        let n = seen[w];
        match b.len() {
            // a packed word with a NUL byte collides with a shorter one;
            // such words were never found at run time either
            1..=16 if b.contains(&0) => {}
            1..=8 => short.push((pack(b), n)),
            9..=16 => mid.push((pack(b), n)),
            _ => other.push((w, n)),
        }
    }
    other.sort_unstable();

    let (short_bits, short_slots) = table(&short);
    let (mid_bits, mid_slots) = table(&mid);
    let mut bytes = Vec::with_capacity(short_slots.len() * 16);
    for &(k, n) in &short_slots {
        let (k, n) = (k as u64, n as u64);
        if big_endian {
            bytes.extend_from_slice(&k.to_be_bytes());
            bytes.extend_from_slice(&n.to_be_bytes());
        } else {
            bytes.extend_from_slice(&k.to_le_bytes());
            bytes.extend_from_slice(&n.to_le_bytes());
        }
    }
    std::fs::write(out.join("cmudict_short.bin"), &bytes).expect("write cmudict_short.bin");
    let mut bytes = Vec::with_capacity(mid_slots.len() * 32);
    for &(k, n) in &mid_slots {
        let n = n as u128;
        if big_endian {
            bytes.extend_from_slice(&k.to_be_bytes());
            bytes.extend_from_slice(&n.to_be_bytes());
        } else {
            bytes.extend_from_slice(&k.to_le_bytes());
            bytes.extend_from_slice(&n.to_le_bytes());
        }
    }
    std::fs::write(out.join("cmudict_mid.bin"), &bytes).expect("write cmudict_mid.bin");

    let mut rs = String::new();
    writeln!(rs, "// Generated by build.rs from {TSV}.").unwrap();
    writeln!(rs, "const SHORT_BITS: u32 = {short_bits};").unwrap();
    writeln!(rs, "const MID_BITS: u32 = {mid_bits};").unwrap();
    writeln!(rs, "const SHORT_WORDS: usize = {};", short.len()).unwrap();
    writeln!(rs, "const MID_WORDS: usize = {};", mid.len()).unwrap();
    writeln!(
        rs,
        "static SHORT: Aligned<[u8; {}]> = Aligned(*include_bytes!(concat!(env!(\"OUT_DIR\"), \"/cmudict_short.bin\")));",
        short_slots.len() * 16
    )
    .unwrap();
    writeln!(
        rs,
        "static MID: Aligned<[u8; {}]> = Aligned(*include_bytes!(concat!(env!(\"OUT_DIR\"), \"/cmudict_mid.bin\")));",
        mid_slots.len() * 32
    )
    .unwrap();
    writeln!(rs, "static OTHER: [(&str, u8); {}] = [", other.len()).unwrap();
    for (w, n) in &other {
        writeln!(rs, "    ({w:?}, {n}),").unwrap();
    }
    writeln!(rs, "];").unwrap();
    std::fs::write(out.join("cmudict_table.rs"), rs).expect("write cmudict_table.rs");
}
