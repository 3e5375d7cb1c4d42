//! The `accurate` syntax pipeline: `--syntax fast|accurate`, the model
//! folder's checks (one-line errors, exit 2), and a tiny model trained here
//! end to end (a random-init 2-layer encoder of width 32 with MiniLM's
//! tokenizer, a few EWT and Atis sentences) to load, run and reproduce.
#![cfg(feature = "transformer")]

mod common;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use candle_core::{Device, Tensor};
use common::{analyze_json, corplex, shared};
use corplex::syntax::accurate::model::{
    self, AccurateConfig, Decoder, EncoderShape, Pooling, TrainSettings, WordShape,
};
use corplex::syntax::accurate::train::{train, AccurateTrainConfig};
use corplex::syntax::conllu;

fn nlp() -> PathBuf {
    shared().join("nlp")
}

/// A random-init encoder folder: MiniLM's tokenizer, width 32, 2 layers.
fn tiny_encoder(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    let shape = EncoderShape {
        vocab_size: 30522,
        hidden_size: 32,
        num_hidden_layers: 2,
        num_attention_heads: 2,
        intermediate_size: 64,
        max_position_embeddings: 128,
        type_vocab_size: 2,
        layer_norm_eps: 1e-12,
        hidden_act: "gelu".into(),
    };
    let cfg = AccurateConfig {
        format: model::FORMAT.into(),
        encoder: shape.clone(),
        arc_dim: 1,
        label_dim: 1,
        dropout: 0.0,
        pooling: Pooling::First,
        upos: vec!["X".into()],
        xpos: vec!["X".into()],
        labels: vec!["root".into()],
        train: TrainSettings {
            epochs: 1,
            seed: 1,
            batch_size: 1,
            lr_encoder: 0.0,
            lr_heads: 0.0,
            warmup: 0.0,
            weight_decay: 0.0,
            beta1: 0.0,
            beta2: 0.0,
            eps: 0.0,
            clip: 0.0,
            sentences: 0,
            train: vec![],
            dev: vec![],
            init: None,
        },
        tokenizer: None,
        word_shape: WordShape::None,
        decoder: Decoder::ChuLiuEdmonds,
        tag_pairs: Vec::new(),
        fast_guide: Default::default(),
    };
    let mut t = HashMap::new();
    let mut state = 12345u64;
    for (name, dims) in model::tensor_shapes(&cfg) {
        let Some(bare) = name.strip_prefix("bert.") else {
            continue;
        };
        let n: usize = dims.iter().product();
        let data: Vec<f32> = if bare.contains("LayerNorm.weight") {
            vec![1.0; n]
        } else {
            (0..n)
                .map(|_| {
                    state = state
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    ((state >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 0.1
                })
                .collect()
        };
        t.insert(
            bare.to_string(),
            Tensor::from_vec(data, dims, &Device::Cpu).unwrap(),
        );
    }
    candle_core::safetensors::save(&t, dir.join("model.safetensors")).unwrap();
    let hf = serde_json::json!({
        "vocab_size": shape.vocab_size,
        "hidden_size": shape.hidden_size,
        "num_hidden_layers": shape.num_hidden_layers,
        "num_attention_heads": shape.num_attention_heads,
        "intermediate_size": shape.intermediate_size,
        "max_position_embeddings": shape.max_position_embeddings,
        "type_vocab_size": 2,
        "hidden_act": "gelu"
    });
    std::fs::write(dir.join("config.json"), hf.to_string()).unwrap();
    std::fs::copy(
        nlp().join("minilm_l6_v2/tokenizer.json"),
        dir.join("tokenizer.json"),
    )
    .unwrap();
}

/// The first `n` sentences of a treebank, written to `out`.
fn head(src: &Path, n: usize, out: &Path) -> PathBuf {
    let mut s = conllu::read_file(src).unwrap();
    s.truncate(n);
    let mut bytes = Vec::new();
    conllu::write(&mut bytes, &s).unwrap();
    std::fs::write(out, bytes).unwrap();
    out.to_path_buf()
}

struct Data {
    _dir: tempfile::TempDir,
    encoder: PathBuf,
    train: Vec<PathBuf>,
    dev: Vec<PathBuf>,
}

fn data() -> &'static Data {
    static D: OnceLock<Data> = OnceLock::new();
    D.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let encoder = dir.path().join("encoder");
        tiny_encoder(&encoder);
        let n = nlp();
        let train = vec![
            head(
                &n.join("ud_english_ewt/en_ewt-ud-train.conllu"),
                16,
                &dir.path().join("ewt.conllu"),
            ),
            head(
                &n.join("ud_english_atis/en_atis-ud-train.conllu"),
                8,
                &dir.path().join("atis.conllu"),
            ),
        ];
        let dev = vec![head(
            &n.join("ud_english_ewt/en_ewt-ud-dev.conllu"),
            12,
            &dir.path().join("dev.conllu"),
        )];
        Data {
            _dir: dir,
            encoder,
            train,
            dev,
        }
    })
}

fn train_into(out: &Path) -> Vec<corplex::syntax::accurate::train::EpochScores> {
    train(&tiny_config(out)).unwrap()
}

/// The tiny model's training settings, writing to `out`.
fn tiny_config(out: &Path) -> AccurateTrainConfig {
    let d = data();
    AccurateTrainConfig {
        train: d.train.clone(),
        dev: d.dev.clone(),
        encoder: d.encoder.clone(),
        out: out.to_path_buf(),
        epochs: 2,
        seed: 3,
        max_sentences: None,
        max_dev_sentences: None,
        batch_size: 8,
        max_pieces: 126,
        lr_encoder: 1e-3,
        lr_heads: 1e-2,
        arc_dim: 16,
        label_dim: 8,
        dropout: 0.1,
        pooling: Pooling::First,
        word_shape: WordShape::None,
        decoder: Decoder::Eisner,
        tag_pairs: true,
        checkpoint_every: 2,
        resume: false,
        init: None,
        cuda: false,
        max_steps: None,
    }
}

/// A tiny model trained once per test process.
fn tiny_model() -> &'static Path {
    static M: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &M.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("accurate");
        let hist = train_into(&out);
        assert_eq!(hist.len(), 2);
        (dir, out)
    })
    .1
}

/// A copy of the tiny model in `to/m`, its config naming the encoder's
/// tokenizer by absolute path (the recorded one is relative to the folder).
fn copy_model(to: &Path) -> PathBuf {
    let dst = to.join("m");
    std::fs::create_dir_all(&dst).unwrap();
    std::fs::copy(
        tiny_model().join("model.safetensors"),
        dst.join("model.safetensors"),
    )
    .unwrap();
    let mut cfg: serde_json::Value =
        serde_json::from_slice(&std::fs::read(tiny_model().join("config.json")).unwrap()).unwrap();
    let tok = tiny_model().join(cfg["tokenizer"].as_str().expect("tokenizer recorded"));
    assert!(tok.is_file(), "{}", tok.display());
    cfg["tokenizer"] = tok.canonicalize().unwrap().display().to_string().into();
    std::fs::write(dst.join("config.json"), cfg.to_string()).unwrap();
    dst
}

/// The tensors of a model folder's `model.safetensors`.
fn weights(dir: &Path) -> HashMap<String, Tensor> {
    candle_core::safetensors::load(dir.join("model.safetensors"), &Device::Cpu).unwrap()
}

/// The largest absolute value of a tensor, as f32.
fn max_abs(t: &Tensor) -> f32 {
    t.to_dtype(candle_core::DType::F32)
        .and_then(|x| x.abs())
        .and_then(|x| x.flatten_all())
        .and_then(|x| x.max(0))
        .and_then(|x| x.to_scalar::<f32>())
        .unwrap()
}

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn eval_with(model: &Path) -> std::process::Output {
    let dev = &data().dev[0];
    corplex(&[
        "syntax",
        "eval",
        "--json",
        "--conllu",
        dev.to_str().unwrap(),
        "--syntax",
        "accurate",
        "--syntax-model",
        model.to_str().unwrap(),
    ])
}

#[test]
fn training_is_reproducible_and_the_model_loads() {
    let m = tiny_model();
    let tmp = tempfile::tempdir().unwrap();
    let again = tmp.path().join("again");
    train_into(&again);
    for f in ["config.json", "model.safetensors"] {
        assert_eq!(
            std::fs::read(m.join(f)).unwrap(),
            std::fs::read(again.join(f)).unwrap(),
            "{f} differs between two runs with the same seed"
        );
    }
    let cfg: serde_json::Value =
        serde_json::from_slice(&std::fs::read(m.join("config.json")).unwrap()).unwrap();
    assert_eq!(cfg["format"], model::FORMAT);
    // the Atis sentences have no XPOS: `_` is no XPOS class
    assert!(!cfg["xpos"].as_array().unwrap().iter().any(|x| x == "_"));
    assert!(cfg["labels"]
        .as_array()
        .unwrap()
        .iter()
        .any(|x| x == "root"));
    let o = eval_with(m);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["tokens"].as_u64().unwrap() > 100, "{v}");
    for k in ["upos", "uas", "las"] {
        let x = v[k].as_f64().unwrap();
        assert!((0.0..=100.0).contains(&x), "{k} {x}");
    }
}

/// Training with word-shape vectors on the pieces is reproducible too (the
/// caseless sentences of each step come from the seed), and the vectors
/// learn: the saved `heads.shape.weight` is no longer zero.
#[test]
fn shaped_training_is_reproducible() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |name: &str| {
        let out = tmp.path().join(name);
        train(&AccurateTrainConfig {
            epochs: 1,
            word_shape: WordShape::Pieces,
            ..tiny_config(&out)
        })
        .unwrap();
        out
    };
    let (a, b) = (run("a"), run("b"));
    for f in ["config.json", "model.safetensors"] {
        assert_eq!(
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
            "{f} differs between two runs with the same seed"
        );
    }
    let largest = max_abs(&weights(&a)["heads.shape.weight"]);
    assert!(largest > 0.0, "the shape vectors stayed at zero");
}

/// `syntax parse --syntax accurate` of `file` with the model in `model`.
fn parse_accurate(model: &Path, file: &Path) -> Vec<conllu::Sentence> {
    let o = corplex(&[
        "syntax",
        "parse",
        "--syntax",
        "accurate",
        "--syntax-model",
        model.to_str().unwrap(),
        file.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    conllu::read(std::io::Cursor::new(o.stdout), Path::new("stdout")).unwrap()
}

#[test]
fn accurate_parses_are_single_rooted_trees() {
    let sents = parse_accurate(
        tiny_model(),
        &nlp().join("ud_english_atis/en_atis-ud-test.conllu"),
    );
    assert!(sents.len() > 500);
    for s in &sents {
        let roots = s.words.iter().filter(|w| w.head == 0).count();
        assert_eq!(roots, 1, "{:?}", s.text());
        // every word reaches the root
        let heads = s.head_indices();
        for start in 0..heads.len() {
            let (mut v, mut steps) = (start, 0);
            while heads[v] != v {
                v = heads[v];
                steps += 1;
                assert!(steps <= heads.len(), "cycle in {:?}", s.text());
            }
        }
    }
}

/// A copy of the tiny model whose `config.json` a test rewrites, and the
/// first 300 sentences of EWT dev to parse with it.
struct Configurable {
    _tmp: tempfile::TempDir,
    model: PathBuf,
    dev: PathBuf,
}

impl Configurable {
    fn new() -> Configurable {
        let tmp = tempfile::tempdir().unwrap();
        let model = copy_model(tmp.path());
        let ewt_dev = nlp().join("ud_english_ewt/en_ewt-ud-dev.conllu");
        let dev = head(&ewt_dev, 300, &tmp.path().join("dev.conllu"));
        Configurable {
            _tmp: tmp,
            model,
            dev,
        }
    }

    fn config(&self) -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(self.model.join("config.json")).unwrap()).unwrap()
    }

    /// `syntax parse --syntax accurate` of the dev sentences with `cfg`.
    fn parse(&self, cfg: &serde_json::Value) -> Vec<conllu::Sentence> {
        std::fs::write(self.model.join("config.json"), cfg.to_string()).unwrap();
        parse_accurate(&self.model, &self.dev)
    }
}

/// No arc of the sentence crosses another (heads as `head_indices`
/// gives them: a root is its own head).
fn projective(heads: &[usize]) -> bool {
    let arcs: Vec<(usize, usize)> = (0..heads.len())
        .filter(|&d| heads[d] != d)
        .map(|d| (heads[d].min(d), heads[d].max(d)))
        .collect();
    arcs.iter()
        .all(|&(a, b)| arcs.iter().all(|&(c, d)| !(a < c && c < b && b < d)))
}

/// `decoder` in config.json picks the tree decoder: training records
/// `eisner` (projective trees only), `chu-liu-edmonds` gives trees of any
/// shape, and a config without the key decodes as `chu-liu-edmonds`,
/// as models made before the key did.
#[test]
fn the_configured_decoder_shapes_the_trees() {
    let m = Configurable::new();
    let mut cfg = m.config();
    assert_eq!(cfg["decoder"], "eisner");
    let parse = |cfg: &serde_json::Value| {
        let sents = m.parse(cfg);
        let crossing = sents
            .iter()
            .filter(|s| !projective(&s.head_indices()))
            .count();
        (crossing, sents.len())
    };
    let (eisner, n) = parse(&cfg);
    assert!(n >= 300, "{n} sentences");
    assert_eq!(eisner, 0, "Eisner trees cross");
    cfg["decoder"] = "chu-liu-edmonds".into();
    let (cle, _) = parse(&cfg);
    assert!(cle > 0, "no crossing tree from Chu-Liu/Edmonds");
    cfg.as_object_mut().unwrap().remove("decoder");
    assert_eq!(parse(&cfg).0, cle);
}

/// Training records the (UPOS, XPOS) pairs of its data in `tag_pairs`,
/// and a model with them tags every word with one of those pairs; without
/// the key each head picks apart, and the tiny model then pairs tags that
/// training never saw together.
#[test]
fn tag_pairs_keep_the_two_tag_heads_consistent() {
    let m = Configurable::new();
    let mut cfg = m.config();
    // the pairs of the training files, as the files give them
    let mut want = std::collections::BTreeSet::new();
    for f in &data().train {
        for s in conllu::read_file(f).unwrap() {
            for w in &s.words {
                if w.xpos != "_" {
                    want.insert((w.upos.clone(), w.xpos.clone()));
                }
            }
        }
    }
    let got: std::collections::BTreeSet<(String, String)> = cfg["tag_pairs"]
        .as_array()
        .expect("tag_pairs recorded")
        .iter()
        .map(|p| (p[0].as_str().unwrap().into(), p[1].as_str().unwrap().into()))
        .collect();
    assert_eq!(got, want);
    let unseen = |cfg: &serde_json::Value| {
        m.parse(cfg)
            .iter()
            .flat_map(|s| &s.words)
            .filter(|w| !want.contains(&(w.upos.clone(), w.xpos.clone())))
            .count()
    };
    assert_eq!(unseen(&cfg), 0);
    cfg.as_object_mut().unwrap().remove("tag_pairs");
    assert!(unseen(&cfg) > 0, "the heads agreed without tag_pairs");
}

#[test]
fn syntax_is_recorded_in_metrics_json() {
    let tmp = tempfile::tempdir().unwrap();
    let f = common::write(
        tmp.path(),
        "c.txt",
        b"pick up the red block.\nput it in the bowl on the left.\n",
    );
    let fast = analyze_json(&[f.to_str().unwrap()]);
    assert_eq!(fast[0]["syntax"], "fast");
    let acc = analyze_json(&[
        f.to_str().unwrap(),
        "--syntax",
        "accurate",
        "--syntax-model",
        tiny_model().to_str().unwrap(),
    ]);
    assert_eq!(acc[0]["syntax"], "accurate");
    assert!(acc[0]["depth_mean"].as_f64().unwrap() >= 1.0);
    // without a syntax group there is no pipeline to name
    let none = analyze_json(&[f.to_str().unwrap(), "--metrics", "readability"]);
    assert!(none[0]["syntax"].is_null());
}

fn assert_exit2(o: &std::process::Output, needles: &[&str]) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert_eq!(e.trim_end().lines().count(), 1, "one line: {e}");
    for n in needles {
        assert!(e.contains(n), "`{n}` not in: {e}");
    }
}

#[test]
fn a_missing_model_folder_or_file_is_exit_2_naming_it() {
    let tmp = tempfile::tempdir().unwrap();
    let gone = tmp.path().join("nothing");
    assert_exit2(&eval_with(&gone), &["nothing", "config.json"]);
    for f in ["config.json", "model.safetensors"] {
        let m = copy_model(&tmp.path().join(f));
        std::fs::remove_file(m.join(f)).unwrap();
        assert_exit2(&eval_with(&m), &[f, "missing"]);
    }
    // the tokenizer the config names
    let m = copy_model(&tmp.path().join("tok"));
    let cfg = std::fs::read_to_string(m.join("config.json")).unwrap();
    let mut cfg: serde_json::Value = serde_json::from_str(&cfg).unwrap();
    cfg["tokenizer"] = "gone/tokenizer.json".into();
    std::fs::write(m.join("config.json"), cfg.to_string()).unwrap();
    assert_exit2(&eval_with(&m), &["gone/tokenizer.json", "missing"]);
    // analyze too, and --syntax-model needs --syntax accurate
    let t = common::write(tmp.path(), "t.txt", b"go left.\n");
    let o = corplex(&[
        "analyze",
        t.to_str().unwrap(),
        "--syntax",
        "accurate",
        "--syntax-model",
        gone.to_str().unwrap(),
    ]);
    assert_exit2(&o, &["nothing"]);
    let o = corplex(&[
        "analyze",
        t.to_str().unwrap(),
        "--syntax-model",
        gone.to_str().unwrap(),
    ]);
    assert_exit2(&o, &["--syntax accurate"]);
    let o = corplex(&["analyze", t.to_str().unwrap(), "--syntax", "precise"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

#[test]
fn a_malformed_config_is_exit_2_naming_file_and_line() {
    let tmp = tempfile::tempdir().unwrap();
    let m = copy_model(tmp.path());
    std::fs::write(
        m.join("config.json"),
        "{\n  \"format\": \"corplex-accurate-1\",\n  \"encoder\": [\n",
    )
    .unwrap();
    assert_exit2(&eval_with(&m), &["config.json:"]);
    let m2 = copy_model(&tmp.path().join("fmt"));
    let mut cfg: serde_json::Value =
        serde_json::from_slice(&std::fs::read(m2.join("config.json")).unwrap()).unwrap();
    cfg["format"] = "something-else".into();
    std::fs::write(m2.join("config.json"), cfg.to_string()).unwrap();
    assert_exit2(
        &eval_with(&m2),
        &["config.json", "format", "corplex-accurate-1"],
    );
    let m3 = copy_model(&tmp.path().join("pairs"));
    let mut cfg: serde_json::Value =
        serde_json::from_slice(&std::fs::read(m3.join("config.json")).unwrap()).unwrap();
    cfg["tag_pairs"] = serde_json::json!([["NOUN", "NN"], ["NOUN", "NOT-A-TAG"]]);
    std::fs::write(m3.join("config.json"), cfg.to_string()).unwrap();
    assert_exit2(&eval_with(&m3), &["config.json", "tag_pairs", "NOT-A-TAG"]);
}

#[test]
fn weights_that_do_not_match_the_config_are_exit_2() {
    let tmp = tempfile::tempdir().unwrap();
    // one UPOS tag more in the config than the weights have rows
    let m = copy_model(&tmp.path().join("a"));
    let mut cfg: serde_json::Value =
        serde_json::from_slice(&std::fs::read(m.join("config.json")).unwrap()).unwrap();
    let n = cfg["upos"].as_array().unwrap().len();
    cfg["upos"].as_array_mut().unwrap().push("EXTRA".into());
    std::fs::write(m.join("config.json"), cfg.to_string()).unwrap();
    assert_exit2(
        &eval_with(&m),
        &[
            "model.safetensors",
            "heads.upos.weight",
            &format!("[{n}, 32]"),
            &format!("[{}, 32]", n + 1),
        ],
    );
    // a wider arc MLP in the config
    let m = copy_model(&tmp.path().join("b"));
    let mut cfg: serde_json::Value =
        serde_json::from_slice(&std::fs::read(m.join("config.json")).unwrap()).unwrap();
    cfg["arc_dim"] = 17.into();
    std::fs::write(m.join("config.json"), cfg.to_string()).unwrap();
    assert_exit2(
        &eval_with(&m),
        &["model.safetensors", "heads.arc", "expects"],
    );
    // not a safetensors file at all
    let m = copy_model(&tmp.path().join("c"));
    std::fs::write(m.join("model.safetensors"), b"not weights").unwrap();
    assert_exit2(
        &eval_with(&m),
        &["model.safetensors", "not a safetensors file"],
    );
    // f32 weights where f16 are expected
    let m = copy_model(&tmp.path().join("d"));
    let t = weights(&m);
    let f32s: HashMap<String, Tensor> = t
        .into_iter()
        .map(|(k, v)| (k, v.to_dtype(candle_core::DType::F32).unwrap()))
        .collect();
    candle_core::safetensors::save(&f32s, m.join("model.safetensors")).unwrap();
    assert_exit2(
        &eval_with(&m),
        &["model.safetensors", "F32", "expected F16"],
    );
}

/// The shipped model (`models/accurate/`, loaded by default) on the first
/// 300 sentences of EWT test and Atis test (measured at commit: 96.90 /
/// 89.30 and 97.97 / 94.19, run 6 with Eisner decoding and tag pairs;
/// with the fast guide 97.42 / 90.72 and 98.31 / 94.42; gold tokens): a regression
/// bound a few points under the scores measured when it was committed
/// (models/README.md gives the full test sets' scores). Both sets are
/// held out from its training and model selection.
#[test]
fn the_shipped_model_loads_by_default_and_parses_held_out_sentences() {
    let tmp = tempfile::tempdir().unwrap();
    let n = nlp();
    for (set, file, upos_min, uas_min) in [
        (
            "ewt",
            "ud_english_ewt/en_ewt-ud-test.conllu",
            SHIPPED_EWT.0,
            SHIPPED_EWT.1,
        ),
        (
            "atis",
            "ud_english_atis/en_atis-ud-test.conllu",
            SHIPPED_ATIS.0,
            SHIPPED_ATIS.1,
        ),
    ] {
        let f = head(
            &n.join(file),
            300,
            &tmp.path().join(format!("{set}.conllu")),
        );
        let o = corplex(&[
            "syntax",
            "eval",
            "--json",
            "--conllu",
            f.to_str().unwrap(),
            "--syntax",
            "accurate",
        ]);
        assert!(o.status.success(), "{set}: {}", stderr(&o));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let (upos, uas) = (v["upos"].as_f64().unwrap(), v["uas"].as_f64().unwrap());
        assert!(
            upos >= upos_min && uas >= uas_min,
            "{set}: UPOS {upos} (≥ {upos_min}), UAS {uas} (≥ {uas_min})"
        );
    }
    // the shipped folder is the documented one, f16 and within 60 MB
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/accurate");
    let size = std::fs::metadata(dir.join("model.safetensors"))
        .unwrap()
        .len();
    assert!(size <= 60 << 20, "{size} bytes");
    let cfg: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("config.json")).unwrap()).unwrap();
    assert_eq!(cfg["format"], model::FORMAT);
    assert_eq!(cfg["word_shape"], "pieces");
    assert_eq!(cfg["decoder"], "eisner");
    assert!(cfg["tag_pairs"].as_array().is_some_and(|p| p.len() > 90));
}

/// Regression bounds (UPOS, UAS) of the shipped model on the first 300
/// sentences of EWT test and Atis test (measured when it was committed:
/// 96.90 / 89.30 and 97.97 / 94.19, with the fast guide 97.42 / 90.72 and
/// 98.31 / 94.42; the fast models: about 95 / 84).
const SHIPPED_EWT: (f64, f64) = (95.0, 86.0);
const SHIPPED_ATIS: (f64, f64) = (97.0, 92.5);

/// `analyze` and `syntax parse` run the accurate network over many
/// documents' sentences at once (sorted by length across them); each
/// document must get the tags and trees it gets alone.
#[test]
fn documents_parsed_together_match_documents_parsed_alone() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/accurate");
    let p =
        corplex::syntax::Pipeline::cached(&corplex::syntax::PipelineChoice::Accurate(dir)).unwrap();
    assert!(p.batches_documents());
    // raw texts of held-out sentences of both treebanks, two per document
    let mut texts = Vec::new();
    for file in [
        "ud_english_ewt/en_ewt-ud-test.conllu",
        "ud_english_atis/en_atis-ud-test.conllu",
    ] {
        let src = std::fs::read_to_string(nlp().join(file)).unwrap();
        let lines: Vec<&str> = src
            .lines()
            .filter_map(|l| l.strip_prefix("# text = "))
            .take(60)
            .collect();
        texts.extend(lines.chunks(2).map(|c| c.join(" ")));
    }
    let mut together: Vec<corplex::doc::Doc> = texts
        .iter()
        .map(|t| corplex::doc::Doc::new(t.as_str()))
        .collect();
    p.annotate_many(&mut together, true).unwrap();
    let mut sentences = 0;
    for (t, d) in texts.iter().zip(&together) {
        let mut alone = corplex::doc::Doc::new(t.as_str());
        p.annotate(&mut alone).unwrap();
        assert!(alone.syntax.is_some());
        assert_eq!(alone.syntax, d.syntax, "{t}");
        sentences += d.sents.len();
    }
    assert!(texts.len() == 60 && sentences >= 60, "{sentences}");
}

/// `--init` starts from an accurate model's weights: with both learning
/// rates 0 the saved weights are the starting model's values; a
/// model of another shape is refused, naming its config.json and field.
#[test]
fn training_can_start_from_an_accurate_model() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("again");
    let cfg = AccurateTrainConfig {
        epochs: 1,
        lr_encoder: 0.0,
        lr_heads: 0.0,
        init: Some(tiny_model().to_path_buf()),
        ..tiny_config(&out)
    };
    train(&cfg).unwrap();
    // the same values (the optimizer's `- 0` may turn a −0.0 into +0.0)
    let (a, b) = (weights(&out), weights(tiny_model()));
    assert_eq!(a.len(), b.len());
    for (k, t) in &a {
        let f32 = |x: &Tensor| x.to_dtype(candle_core::DType::F32).unwrap();
        assert_eq!(max_abs(&(f32(t) - f32(&b[k])).unwrap()), 0.0, "{k}");
    }
    let c: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("config.json")).unwrap()).unwrap();
    assert_eq!(
        c["train"]["init"].as_str(),
        Some(tiny_model().display().to_string().as_str())
    );
    // shape vectors added to a model without them start at zero, at
    // either place: with both learning rates 0 the model tags and parses
    // as the one it started from
    let d = data();
    let dev = conllu::read_file(&d.dev[0]).unwrap();
    let words: Vec<Vec<&str>> = dev
        .iter()
        .take(40)
        .map(|s| s.words.iter().map(|w| w.form.as_str()).collect())
        .collect();
    let before = corplex::syntax::accurate::Accurate::load(tiny_model()).unwrap();
    let parsed = before.analyze(&words).unwrap();
    for (place, name) in [(WordShape::Words, "words"), (WordShape::Pieces, "pieces")] {
        let shaped_out = tmp.path().join(name);
        let shaped = AccurateTrainConfig {
            word_shape: place,
            out: shaped_out.clone(),
            ..cfg.clone()
        };
        train(&shaped).unwrap();
        let s = weights(&shaped_out);
        assert_eq!(s.len(), b.len() + 1);
        assert_eq!(s["heads.shape.weight"].dims(), &[7, 32]);
        let after = corplex::syntax::accurate::Accurate::load(&shaped_out).unwrap();
        assert_eq!(after.config().word_shape, place);
        assert_eq!(after.analyze(&words).unwrap(), parsed, "{name}");
        // a shaped model cannot start a run with the vectors elsewhere
        let e = train(&AccurateTrainConfig {
            init: Some(shaped_out.clone()),
            out: tmp.path().join(format!("{name}-moved")),
            ..cfg.clone()
        })
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("word_shape") && e.contains("--word-shape"),
            "{e}"
        );
    }
    let wider = AccurateTrainConfig {
        arc_dim: 32,
        out: tmp.path().join("wider"),
        ..cfg
    };
    let e = train(&wider).unwrap_err().to_string();
    assert!(
        e.contains(&tiny_model().join("config.json").display().to_string())
            && e.contains("arc_dim")
            && e.contains("--init"),
        "{e}"
    );
}

/// The shipped model folder with its config's `fast_guide` replaced
/// (`None`: removed), the weights linked or copied, the tokenizer path
/// made absolute.
fn shipped_with_guide(to: &Path, guide: Option<serde_json::Value>) -> PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/accurate");
    std::fs::create_dir_all(to).unwrap();
    let w = to.join("model.safetensors");
    if std::fs::hard_link(src.join("model.safetensors"), &w).is_err() {
        std::fs::copy(src.join("model.safetensors"), &w).unwrap();
    }
    let mut cfg: serde_json::Value =
        serde_json::from_slice(&std::fs::read(src.join("config.json")).unwrap()).unwrap();
    let tok = src.join(cfg["tokenizer"].as_str().expect("tokenizer recorded"));
    cfg["tokenizer"] = tok.canonicalize().unwrap().display().to_string().into();
    let obj = cfg.as_object_mut().unwrap();
    match guide {
        Some(g) => obj.insert("fast_guide".into(), g),
        None => obj.remove("fast_guide"),
    };
    std::fs::write(to.join("config.json"), cfg.to_string()).unwrap();
    to.to_path_buf()
}

/// `syntax eval --out` of `gold`: the predicted sentences.
fn eval_out(gold: &Path, out: &Path, accurate: Option<&Path>) -> Vec<conllu::Sentence> {
    let mut args = vec![
        "syntax".to_string(),
        "eval".into(),
        "--conllu".into(),
        gold.display().to_string(),
        "--out".into(),
        out.display().to_string(),
    ];
    if let Some(m) = accurate {
        args.extend([
            "--syntax".into(),
            "accurate".into(),
            "--syntax-model".into(),
        ]);
        args.push(m.display().to_string());
    }
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = corplex(&a);
    assert!(o.status.success(), "{}", stderr(&o));
    conllu::read_file(out).unwrap()
}

/// `fast_guide` adds its weights to the model's log-probabilities of the
/// fast pipeline's choices: with huge weights the accurate pipeline gives
/// the fast tags (where the model has the pair), heads (where the fast
/// tree has one root, which every decoded tree has) and labels; without
/// one it is the model alone; the shipped weights change some words.
#[test]
fn the_fast_guide_pulls_the_model_toward_the_fast_pipeline() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let gold = head(
        &nlp().join("ud_english_ewt/en_ewt-ud-test.conllu"),
        120,
        &t.join("gold.conllu"),
    );
    let huge = serde_json::json!({"arc": 1000.0, "tag": 1000.0, "label": 1000.0});
    let fast = eval_out(&gold, &t.join("fast.conllu"), None);
    let pulled = eval_out(
        &gold,
        &t.join("pulled.conllu"),
        Some(&shipped_with_guide(&t.join("huge"), Some(huge))),
    );
    let alone = eval_out(
        &gold,
        &t.join("alone.conllu"),
        Some(&shipped_with_guide(&t.join("alone"), None)),
    );
    let shipped = eval_out(
        &gold,
        &t.join("shipped.conllu"),
        Some(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("models/accurate")
                .as_path(),
        ),
    );
    let cfg: serde_json::Value = serde_json::from_slice(
        &std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("models/accurate/config.json"))
            .unwrap(),
    )
    .unwrap();
    assert!(cfg["fast_guide"]["arc"].as_f64().unwrap() > 0.0);
    let labels: std::collections::HashSet<&str> = cfg["labels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l.as_str().unwrap())
        .collect();
    let pairs: std::collections::HashSet<(String, String)> = cfg["tag_pairs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p[0].as_str().unwrap().into(), p[1].as_str().unwrap().into()))
        .collect();
    let (mut words, mut tagged, mut headed, mut differ) = (0, 0, 0, 0);
    for (((f, p), a), s) in fast.iter().zip(&pulled).zip(&alone).zip(&shipped) {
        let one_root = f.words.iter().filter(|w| w.head == 0).count() == 1;
        for (((fw, pw), aw), sw) in f.words.iter().zip(&p.words).zip(&a.words).zip(&s.words) {
            words += 1;
            if pairs.contains(&(fw.upos.clone(), fw.xpos.clone())) {
                assert_eq!((&pw.upos, &pw.xpos), (&fw.upos, &fw.xpos), "{}", fw.form);
                tagged += 1;
            }
            if one_root {
                assert_eq!(pw.head, fw.head, "{}", fw.form);
                // a label the model has (every label of the shipped parser)
                if labels.contains(fw.deprel.as_str()) || fw.head == 0 {
                    assert_eq!(pw.deprel, fw.deprel, "{}", fw.form);
                }
                headed += 1;
            }
            differ += ((aw.head, &aw.deprel, &aw.upos) != (sw.head, &sw.deprel, &sw.upos)) as usize;
        }
    }
    assert!(
        tagged * 10 >= words * 9 && headed * 2 >= words,
        "{tagged} {headed} of {words}"
    );
    assert!(differ > 0, "the shipped guide changed nothing");
    // a sentence longer than the encoder's 510 pieces is parsed in parts,
    // each guided by the fast heads that fall inside it
    let long = t.join("long.txt");
    let cmd = "pick up the red block and put it in the bowl ";
    std::fs::write(&long, cmd.repeat(60)).unwrap();
    let sents = parse_accurate(&t.join("huge"), &long);
    assert_eq!(sents.len(), 1);
    let n = sents[0].words.len();
    assert_eq!(n, 660);
    assert!(sents[0]
        .words
        .iter()
        .all(|w| w.head <= n && !w.deprel.is_empty()));
}
