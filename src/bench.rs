//! `corplex bench`: throughput of `analyze` against the peer, both measured
//! in the same run on the same corpora.
//!
//! Peers: textstat's whole-text Flesch–Kincaid grade, timed by
//! `benches/textstat_peer.py` on the same items corplex reads (corplex runs
//! readability, types and lengths); or spaCy `en_core_web_sm`, timed by the
//! peers' own `reference.py --bench-only` (corplex runs every metric,
//! tagging and parsing included); or textstat's fourteen formulas of the
//! `readability_all` group, timed by `benches/readability_all_peer.py` on
//! the text it joins from the same items (corplex runs that group alone,
//! and the table gives the largest difference of their values in the same
//! run); or lexicalrichness's eleven measures of the `lexdiv` group, timed
//! by `benches/lexdiv_peer.py --peer-only` the same way; or the `diversity`
//! package measure by measure ([`diversity`]). corplex is timed end to end (reading, tokenizing, metrics), best
//! of `--repeat`.
//!
//! With `--whole-process` (textstat only) both are timed as whole
//! processes, the way a script or a cluster task starting them once per
//! corpus sees them: this binary spawned as `corplex analyze SPEC --metrics
//! readability,types`, and `benches/textstat_peer.py --once SPEC`
//! (interpreter start, imports, reading, one grade), alternately, best of
//! `--repeat` wall times each. Both rates use corplex's word count.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use serde::Serialize;

use crate::analyze::{analyze_spec, Settings};
use crate::corpus::{CorpusSpec, ReadOptions};
use crate::error::{Error, Result};
use crate::metrics::Groups;

pub mod diversity;

/// What `corplex bench` times, against which peer.
#[derive(Debug, Clone)]
pub struct BenchConfig {
    /// Corpora to time (default: LIMA and Language-Table sim under --data).
    pub specs: Vec<String>,
    /// Data root for the default corpora (else $CORPLEX_DATA, else corpora/data).
    pub data: Option<PathBuf>,
    /// Python with textstat installed (the peers' venv); without it, only corplex is timed.
    pub python: Option<PathBuf>,
    /// The peers folder holding reference.py (its reader is reused so both tools see the same items).
    pub peers: PathBuf,
    /// Timed runs per tool; the best is kept.
    pub repeat: usize,
    /// The peer: `textstat` (whole-text FK; corplex runs readability, types,
    /// lengths), `spacy` (en_core_web_sm via the peers' script; corplex
    /// runs every metric: tagging, parsing, depth, entropy) or
    /// `readability_all` (textstat's fourteen formulas; corplex runs that group).
    pub peer: Peer,
    /// Write the results as JSON here.
    pub out: Option<PathBuf>,
    /// Time both tools as whole processes (start-up included), textstat only.
    pub whole_process: bool,
    /// The syntax pipeline corplex runs.
    pub pipeline: crate::syntax::PipelineChoice,
}

/// The tool corplex is timed against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Peer {
    /// textstat's whole-text Flesch–Kincaid grade.
    Textstat,
    /// spaCy's pipeline (`nlp.pipe`), best of 1 and 2 processes.
    Spacy,
    /// PyTorch + transformers GPT-2: training tokens/s (tiny, small) and
    /// planning latency (small); `--python` must have torch + transformers.
    Torch,
    /// textstat's fourteen formulas of the `readability_all` group.
    ReadabilityAll,
    /// The `diversity` package 0.3.1, measure by measure ([`diversity`]).
    Diversity,
    /// lexicalrichness 0.5.1's eleven measures of the `lexdiv` group.
    Lexdiv,
}

crate::named::command_names!(Peer, "peer", {
    Textstat => "textstat", "textstat's whole-text Flesch–Kincaid grade",
    Spacy => "spacy", "spaCy's pipeline (`nlp.pipe`), best of 1 and 2 processes",
    Torch => "torch", "PyTorch + transformers GPT-2: training tokens/s (tiny, small) and planning latency (small); `--python` must have torch + transformers",
    ReadabilityAll => "readability_all", "textstat's fourteen formulas of the `readability_all` group (corplex runs that group alone)",
    Diversity => "diversity", "the `diversity` package 0.3.1 measure by measure on LIMA by default (corplex runs the `diversity` group; homogenization on the first 50 items, apart)",
    Lexdiv => "lexdiv", "lexicalrichness 0.5.1's eleven measures of the `lexdiv` group (corplex runs that group alone)",
});

/// One corpus's timings.
#[derive(Debug, Clone, Serialize)]
pub struct BenchRow {
    /// Corpus name.
    pub corpus: String,
    /// Words (textstat's count).
    pub words: u64,
    /// corplex seconds (best run).
    pub corplex_s: f64,
    /// corplex words per second.
    pub corplex_words_per_s: f64,
    /// corplex's grade.
    pub corplex_kincaid: f64,
    /// Peer seconds (best run).
    #[serde(rename = "peer_s")]
    pub textstat_s: Option<f64>,
    /// Peer words per second.
    #[serde(rename = "peer_words_per_s")]
    pub textstat_words_per_s: Option<f64>,
    /// Peer's grade on the same text.
    pub textstat_kincaid: Option<f64>,
    /// corplex words/s ÷ peer words/s.
    pub ratio: Option<f64>,
    /// Cores' worth of work the machine gave corplex's threads: the mean of
    /// [`effective_cores`] just before corplex's timed runs, just after
    /// them and, when a peer ran, after the peer's runs. Below the same
    /// machine's idle reading, other work shared the cores, and corplex
    /// (all threads) slows more than a one-process peer does.
    pub effective_cores: f64,
}

/// How many cores' worth of work `threads` threads get now: `threads` ×
/// the time of a fixed multiply-add loop on one thread ÷ the time of the
/// same loop run by each of the `threads` at once (best of three each;
/// the loop is sized to about 50 ms on one thread, so a call takes about
/// 0.5 s in any build). A `threads` of 0 counts as 1, and the result is at
/// most `threads`. Compare it with the same machine's idle reading: about
/// the physical cores on an idle machine (threads on SMT siblings share
/// the FP units), less when other work shares the cores (1.3 for two
/// threads on two cores with one spinning process beside them).
pub fn effective_cores(threads: usize) -> f64 {
    fn spin(n: u64) -> f32 {
        // independent multiply-adds on 64 lanes (each seeded apart): bound
        // by the FP units' throughput, which threads on one physical core
        // share, where a chain of integer steps would run at full speed on
        // both
        let mut acc: [f32; 64] = std::array::from_fn(|i| 1.0 + i as f32 * 1e-3);
        for _ in 0..n {
            for a in acc.iter_mut() {
                *a = *a * 0.999_999 + 1e-6;
            }
        }
        acc.iter().sum()
    }
    let time = |n: u64, threads: usize| {
        (0..3)
            .map(|_| {
                let t = Instant::now();
                if threads == 1 {
                    std::hint::black_box(spin(std::hint::black_box(n)));
                } else {
                    std::thread::scope(|s| {
                        for _ in 0..threads {
                            s.spawn(|| std::hint::black_box(spin(std::hint::black_box(n))));
                        }
                    });
                }
                t.elapsed().as_secs_f64()
            })
            .fold(f64::INFINITY, f64::min)
    };
    let threads = threads.max(1);
    // size the loop to the build and the machine: ~50 ms on one thread
    let mut n = 1u64 << 12;
    let one = loop {
        let t = time(n, 1);
        if t >= 0.05 || n >= 1 << 40 {
            break t;
        }
        n = if t > 0.0 {
            ((n as f64) * (0.06 / t).min(64.0)) as u64 + 1
        } else {
            n * 64
        };
    };
    let all = time(n, threads);
    if all > 0.0 {
        (threads as f64 * one / all).min(threads as f64)
    } else {
        threads as f64
    }
}

/// A ratio for the table: three decimals below 10 (the accurate
/// pipeline's 0.365× is not rounded to 0.4×), one from 10 on (a value
/// that rounds to 10.000 is 10.0×).
pub(crate) fn ratio_text(v: f64) -> String {
    if (v * 1000.0).round() < 10_000.0 {
        format!("{v:.3}x")
    } else {
        format!("{v:.1}x")
    }
}

/// The data root: flag, else `CORPLEX_DATA`, else `corpora/data`.
pub fn data_root(flag: Option<&Path>) -> PathBuf {
    flag.map(Path::to_path_buf)
        .or_else(|| std::env::var_os("CORPLEX_DATA").map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from("corpora/data"))
}

fn default_specs(root: &Path) -> Vec<String> {
    let r = root.display();
    vec![
        format!("lima_all={r}/lima/lima.json#*"),
        format!(
            "lt_sim={r}/language_table/sim_instructions_block4.tsv,{r}/language_table/sim_instructions_block8.tsv,{r}/language_table/sim_instructions_nchoosek.tsv"
        ),
    ]
}

fn peer(py: &Path, peers: &Path, spec: &str, repeat: usize) -> Result<serde_json::Value> {
    peer_script(py, "benches/textstat_peer.py", &[], peers, repeat, spec)
}

/// Run the peer script `script` (relative to the crate) with `py` on
/// `spec`: `SCRIPT [EXTRA...] --peers DIR --repeat N SPEC`, whose stdout is
/// one JSON object. A failed run is an error with the script's last line.
pub(crate) fn peer_script(
    py: &Path,
    script: &str,
    extra: &[&str],
    peers: &Path,
    repeat: usize,
    spec: &str,
) -> Result<serde_json::Value> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(script);
    let out = Command::new(py)
        .arg(&path)
        .args(extra)
        .arg("--peers")
        .arg(peers)
        .arg("--repeat")
        .arg(repeat.max(1).to_string())
        .arg(spec)
        .output()
        .map_err(|e| Error::io(py, e))?;
    if !out.status.success() {
        return Err(Error::Other(format!(
            "the peer script {script} failed: {}",
            String::from_utf8_lossy(&out.stderr)
                .lines()
                .last()
                .unwrap_or("")
        )));
    }
    serde_json::from_slice(&out.stdout)
        .map_err(|e| Error::Other(format!("{script}: output is not JSON: {e}")))
}

/// spaCy's throughput on the corpus (the peers' `--bench-only` timing on a
/// 100k-word sample, best of 1 and 2 processes): (seconds, words/s).
fn spacy_peer(py: &Path, peers: &Path, name: &str, spec: &str) -> Result<(f64, f64)> {
    let dir = tempfile::tempdir().map_err(|e| Error::Other(e.to_string()))?;
    let out = Command::new(py)
        .arg(peers.join("reference.py"))
        .arg(spec)
        .args(["--bench-only", "--bench", "1,2", "--out"])
        .arg(dir.path())
        .output()
        .map_err(|e| Error::io(py, e))?;
    if !out.status.success() {
        return Err(Error::Other(format!(
            "the spaCy peer failed: {}",
            String::from_utf8_lossy(&out.stderr)
                .lines()
                .last()
                .unwrap_or("")
        )));
    }
    let j: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join(format!("{name}.json")))
            .map_err(|e| Error::Other(e.to_string()))?,
    )
    .map_err(|e| Error::Other(e.to_string()))?;
    let b = &j["timing"]["bench_spacy"];
    let best = ["n_process_1", "n_process_2"]
        .iter()
        .filter_map(|k| Some((b[k]["seconds"].as_f64()?, b[k]["words_per_s"].as_f64()?)))
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .ok_or_else(|| Error::Other("no spaCy timing in the peer's output".into()))?;
    Ok(best)
}

/// Wall seconds of one run of `cmd` to its exit (standard output discarded).
fn time_process(cmd: &mut Command, what: &str) -> Result<f64> {
    let t = Instant::now();
    let out = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .output()
        .map_err(|e| Error::Other(format!("{what}: {e}")))?;
    let secs = t.elapsed().as_secs_f64();
    if !out.status.success() {
        return Err(Error::Other(format!(
            "{what} failed: {}",
            String::from_utf8_lossy(&out.stderr)
                .lines()
                .last()
                .unwrap_or("")
        )));
    }
    Ok(secs)
}

/// `--whole-process`: corplex and the peer spawned alternately, best wall
/// time of each over `args.repeat` runs.
fn whole_process_row(args: &BenchConfig, s: &str, spec: &CorpusSpec) -> Result<BenchRow> {
    let settings = Settings {
        groups: "readability,types".parse()?,
        ..Default::default()
    };
    // corplex's counts, in-process and untimed (the spawned runs print them)
    let summary = analyze_spec(spec, &ReadOptions::default(), &settings, true)?.summary;
    let words = summary.words.unwrap_or(0);
    let exe = std::env::current_exe().map_err(|e| Error::Other(format!("this binary: {e}")))?;
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/textstat_peer.py");
    let (mut ours, mut theirs) = (f64::INFINITY, f64::INFINITY);
    let mut grade = None;
    let threads = rayon::current_num_threads();
    let before = effective_cores(threads);
    for _ in 0..args.repeat.max(1) {
        let t = time_process(
            Command::new(&exe)
                .args(["analyze", "--metrics", "readability,types"])
                .arg(s),
            "corplex analyze",
        )?;
        ours = ours.min(t);
        if let Some(py) = &args.python {
            let t = time_process(
                Command::new(py)
                    .arg(&script)
                    .arg("--peers")
                    .arg(&args.peers)
                    .arg("--once")
                    .arg(s),
                "the peer script",
            )?;
            theirs = theirs.min(t);
        }
    }
    let cores = (before + effective_cores(threads)) / 2.0;
    if let Some(py) = &args.python {
        // the peer's grade, from one more (untimed) run
        let out = Command::new(py)
            .arg(&script)
            .arg("--peers")
            .arg(&args.peers)
            .arg("--once")
            .arg(s)
            .output()
            .map_err(|e| Error::io(py, e))?;
        let v: serde_json::Value = serde_json::from_slice(&out.stdout)
            .map_err(|e| Error::Other(format!("peer output is not JSON: {e}")))?;
        grade = v["grade"].as_f64();
    }
    let peer = args.python.as_ref().map(|_| theirs);
    Ok(BenchRow {
        corpus: spec.name.clone(),
        words,
        corplex_s: ours,
        corplex_words_per_s: words as f64 / ours,
        corplex_kincaid: summary.kincaid.unwrap_or(0.0),
        textstat_s: peer,
        textstat_words_per_s: peer.map(|p| words as f64 / p),
        textstat_kincaid: grade,
        ratio: peer.map(|p| p / ours),
        effective_cores: cores,
    })
}

/// Run the benchmark and print a table.
pub fn run(args: &BenchConfig) -> Result<()> {
    if args.peer == Peer::Torch {
        #[cfg(not(feature = "planning"))]
        return Err(Error::Usage(
            "--peer torch: this build has no `planning` feature".into(),
        ));
        #[cfg(feature = "planning")]
        return crate::lm::bench::run(args.python.as_deref(), args.out.as_deref(), args.repeat)
            .map(|_| ());
    }
    let specs = if args.specs.is_empty() {
        default_specs(&data_root(args.data.as_deref()))
    } else {
        args.specs.clone()
    };
    if args.whole_process && args.peer != Peer::Textstat {
        return Err(Error::Usage(
            "--whole-process times textstat only (--peer textstat)".into(),
        ));
    }
    if args.peer == Peer::ReadabilityAll {
        return group_bench(args, &specs, &READABILITY_ALL);
    }
    if args.peer == Peer::Lexdiv {
        return group_bench(args, &specs, &LEXDIV);
    }
    if args.peer == Peer::Diversity {
        // LIMA alone by default: the package's self-repetition is quadratic
        // in the items (9 minutes on Language-Table sim)
        let specs = if args.specs.is_empty() {
            specs[..1].to_vec()
        } else {
            specs
        };
        return diversity::run(args, &specs);
    }
    let opts = ReadOptions::default();
    let groups: Groups = match args.peer {
        Peer::Textstat => "readability,types,lengths".parse()?,
        Peer::Spacy | Peer::Torch | Peer::ReadabilityAll | Peer::Diversity | Peer::Lexdiv => {
            Groups::default()
        }
    };
    let settings = Settings {
        groups,
        pipeline: args.pipeline.clone(),
        ..Default::default()
    };
    let mut rows = Vec::new();
    for s in &specs {
        let spec: CorpusSpec = s.parse()?;
        if args.whole_process {
            rows.push(whole_process_row(args, s, &spec)?);
            continue;
        }
        let mut best = f64::INFINITY;
        let mut summary = None;
        let threads = rayon::current_num_threads();
        let before = effective_cores(threads);
        for _ in 0..args.repeat.max(1) {
            let t = Instant::now();
            let r = analyze_spec(&spec, &opts, &settings, true)?;
            best = best.min(t.elapsed().as_secs_f64());
            summary = Some(r.summary);
        }
        let mid = effective_cores(threads);
        let summary = summary.expect("at least one run");
        let words = summary.words.unwrap_or(0);
        let mut row = BenchRow {
            corpus: spec.name.clone(),
            words,
            corplex_s: best,
            corplex_words_per_s: words as f64 / best,
            corplex_kincaid: summary.kincaid.unwrap_or(0.0),
            textstat_s: None,
            textstat_words_per_s: None,
            textstat_kincaid: None,
            ratio: None,
            effective_cores: (before + mid) / 2.0,
        };
        if let (Some(py), Peer::Spacy) = (&args.python, args.peer) {
            // the best of as many runs as corplex had (spaCy's own speed
            // moves between runs more than corplex's does)
            let mut secs = spacy_peer(py, &args.peers, &spec.name, s)?;
            for _ in 1..args.repeat.max(1) {
                let again = spacy_peer(py, &args.peers, &spec.name, s)?;
                if again.1 > secs.1 {
                    secs = again;
                }
            }
            row.textstat_s = Some(secs.0);
            row.textstat_words_per_s = Some(secs.1);
            row.ratio = Some(row.corplex_words_per_s / secs.1);
        } else if let Some(py) = &args.python {
            let p = peer(py, &args.peers, s, args.repeat.max(1))?;
            let secs = p["seconds"]
                .as_f64()
                .filter(|s| *s > 0.0)
                .ok_or_else(|| Error::Other("peer output has no `seconds`".into()))?;
            let pw = p["words"].as_f64().unwrap_or(f64::NAN);
            row.textstat_s = Some(secs);
            row.textstat_words_per_s = Some(pw / secs);
            row.textstat_kincaid = p["grade"].as_f64();
            row.ratio = Some(row.corplex_words_per_s / (pw / secs));
        }
        if args.python.is_some() {
            row.effective_cores = (before + mid + effective_cores(threads)) / 3.0;
        }
        rows.push(row);
    }
    println!("threads: {}", rayon::current_num_threads());
    if args.whole_process {
        println!(
            "whole process: wall time from spawn to exit, best of {}",
            args.repeat.max(1)
        );
    }
    let peer_name = match args.peer {
        Peer::Textstat => "textstat_w/s",
        Peer::Spacy | Peer::Torch | Peer::ReadabilityAll | Peer::Diversity | Peer::Lexdiv => {
            "spacy_w/s"
        }
    };
    println!(
        "{:<12} {:>10} {:>12} {:>14} {:>14} {:>8} {:>6} {:>9} {:>9}",
        "corpus",
        "words",
        "corplex_s",
        "corplex_w/s",
        peer_name,
        "ratio",
        "cores",
        "fk_ours",
        "fk_peer"
    );
    for r in &rows {
        println!(
            "{:<12} {:>10} {:>12.4} {:>14.0} {:>14} {:>8} {:>6.2} {:>9.4} {:>9}",
            r.corpus,
            r.words,
            r.corplex_s,
            r.corplex_words_per_s,
            r.textstat_words_per_s
                .map(|v| format!("{v:.0}"))
                .unwrap_or("-".into()),
            r.ratio.map(ratio_text).unwrap_or("-".into()),
            r.effective_cores,
            r.corplex_kincaid,
            r.textstat_kincaid
                .map(|v| format!("{v:.4}"))
                .unwrap_or("-".into()),
        );
    }
    if let Some(out) = &args.out {
        let s = serde_json::to_string_pretty(&rows).expect("serializable") + "\n";
        crate::io::write_atomic(out, s.as_bytes())?;
    }
    Ok(())
}

/// One corpus's timings of `--peer readability_all` or `--peer lexdiv`.
#[derive(Debug, Clone, Serialize)]
pub struct GroupBenchRow {
    /// Corpus name.
    pub corpus: String,
    /// Words (the peer's count, when the peer ran).
    pub words: Option<u64>,
    /// corplex seconds (best run): reading, tokenizing and the group.
    pub corplex_s: f64,
    /// Peer seconds (best run): its functions on the text it builds.
    pub peer_s: Option<f64>,
    /// Peer seconds ÷ corplex seconds.
    pub ratio: Option<f64>,
    /// Largest |corplex − peer| over the group's columns, same run.
    pub max_abs_diff: Option<f64>,
}

/// A group timed against a peer script: the group, the script (in
/// `benches/`), the columns compared and the peer's name.
struct GroupPeer {
    group: &'static str,
    script: &'static str,
    extra: &'static [&'static str],
    columns: &'static [&'static str],
    peer: &'static str,
}

const READABILITY_ALL: GroupPeer = GroupPeer {
    group: "readability_all",
    script: "benches/readability_all_peer.py",
    extra: &[],
    columns: crate::metrics::readability_all::COLUMNS,
    peer: "textstat",
};

const LEXDIV: GroupPeer = GroupPeer {
    group: "lexdiv",
    script: "benches/lexdiv_peer.py",
    extra: &["--peer-only"],
    columns: crate::metrics::lexdiv::PEER_COLUMNS,
    peer: "lexicalrichness",
};

/// `--peer readability_all` / `--peer lexdiv`: corplex's group end to end
/// (reading, tokenizing, the group alone) against its peer script
/// (`benches/readability_all_peer.py`: textstat's formulas on the text it
/// joins from the same items; `benches/lexdiv_peer.py --peer-only`:
/// lexicalrichness on the items joined by newlines), best of `--repeat`
/// each; reading the corpus is not timed on either side.
fn group_bench(args: &BenchConfig, specs: &[String], g: &GroupPeer) -> Result<()> {
    let settings = Settings {
        groups: g.group.parse()?,
        ..Default::default()
    };
    let mut rows = Vec::new();
    for s in specs {
        let spec: CorpusSpec = s.parse()?;
        let mut best = f64::INFINITY;
        let mut summary = None;
        for _ in 0..args.repeat.max(1) {
            let t = Instant::now();
            let r = analyze_spec(&spec, &ReadOptions::default(), &settings, true)?;
            best = best.min(t.elapsed().as_secs_f64());
            summary = Some(r.summary);
        }
        let summary = summary.expect("at least one run");
        let mut row = GroupBenchRow {
            corpus: spec.name.clone(),
            words: None,
            corplex_s: best,
            peer_s: None,
            ratio: None,
            max_abs_diff: None,
        };
        if let Some(py) = &args.python {
            let p = peer_script(py, g.script, g.extra, &args.peers, args.repeat, s)?;
            let secs = p["seconds"]
                .as_f64()
                .filter(|s| *s > 0.0)
                .ok_or_else(|| Error::Other("peer output has no `seconds`".into()))?;
            row.words = p["words"].as_u64();
            row.peer_s = Some(secs);
            row.ratio = Some(secs / best);
            row.max_abs_diff = g
                .columns
                .iter()
                .map(|c| {
                    let ours = summary.extended.get(c).and_then(|v| v.as_f64());
                    Some((ours? - p["values"][c].as_f64()?).abs())
                })
                .try_fold(0.0f64, |m, d| d.map(|d| m.max(d)));
        }
        rows.push(row);
    }
    println!("threads: {}", rayon::current_num_threads());
    println!(
        "{:<12} {:>10} {:>11} {:>11} {:>9} {:>12}",
        "corpus",
        "words",
        "corplex_s",
        format!("{}_s", g.peer),
        "ratio",
        "max_diff"
    );
    for r in &rows {
        let opt = |v: Option<f64>, f: &dyn Fn(f64) -> String| v.map(f).unwrap_or("-".into());
        println!(
            "{:<12} {:>10} {:>11.4} {:>11} {:>9} {:>12}",
            r.corpus,
            r.words.map(|w| w.to_string()).unwrap_or("-".into()),
            r.corplex_s,
            opt(r.peer_s, &|v| format!("{v:.4}")),
            opt(r.ratio, &ratio_text),
            opt(r.max_abs_diff, &|v| format!("{v:.2e}")),
        );
    }
    if let Some(out) = &args.out {
        let s = serde_json::to_string_pretty(&rows).expect("serializable") + "\n";
        crate::io::write_atomic(out, s.as_bytes())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_ratios_keep_three_decimals() {
        assert_eq!(ratio_text(0.3646), "0.365x");
        assert_eq!(ratio_text(9.9994), "9.999x");
        assert_eq!(ratio_text(9.9996), "10.0x");
        assert_eq!(ratio_text(40.84), "40.8x");
    }

    #[test]
    fn effective_cores_is_at_most_the_threads() {
        let one = effective_cores(1);
        assert!(one > 0.0 && one <= 1.0, "{one}");
        let two = effective_cores(2);
        assert!(two > 0.0 && two <= 2.0, "{two}");
    }
}
