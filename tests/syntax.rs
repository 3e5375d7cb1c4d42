//! The tagger and parser end to end: evaluation on EWT, CoNLL-U output,
//! and the depth / entropy columns against spaCy's values in ../shared.

mod common;
use common::{analyze_json, corplex, shared};

#[test]
fn eval_on_ewt_test_reports_every_key() {
    let sh = shared();
    let f = sh.join("nlp/ud_english_ewt/en_ewt-ud-test.conllu");
    let out = corplex(&["syntax", "eval", "--json", "--conllu", f.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for k in ["upos", "xpos", "uas", "las", "tokens", "tokens_per_sec"] {
        assert!(v[k].is_number(), "missing {k}");
    }
    assert_eq!(v["tokens"], 25094);
    // issue 18's fast targets, which the committed models meet (95.35 /
    // 85.06 / 82.14; XPOS 94.68): scoring is exact integer arithmetic, so
    // these hold on every machine
    assert!(v["upos"].as_f64().unwrap() >= 95.0, "{v}");
    assert!(v["xpos"].as_f64().unwrap() >= 94.5, "{v}");
    assert!(v["uas"].as_f64().unwrap() >= 85.0, "{v}");
    assert!(v["las"].as_f64().unwrap() >= 82.0, "{v}");
    // the parsed trees' depth stays near the gold trees' depth (ud style)
    let (g, p) = (
        v["depth_gold_ud"].as_f64().unwrap(),
        v["depth_parsed_ud"].as_f64().unwrap(),
    );
    assert!((g - p).abs() <= 0.2, "gold {g} parsed {p}");
}

#[test]
fn parse_writes_valid_conllu() {
    let d = tempfile::tempdir().unwrap();
    let txt = d.path().join("in.txt");
    std::fs::write(&txt, "Pick up the red block and put it in the blue bowl.\nThe robot can't see the cup. It moves left.\n").unwrap();
    let out_f = d.path().join("out.conllu");
    let out = corplex(&[
        "syntax",
        "parse",
        txt.to_str().unwrap(),
        "--out",
        out_f.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let sents = corplex::syntax::conllu::read_file(&out_f).unwrap();
    assert_eq!(sents.len(), 3);
    for s in &sents {
        let roots = s.words.iter().filter(|w| w.head == 0).count();
        assert_eq!(roots, 1, "one root per sentence");
        assert!(s
            .words
            .iter()
            .all(|w| !w.xpos.is_empty() && !w.upos.is_empty() && !w.deprel.is_empty()));
    }
    assert_eq!(sents[1].words[2].form, "ca");
    assert_eq!(sents[1].words[3].form, "n't");
    // the trees are acyclic
    for s in &sents {
        let heads = s.head_indices();
        assert!(corplex::syntax::tree::token_depths(&heads)
            .iter()
            .all(|&d| d >= 1 && d as usize <= heads.len()));
    }
}

fn check(name: &str, spec: &str, depth_tol: f64, entropy_tol: f64) {
    let sh = shared();
    let spec = spec.replace("$S", &sh.join("corpora").display().to_string());
    let ours = &analyze_json(&["--metrics", "syntax,entropy", &format!("{name}={spec}")])[0];
    let peer: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(sh.join(format!("peers/results/{name}.json"))).unwrap(),
    )
    .unwrap();
    let sp = &peer["spacy"];
    let (d, pd) = (
        ours["depth_mean"].as_f64().unwrap(),
        sp["depth"]["per_sentence_nodes"]["mean"].as_f64().unwrap(),
    );
    assert!(
        (d - pd).abs() <= depth_tol,
        "{name}: depth {d} vs spaCy {pd}"
    );
    for (col, fam) in [
        ("entropy_nn", "NN"),
        ("entropy_vb", "VB"),
        ("entropy_ad", "AD"),
    ] {
        let (e, pe) = (
            ours[col].as_f64().unwrap(),
            sp["entropy"][fam]["lower_family_log2"].as_f64().unwrap(),
        );
        assert!(
            (e - pe).abs() <= entropy_tol,
            "{name}: {col} {e} vs spaCy {pe}"
        );
    }
}

#[test]
fn lima_depth_and_entropy_match_spacy() {
    // the tolerances: depth ±0.10, entropy ±0.10 bits
    check("lima_all", "$S/lima/lima.json#*", 0.10, 0.10);
    check(
        "lima_test_prompts",
        "$S/lima/lima_test.jsonl#conversations.0",
        0.10,
        0.10,
    );
}

#[test]
#[cfg(feature = "tables")] // TSV/CSV
fn language_table_depth_matches_spacy() {
    let lt = "$S/language_table/sim_instructions_block4.tsv,$S/language_table/sim_instructions_block8.tsv,$S/language_table/sim_instructions_nchoosek.tsv";
    // The fast models are uptrained on the accurate pipeline's parses of
    // robot commands, and follow it here: depth −0.24 and NN entropy −0.34
    // bits from spaCy (the accurate model, on a seeded sample of 1,500
    // items: depth 4.48 where the fast models before gave 4.65, spaCy's
    // value on the whole corpus). A regression bound on the measured gap,
    // not the target (README, syntax parity).
    check("lt_sim", lt, 0.30, 0.40);
}

#[test]
fn rt1_is_within_the_known_gap() {
    // RT-1 commands with the uptrained models: depth −0.10 and every
    // entropy within 0.11 bits of spaCy's (before uptraining: depth +0.22,
    // VB +0.85 bits, the tagger tagging `into`/`near` as verbs). A
    // regression bound on the measured gap (README, syntax parity).
    check(
        "rt1",
        "$S/rt1/fractal20220817_instructions_multinet.txt",
        0.15,
        0.15,
    );
}

#[test]
fn long_items_parse_in_linear_time_and_conllu_bom_is_read() {
    // Tag and parse one item of n tokens and one of 8n, in process: linear
    // work takes about 8 times as long, quadratic child bookkeeping 64
    // times. The best of a few runs of each, interleaved, keeps the load of
    // the machine out of the ratio; the bound (24) leaves a factor 3 of
    // noise and is still far below quadratic.
    let pipe =
        corplex::syntax::Pipeline::cached(&corplex::syntax::PipelineChoice::Perceptron).unwrap();
    let time = |n: usize| {
        let mut doc = corplex::doc::Doc::new("x1 ".repeat(n));
        assert_eq!(doc.sents.len(), 1, "one sentence of {n} tokens");
        assert_eq!(doc.tokens.len(), n);
        let t = std::time::Instant::now();
        pipe.annotate(&mut doc).unwrap();
        let secs = t.elapsed().as_secs_f64();
        let syn = doc.syntax.as_ref().unwrap();
        assert_eq!(syn.heads.len(), n);
        secs
    };
    let (small, large) = (25_000, 200_000);
    time(small); // warm up
    let (mut ts, mut tl) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..3 {
        ts = ts.min(time(small));
        tl = tl.min(time(large));
    }
    let ratio = tl / ts;
    eprintln!(
        "{small} tokens: {ts:.4}s, {large}: {tl:.4}s, ratio {ratio:.1} (linear 8, quadratic 64)"
    );
    assert!(
        ratio < 24.0,
        "8x longer item took {ratio:.1}x as long: not linear"
    );
    // and through the binary: a 200k-token item is one item
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("long.txt");
    std::fs::write(&p, "x1 ".repeat(large)).unwrap();
    let c = analyze_json(&["--metrics", "syntax", p.to_str().unwrap()]);
    assert_eq!(c[0]["items"], 1);
    // a UTF-8 BOM before the first comment
    let f = d.path().join("bom.conllu");
    std::fs::write(&f, "\u{feff}# text = Hi.\n1\tHi\thi\tINTJ\tUH\t_\t0\troot\t_\t_\n2\t.\t.\tPUNCT\t.\t_\t1\tpunct\t_\t_\n\n").unwrap();
    let out = corplex(&["syntax", "eval", "--json", "--conllu", f.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn clusters_are_induced_deterministically_and_feed_a_tagger() {
    let sh = shared();
    let dev = sh.join("nlp/ud_english_ewt/en_ewt-ud-dev.conllu");
    let d = tempfile::tempdir().unwrap();
    let (a, b) = (d.path().join("a.tsv"), d.path().join("b.tsv"));
    for out in [&a, &b] {
        let r = corplex(&[
            "syntax",
            "clusters",
            "--conllu",
            dev.to_str().unwrap(),
            "--coarse",
            "8",
            "--fine",
            "32",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    }
    let text = std::fs::read_to_string(&a).unwrap();
    assert_eq!(text, std::fs::read_to_string(&b).unwrap(), "deterministic");
    let c = corplex::syntax::clusters::Clusters::read_tsv(&a).unwrap();
    assert_eq!((c.coarse, c.fine), (8, 32));
    // Every word seen 3 times or more in the dev set has classes.
    assert!(c.map.len() > 1000, "{}", c.map.len());
    assert!(c.get("the").is_some() && c.get("0").is_some());
    // A tagger trained with them keeps them (one epoch on the dev set).
    let model = d.path().join("tagger.bin");
    let train = |clusters: &std::path::Path| {
        let (dev, cl, m) = (
            dev.to_str().unwrap(),
            clusters.to_str().unwrap(),
            model.to_str().unwrap(),
        );
        corplex(&[
            "syntax",
            "train",
            "tagger",
            "--train",
            dev,
            "--dev",
            dev,
            "--epochs",
            "1",
            "--clusters",
            cl,
            "--out",
            m,
        ])
    };
    let r = train(&a);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let t: corplex::syntax::Tagger = corplex::syntax::load(&model).unwrap();
    assert_eq!(t.clusters(), &c);
    // A malformed line is named.
    std::fs::write(&b, "# coarse=8 fine=32\nthe\t1\t99\n").unwrap();
    let r = train(&b);
    assert!(!r.status.success());
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(e.contains("b.tsv:2") && e.contains("`fine`"), "{e}");
}

#[test]
fn ambiguity_classes_come_from_the_tags_of_conllu_files() {
    let sh = shared();
    let dev = sh.join("nlp/ud_english_ewt/en_ewt-ud-dev.conllu");
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("sets.tsv");
    let run = |share: &str| {
        corplex(&[
            "syntax",
            "clusters",
            "--from-tags",
            share,
            "--conllu",
            dev.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let r = run("0.1");
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let c = corplex::syntax::clusters::Clusters::read_tsv(&out).unwrap();
    // every word seen 3 times or more; "the" is always DET, "that" is not
    assert!(c.map.len() > 1000, "{}", c.map.len());
    let (the, that) = (c.get("the").unwrap(), c.get("that").unwrap());
    assert_ne!(the.0, that.0);
    assert!(
        c.coarse >= 10 && c.fine >= c.coarse,
        "{} {}",
        c.coarse,
        c.fine
    );
    // a share outside (0, 1] and corpus specs are refused (exit 2)
    for bad in [run("0"), run("1.5")] {
        assert_eq!(bad.status.code(), Some(2));
        assert!(String::from_utf8_lossy(&bad.stderr).contains("--from-tags"));
    }
}

#[test]
fn entropy_alone_tags_as_the_full_analysis_does() {
    // `--metrics entropy` tags without parsing; the tags, and so the
    // entropies, must be those of a run that also parses
    let sh = shared();
    let spec = format!(
        "rt1={}",
        sh.join("corpora/rt1/fractal20220817_instructions_multinet.txt")
            .display()
    );
    let alone = &analyze_json(&["--metrics", "entropy", &spec])[0];
    let full = &analyze_json(&["--metrics", "syntax,entropy", &spec])[0];
    assert!(alone["depth_mean"].is_null(), "no depth without syntax");
    assert!(full["depth_mean"].as_f64().unwrap() > 1.0);
    for col in ["entropy_nn", "entropy_vb", "entropy_ad"] {
        assert!(alone[col].as_f64().unwrap() > 0.0, "{col}");
        assert_eq!(alone[col], full[col], "{col}");
    }
}

#[test]
fn a_closed_stdout_pipe_ends_the_run_quietly() {
    // `corplex syntax eval … | head -0`: the reader is gone before corplex
    // prints; it must stop without a panic message (as other Unix tools
    // do, by SIGPIPE), not panic in `println!`
    use std::process::{Command, Stdio};
    let sh = shared();
    let dev = sh.join("nlp/ud_english_ewt/en_ewt-ud-dev.conllu");
    let mut child = Command::new(env!("CARGO_BIN_EXE_corplex"))
        .args(["syntax", "eval", "--conllu", dev.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run corplex");
    drop(child.stdout.take());
    let out = child.wait_with_output().expect("wait");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        assert_eq!(
            out.status.signal(),
            Some(13),
            "ended by SIGPIPE: {:?}",
            out.status
        );
    }
}

#[test]
fn eval_writes_its_predictions_as_conllu() {
    let sh = shared();
    let gold_path = sh.join("nlp/ud_english_ewt/en_ewt-ud-dev.conllu");
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("pred.conllu");
    let out = corplex(&[
        "syntax",
        "eval",
        "--json",
        "--conllu",
        gold_path.to_str().unwrap(),
        "--out",
        out_path.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let scores: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let gold = corplex::syntax::conllu::read_file(&gold_path).unwrap();
    let pred = corplex::syntax::conllu::read_file(&out_path).unwrap();
    assert_eq!(gold.len(), pred.len());
    // the written heads and tags give the printed scores
    let (mut n, mut ua, mut up) = (0usize, 0usize, 0usize);
    for (g, p) in gold.iter().zip(&pred) {
        assert_eq!(g.words.len(), p.words.len());
        for (a, b) in g.words.iter().zip(&p.words) {
            assert_eq!(a.form, b.form);
            n += 1;
            ua += (a.head == b.head) as usize;
            up += (a.upos == b.upos) as usize;
        }
    }
    let pct = |k: usize| 100.0 * k as f64 / n as f64;
    assert!((pct(ua) - scores["uas"].as_f64().unwrap()).abs() < 1e-9);
    assert!((pct(up) - scores["upos"].as_f64().unwrap()).abs() < 1e-9);
}

/// The XPOS derivation for treebanks without XPOS, learned on EWT train
/// and checked on EWT dev with its XPOS hidden: most words get a tag, and
/// nearly all of those are EWT's own.
#[test]
fn xpos_derivation_agrees_with_ewt_dev() {
    use corplex::syntax::{conllu, xpos::XposMap};
    let sh = shared();
    let train = conllu::read_file(&sh.join("nlp/ud_english_ewt/en_ewt-ud-train.conllu")).unwrap();
    let gold = conllu::read_file(&sh.join("nlp/ud_english_ewt/en_ewt-ud-dev.conllu")).unwrap();
    let map = XposMap::learn(&train);
    let mut dev = gold.clone();
    for w in dev.iter_mut().flat_map(|s| s.words.iter_mut()) {
        w.xpos = "_".into();
    }
    let derived = map.apply(&mut dev);
    let words: Vec<(&str, &str)> = gold
        .iter()
        .zip(&dev)
        .flat_map(|(g, d)| g.words.iter().zip(&d.words))
        .map(|(g, d)| (g.xpos.as_str(), d.xpos.as_str()))
        .collect();
    let agree = words.iter().filter(|(g, d)| g == d).count();
    let coverage = derived as f64 / words.len() as f64;
    let accuracy = agree as f64 / derived as f64;
    eprintln!(
        "derived {derived} of {} words ({coverage:.4}), {accuracy:.4} agree",
        words.len()
    );
    assert!(coverage >= 0.93, "coverage {coverage}");
    assert!(accuracy >= 0.99, "accuracy {accuracy}");
}

/// `syntax eval --command-form` scores the hand-transformed sentences:
/// forms lowercased, the final period and quote (heading nothing) gone,
/// the comma inside and a final `)` that heads a word kept.
#[test]
fn eval_command_form_scores_the_transformed_sentences() {
    let d = tempfile::tempdir().unwrap();
    let f = d.path().join("gold.conllu");
    std::fs::write(
        &f,
        "# text = Put the Cup down, please.\"\n\
1\tPut\tput\tVERB\tVB\tMood=Imp|VerbForm=Fin\t0\troot\t_\t_\n\
2\tthe\tthe\tDET\tDT\tDefinite=Def|PronType=Art\t3\tdet\t_\t_\n\
3\tCup\tcup\tNOUN\tNN\tNumber=Sing\t1\tobj\t_\t_\n\
4\tdown\tdown\tADP\tRP\t_\t1\tcompound:prt\t_\t_\n\
5\t,\t,\tPUNCT\t,\t_\t6\tpunct\t_\t_\n\
6\tplease\tplease\tINTJ\tUH\t_\t1\tdiscourse\t_\tSpaceAfter=No\n\
7\t.\t.\tPUNCT\t.\t_\t1\tpunct\t_\tSpaceAfter=No\n\
8\t\"\t\"\tPUNCT\t''\t_\t1\tpunct\t_\t_\n\n\
1\tGo\tgo\tVERB\tVB\t_\t0\troot\t_\t_\n\
2\tx\tx\tX\tFW\t_\t3\tdep\t_\t_\n\
3\t)\t)\tPUNCT\t-RRB-\t_\t1\tpunct\t_\t_\n\n",
    )
    .unwrap();
    let out_f = d.path().join("pred.conllu");
    let run = |extra: &[&str]| {
        let mut args = vec!["syntax", "eval", "--json", "--conllu", f.to_str().unwrap()];
        args.extend_from_slice(extra);
        let out = corplex(&args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()
    };
    assert_eq!(run(&[])["tokens"], 11);
    let v = run(&["--command-form", "--out", out_f.to_str().unwrap()]);
    assert_eq!(v["tokens"], 9);
    let pred = corplex::syntax::conllu::read_file(&out_f).unwrap();
    let forms: Vec<Vec<&str>> = pred
        .iter()
        .map(|s| s.words.iter().map(|w| w.form.as_str()).collect())
        .collect();
    assert_eq!(
        forms,
        [
            vec!["put", "the", "cup", "down", ",", "please"],
            vec!["go", "x", ")"]
        ]
    );
    assert_eq!(pred[0].text(), Some("put the cup down, please"));
}

/// `syntax train` takes several `--train` and `--dev` files (repeated or
/// comma lists), derives XPOS for a file without any, and adds the
/// command-form copies; the model has no `_` tag.
#[test]
fn train_reads_several_files_derives_xpos_and_adds_copies() {
    let sh = shared();
    let ewt = sh.join("nlp/ud_english_ewt/en_ewt-ud-dev.conllu");
    let atis = sh.join("nlp/ud_english_atis/en_atis-ud-dev.conllu");
    let d = tempfile::tempdir().unwrap();
    let model = d.path().join("tagger.bin");
    let (e, a, m) = (
        ewt.to_str().unwrap(),
        atis.to_str().unwrap(),
        model.to_str().unwrap(),
    );
    let ab = format!("{e},{a}");
    let r = corplex(&[
        "syntax",
        "train",
        "tagger",
        "--train",
        e,
        "--train",
        a,
        "--dev",
        &ab,
        "--epochs",
        "1",
        "--command-form-copies",
        "--out",
        m,
    ]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    // EWT dev 2,001 + Atis dev 572 sentences; every EWT dev sentence but
    // the lowercase unpunctuated ones gets a copy, Atis ones only where
    // they have capitals
    assert!(
        err.contains("en_atis-ud-dev.conllu has no XPOS: derived for"),
        "{err}"
    );
    let copies: usize = err
        .split("corplex: ")
        .find_map(|l| l.strip_suffix(" command-form copies\n"))
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{err}"));
    assert!((1500..=2001).contains(&copies), "{copies}");
    assert!(
        err.contains(&format!("{} training and 2573 dev", 2573 + copies)),
        "{err}"
    );
    let t: corplex::syntax::Tagger = corplex::syntax::load(&model).unwrap();
    assert!(t.classes.iter().all(|(x, _)| x != "_" && !x.is_empty()));
    // no --train at all is a usage error
    let r = corplex(&["syntax", "train", "tagger", "--dev", e, "--out", m]);
    assert_eq!(r.status.code(), Some(2));
}
