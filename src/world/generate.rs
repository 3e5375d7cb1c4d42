//! `corplex world generate`: COST-format train and test splits with plans
//! proven by execution.
//!
//! Every item is a task drawn from a family (uniformly), its required
//! objects plus 1–3 distractors that do not change the goal, listed in the
//! canonical table order ([`super::objects::canonical_order`]); a
//! phrasing of the family; and the reference plan, executed and
//! goal-checked before it is written. The split is seeded: per family about
//! a fifth of the phrasings (never all verbs of a frame nor all frames of a
//! verb) and about a tenth of the object combinations (the sorted set of
//! objects a command involves) are held out, and an item goes to the test
//! split when its phrasing or its combination is held out — so no test
//! (phrasing, combination) pair occurs in training.
//!
//! The test split is the first `n_test` held-out items of the seeded stream,
//! so it depends on the seed and its size only: more training items, a dev
//! split (the next `dev` held-out items) or per-family training weights
//! (decided with a second seeded stream, so the first is not disturbed)
//! leave `test.json` byte-identical.

use std::collections::{BTreeMap, HashSet};
use std::path::Path;

use rand::seq::{IndexedRandom, SliceRandom};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};

use crate::cost::{prompt_text, Dataset, Record};
use crate::error::{Error, Result};

use super::objects::{canonical_order, Colour, Obj, Shape};
use super::phrasing::{family_phrasings, Phrasing};
use super::state::{Region, Target, World};
use super::task::{Family, Selector, Task};

/// Share of each family's phrasings held out for the test split.
pub const HELD_OUT_PHRASING_SHARE: f64 = 0.2;
/// Share of object combinations held out for the test split.
pub const HELD_OUT_COMBINATION_SHARE: f64 = 0.1;

/// What `world generate` produces.
#[derive(Debug, Clone)]
pub struct Generated {
    /// The training split.
    pub train: Dataset,
    /// The test split.
    pub test: Dataset,
    /// The dev split (empty unless asked for): held-out items like the
    /// test's, disjoint from it, for tuning without touching the test.
    pub dev: Dataset,
    /// `split.json`: seed, sizes, per-family phrasing counts and held-out ids.
    pub manifest: Value,
}

fn movable(rng: &mut ChaCha8Rng) -> Obj {
    let c = *Colour::ALL.choose(rng).expect("colours");
    if rng.random_range(0..6) == 0 {
        Obj::cube(c)
    } else {
        Obj::block(c, *Shape::ALL.choose(rng).expect("shapes"))
    }
}

fn distinct_movables(rng: &mut ChaCha8Rng, n: usize) -> Vec<Obj> {
    let mut v: Vec<Obj> = Vec::new();
    while v.len() < n {
        let o = movable(rng);
        if !v.contains(&o) {
            v.push(o);
        }
    }
    v
}

fn colours(rng: &mut ChaCha8Rng, k: usize) -> Vec<Colour> {
    let mut c = Colour::ALL.to_vec();
    c.shuffle(rng);
    c.truncate(k);
    c
}

/// A selector other than `Blocks`, and `k` distinct objects it selects.
fn selection(rng: &mut ChaCha8Rng, k: usize) -> (Selector, Vec<Obj>) {
    match rng.random_range(0..3) {
        0 => {
            let s = *Shape::ALL.choose(rng).expect("shapes");
            let objs = colours(rng, k.min(4))
                .into_iter()
                .map(|c| Obj::block(c, s))
                .collect();
            (Selector::Shape(s), objs)
        }
        1 => {
            let c = *Colour::ALL.choose(rng).expect("colours");
            let mut shapes = Shape::ALL.to_vec();
            shapes.shuffle(rng);
            let objs = shapes
                .into_iter()
                .take(k)
                .map(|s| Obj::block(c, s))
                .collect();
            (Selector::Colour(c), objs)
        }
        _ => {
            let objs = colours(rng, k.min(4)).into_iter().map(Obj::cube).collect();
            (Selector::Cubes, objs)
        }
    }
}

/// A task of the family and the objects it needs.
fn sample_task(f: Family, rng: &mut ChaCha8Rng) -> (Task, Vec<Obj>) {
    let region = |rng: &mut ChaCha8Rng| *Region::ALL.choose(rng).expect("regions");
    match f {
        Family::SameColourBowls => {
            let k = rng.random_range(1..=3);
            let cs = colours(rng, k);
            let (sel, objs): (Selector, Vec<Obj>) = match rng.random_range(0..3) {
                0 => (
                    Selector::Blocks,
                    cs.iter()
                        .map(|&c| Obj::block(c, *Shape::ALL.choose(rng).expect("shapes")))
                        .collect(),
                ),
                1 => {
                    let s = *Shape::ALL.choose(rng).expect("shapes");
                    (
                        Selector::Shape(s),
                        cs.iter().map(|&c| Obj::block(c, s)).collect(),
                    )
                }
                _ => (Selector::Cubes, cs.iter().map(|&c| Obj::cube(c)).collect()),
            };
            let mut req = objs;
            req.extend(cs.iter().map(|&c| Obj::bowl(c)));
            (Task::SameColourBowls { sel }, req)
        }
        Family::AllIntoBowl => {
            let k = rng.random_range(1..=3);
            let (sel, mut req) = selection(rng, k);
            let bowl = Obj::bowl(*Colour::ALL.choose(rng).expect("colours"));
            req.push(bowl);
            (Task::AllIntoBowl { sel, bowl }, req)
        }
        Family::AllToRegion => {
            let k = rng.random_range(1..=3);
            let (sel, req) = selection(rng, k);
            (
                Task::AllToRegion {
                    sel,
                    region: region(rng),
                },
                req,
            )
        }
        Family::Stack => {
            let n = rng.random_range(2..=3);
            let order = distinct_movables(rng, n);
            (
                Task::Stack {
                    order: order.clone(),
                },
                order,
            )
        }
        Family::StackAll => {
            let k = rng.random_range(2..=3);
            let (sel, req) = selection(rng, k);
            (Task::StackAll { sel }, req)
        }
        Family::Corners => {
            let k = rng.random_range(2..=4);
            let (sel, req) = selection(rng, k);
            (Task::Corners { sel }, req)
        }
        Family::Row => {
            let k = rng.random_range(2..=4);
            let (sel, req) = selection(rng, k);
            (Task::Row { sel }, req)
        }
        Family::RowOrder => {
            let n = rng.random_range(2..=4);
            let order = distinct_movables(rng, n);
            (
                Task::RowOrder {
                    order: order.clone(),
                },
                order,
            )
        }
        Family::TrafficLight => {
            let sel = if rng.random_range(0..4) == 0 {
                Selector::Cubes
            } else {
                Selector::Shape(*Shape::ALL.choose(rng).expect("shapes"))
            };
            let req = [Colour::Red, Colour::Yellow, Colour::Green]
                .into_iter()
                .map(|c| match sel {
                    Selector::Shape(s) => Obj::block(c, s),
                    _ => Obj::cube(c),
                })
                .collect();
            (Task::TrafficLight { sel }, req)
        }
        Family::SortByColour => {
            let patterns: [&[usize]; 4] = [&[2, 1], &[1, 2], &[2, 2], &[2, 1, 1]];
            let counts = *patterns.choose(rng).expect("patterns");
            let cs = colours(rng, counts.len());
            let mut req = Vec::new();
            for (c, &n) in cs.iter().zip(counts) {
                let mut shapes = Shape::ALL.to_vec();
                shapes.shuffle(rng);
                req.extend(shapes.into_iter().take(n).map(|s| Obj::block(*c, s)));
            }
            (Task::SortByColour, req)
        }
        Family::NextTo => {
            let obj = movable(rng);
            let anchor = loop {
                let a = if rng.random_range(0..4) == 0 {
                    Obj::bowl(*Colour::ALL.choose(rng).expect("colours"))
                } else {
                    movable(rng)
                };
                if a != obj {
                    break a;
                }
            };
            (Task::NextTo { obj, anchor }, vec![obj, anchor])
        }
        Family::PlaceOne => {
            let obj = movable(rng);
            let (target, other) = match rng.random_range(0..3) {
                0 => (Target::Region(region(rng)), None),
                1 => {
                    let b = Obj::bowl(*Colour::ALL.choose(rng).expect("colours"));
                    (Target::In(b), Some(b))
                }
                _ => {
                    let x = loop {
                        let x = movable(rng);
                        if x != obj {
                            break x;
                        }
                    };
                    (Target::On(x), Some(x))
                }
            };
            let mut req = vec![obj];
            req.extend(other);
            (Task::PlaceOne { obj, target }, req)
        }
        Family::PlaceTwo => {
            let ab = distinct_movables(rng, 2);
            let ra = region(rng);
            let rb = loop {
                let r = region(rng);
                if r != ra {
                    break r;
                }
            };
            (
                Task::PlaceTwo {
                    a: ab[0],
                    ra,
                    b: ab[1],
                    rb,
                },
                ab,
            )
        }
    }
}

fn sorted(mut v: Vec<Obj>) -> Vec<Obj> {
    v.sort();
    v
}

/// The objects on the table: the required ones plus 1–3 distractors that
/// leave the goal as it is, in the canonical order ([`canonical_order`]).
fn table_for(task: &Task, required: Vec<Obj>, rng: &mut ChaCha8Rng) -> Option<Vec<Obj>> {
    let mut table: Vec<Obj> = Vec::new();
    for o in required {
        if !table.contains(&o) {
            table.push(o);
        }
    }
    let base = sorted(task.involved(&table)?);
    let want = rng.random_range(1..=3);
    let universe = Obj::universe();
    let mut added = 0;
    for _ in 0..40 {
        if added == want {
            break;
        }
        let d = *universe.choose(rng).expect("universe");
        if table.contains(&d) {
            continue;
        }
        let mut t = table.clone();
        t.push(d);
        if task.involved(&t).map(sorted).as_ref() == Some(&base) {
            table = t;
            added += 1;
        }
    }
    // The shuffle only keeps the seeded stream of earlier versions (items
    // whose tables differed only in order are now duplicates, dropped);
    // the list is then put in canonical order.
    table.shuffle(rng);
    canonical_order(&mut table);
    Some(table)
}

/// The key of an object combination: the sorted names of the objects a
/// command involves.
pub fn combination_key(used: &[String]) -> String {
    let mut v = used.to_vec();
    v.sort();
    v.join(" + ")
}

fn mix(seed: u64, text: &str) -> u64 {
    // FNV-1a, then a splitmix finalizer: stable across platforms and runs.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325 ^ seed.wrapping_mul(0x9e37_79b9_7f4a_7c15);
    for b in text.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h ^= h >> 30;
    h = h.wrapping_mul(0xbf58_476d_1ce4_e5b9);
    h ^= h >> 27;
    h = h.wrapping_mul(0x94d0_49bb_1331_11eb);
    h ^ (h >> 31)
}

/// Whether an object combination is held out of training under this seed.
pub fn combination_held_out(seed: u64, key: &str) -> bool {
    (mix(seed, key) % 10_000) < (HELD_OUT_COMBINATION_SHARE * 10_000.0) as u64
}

/// The phrasings held out of training under this seed, per family: about
/// [`HELD_OUT_PHRASING_SHARE`] of them, keeping every frame and every verb
/// of the family in training.
pub fn held_out_phrasings(seed: u64) -> BTreeMap<Family, Vec<&'static str>> {
    let mut out = BTreeMap::new();
    for f in Family::ALL {
        let ps = family_phrasings(f);
        let k = ((ps.len() as f64 * HELD_OUT_PHRASING_SHARE).round() as usize).max(1);
        let mut order: Vec<&Phrasing> = ps.clone();
        let mut rng = ChaCha8Rng::seed_from_u64(mix(seed, f.name()));
        order.shuffle(&mut rng);
        let mut held: Vec<&Phrasing> = Vec::new();
        for p in order {
            if held.len() == k {
                break;
            }
            let trained = |q: &Phrasing| !held.iter().any(|h| h.id == q.id) && q.id != p.id;
            let frame_left = ps.iter().any(|q| trained(q) && q.frame == p.frame);
            let verb_left = ps.iter().any(|q| trained(q) && q.verb == p.verb);
            if frame_left && verb_left {
                held.push(p);
            }
        }
        let mut ids: Vec<&'static str> = held.iter().map(|p| p.id.as_str()).collect();
        ids.sort();
        out.insert(f, ids);
    }
    out
}

/// One proven item.
fn item(f: Family, rng: &mut ChaCha8Rng) -> Result<Option<(Record, &'static Phrasing, String)>> {
    let (task, required) = sample_task(f, rng);
    let Some(table) = table_for(&task, required, rng) else {
        return Ok(None);
    };
    let phr = *family_phrasings(f).choose(rng).expect("phrasings");
    let command = phr
        .render(&task)
        .ok_or_else(|| Error::Other(format!("{}: cannot render {task:?}", phr.id)))?;
    let plan = task
        .plan(&table)
        .ok_or_else(|| Error::Other(format!("no reference plan for {task:?} on {table:?}")))?;
    // Prove the plan: it executes and reaches the goal.
    let mut w = World::new(&table);
    w.run(&plan)
        .map_err(|e| Error::Other(format!("reference plan of {command:?} is illegal: {e}")))?;
    task.check(&w).map_err(|e| {
        Error::Other(format!(
            "reference plan of {command:?} misses the goal: {e}"
        ))
    })?;
    let used: Vec<String> = task
        .involved(&table)
        .unwrap_or_default()
        .iter()
        .map(Obj::name)
        .collect();
    let key = combination_key(&used);
    Ok(Some((
        Record {
            objects_on_table: table.iter().map(Obj::name).collect(),
            used_objects: used,
            command,
            steps: plan,
            family: Some(f.name().to_string()),
        },
        phr,
        key,
    )))
}

/// What to generate.
#[derive(Debug, Clone)]
pub struct Options {
    /// Items in train plus test (the dev split comes on top).
    pub n: usize,
    /// Seed of the stream, the held-out phrasings and combinations.
    pub seed: u64,
    /// Share of `n` in the test split.
    pub test_fraction: f64,
    /// Held-out items for `dev.json` (0: none).
    pub dev: usize,
    /// Relative weight of each family in the training split (1 where
    /// absent): a training item of family `f` is kept with probability
    /// `w(f) / max w`. The test and dev splits keep the uniform mix.
    pub train_weights: BTreeMap<Family, f64>,
}

impl Options {
    /// `n` items, `test_fraction` of them test, no dev split, uniform weights.
    pub fn new(n: usize, seed: u64, test_fraction: f64) -> Self {
        Options {
            n,
            seed,
            test_fraction,
            dev: 0,
            train_weights: BTreeMap::new(),
        }
    }
}

/// Parse `FAMILY=WEIGHT` (a family name and a positive number).
pub fn parse_weight(text: &str) -> std::result::Result<(Family, f64), String> {
    let (name, w) = text
        .split_once('=')
        .ok_or_else(|| format!("`{text}`: expected FAMILY=WEIGHT"))?;
    let f = Family::parse(name.trim()).ok_or_else(|| {
        let names: Vec<&str> = Family::ALL.iter().map(|f| f.name()).collect();
        format!("unknown family `{name}` (one of: {})", names.join(", "))
    })?;
    let w: f64 = w
        .trim()
        .parse()
        .map_err(|_| format!("`{w}`: the weight must be a number"))?;
    if !(w > 0.0 && w.is_finite()) {
        return Err(format!("`{text}`: the weight must be above 0"));
    }
    Ok((f, w))
}

/// The most items (`n` plus `dev`) one run may ask for, so that a huge
/// `--n` is a usage error instead of an allocation failure.
pub const MAX_ITEMS: usize = 10_000_000;

/// Generate the splits `opts` asks for (`round(n * test_fraction)` of the
/// `n` items test).
pub fn generate(opts: &Options) -> Result<Generated> {
    let (n, seed, test_fraction) = (opts.n, opts.seed, opts.test_fraction);
    if n < 2 {
        return Err(Error::Usage("--n must be at least 2".into()));
    }
    if n > MAX_ITEMS {
        return Err(Error::Usage(format!("--n must be at most {MAX_ITEMS}")));
    }
    if opts.dev > MAX_ITEMS - n {
        return Err(Error::Usage(format!(
            "--n plus --dev must be at most {MAX_ITEMS}"
        )));
    }
    if !(test_fraction > 0.0 && test_fraction < 1.0) {
        return Err(Error::Usage(
            "--test-fraction must be between 0 and 1 (exclusive)".into(),
        ));
    }
    let n_test = ((n as f64 * test_fraction).round() as usize).clamp(1, n - 1);
    let n_train = n - n_test;
    let n_held = n_test + opts.dev;
    let max_w = opts.train_weights.values().fold(1.0f64, |a, &b| a.max(b));
    let keep = |f: Family| opts.train_weights.get(&f).copied().unwrap_or(1.0) / max_w;
    // Keeping or dropping a training item uses its own stream, so the main
    // stream (and with it the test split) is the same for any weights.
    let mut keep_rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7261_696e_7765_6967);
    let held = held_out_phrasings(seed);
    let held_ids: HashSet<&str> = held.values().flatten().copied().collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut train = Vec::with_capacity(n_train);
    let mut test = Vec::with_capacity(n_test);
    let mut dev = Vec::with_capacity(opts.dev);
    let mut seen: HashSet<String> = HashSet::new();
    let mut counts: BTreeMap<Family, (usize, usize, usize)> = BTreeMap::new();
    let (mut unseen_phrasing, mut unseen_combination) = (0usize, 0usize);
    let limit = 200 * n + 10_000;
    let mut attempts = 0;
    while train.len() < n_train || test.len() + dev.len() < n_held {
        attempts += 1;
        if attempts > limit {
            return Err(Error::Other(format!(
                "could not draw {} distinct items in {limit} attempts (train {}, test {}, dev {})",
                n + opts.dev,
                train.len(),
                test.len(),
                dev.len()
            )));
        }
        let f = Family::ALL[rng.random_range(0..Family::ALL.len())];
        let Some((rec, phr, key)) = item(f, &mut rng)? else {
            continue;
        };
        let p_held = held_ids.contains(phr.id.as_str());
        let c_held = combination_held_out(seed, &key);
        let is_test = p_held || c_held;
        if (is_test && test.len() + dev.len() >= n_held) || (!is_test && train.len() >= n_train) {
            continue;
        }
        if !is_test && keep(f) < 1.0 && keep_rng.random::<f64>() >= keep(f) {
            continue;
        }
        if !seen.insert(prompt_text(&rec.objects_on_table, &rec.command)) {
            continue;
        }
        let c = counts.entry(f).or_default();
        if is_test && test.len() >= n_test {
            c.2 += 1;
            dev.push(rec);
        } else if is_test {
            c.1 += 1;
            if p_held {
                unseen_phrasing += 1;
            } else {
                unseen_combination += 1;
            }
            test.push(rec);
        } else {
            c.0 += 1;
            train.push(rec);
        }
    }
    let objects: Vec<String> = Obj::universe().iter().map(Obj::name).collect();
    let ds = |records| Dataset {
        place: "tabletop".into(),
        objects: objects.clone(),
        records,
    };
    let families: Vec<Value> = Family::ALL
        .iter()
        .map(|f| {
            let (tr, te, dv) = counts.get(f).copied().unwrap_or_default();
            let mut v = json!({
                "family": f.name(),
                "phrasings": family_phrasings(*f).len(),
                "held_out_phrasings": held.get(f).cloned().unwrap_or_default(),
                "train": tr,
                "test": te,
            });
            if opts.dev > 0 {
                v["dev"] = json!(dv);
            }
            if !opts.train_weights.is_empty() {
                v["train_weight"] = json!(opts.train_weights.get(f).copied().unwrap_or(1.0));
            }
            v
        })
        .collect();
    let mut manifest = json!({
        "seed": seed,
        "n": n,
        "train": n_train,
        "test": n_test,
        "held_out_phrasing_share": HELD_OUT_PHRASING_SHARE,
        "held_out_combination_share": HELD_OUT_COMBINATION_SHARE,
        "test_unseen_phrasing": unseen_phrasing,
        "test_unseen_combination_only": unseen_combination,
        "families": families,
    });
    if opts.dev > 0 {
        manifest["dev"] = json!(opts.dev);
    }
    Ok(Generated {
        train: ds(train),
        test: ds(test),
        dev: ds(dev),
        manifest,
    })
}

/// Write `train.json`, `test.json`, `dev.json` (when there is a dev split)
/// and `split.json` into `dir`.
pub fn write(g: &Generated, dir: &Path) -> Result<()> {
    g.train.write_study_json(&dir.join("train.json"))?;
    g.test.write_study_json(&dir.join("test.json"))?;
    if !g.dev.records.is_empty() {
        g.dev.write_study_json(&dir.join("dev.json"))?;
    }
    let mut s = serde_json::to_string_pretty(&g.manifest).expect("manifest serializes");
    s.push('\n');
    crate::io::write_atomic(&dir.join("split.json"), s.as_bytes())
}
