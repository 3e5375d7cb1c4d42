//! The `accurate` syntax pipeline (`--syntax accurate`): a tagger and
//! parser fine-tuned on the MiniLM encoder, loaded from a model folder
//! (`models/accurate/` by default):
//!
//! - `config.json`: [`model::AccurateConfig`] (shape, label sets, training
//!   settings);
//! - `model.safetensors`: the weights (f16), names and shapes as
//!   [`model::tensor_shapes`] gives them for the config;
//! - the encoder's WordPiece `tokenizer.json`, named by the config's
//!   `tokenizer` (relative to the folder), else `tokenizer.json` in it.
//!
//! Files: [`model`] (the network), [`train`] (fine-tuning), [`mst`] (the
//! tree decoders: Eisner's projective one and Chu–Liu/Edmonds, both with
//! one root). Loading checks every file
//! against the config; a problem is one line naming the file and what was
//! expected (exit status 2).

#[cfg(feature = "transformer")]
pub mod model;
pub mod mst;
#[cfg(feature = "transformer")]
pub mod train;

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// Which syntax pipeline `--syntax` picks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SyntaxMode {
    /// The averaged-perceptron tagger and transition parser (`models/*.bin`).
    #[default]
    Fast,
    /// The transformer tagger and biaffine parser (`models/accurate/`).
    Accurate,
}

crate::named::command_names!(SyntaxMode, "syntax pipeline", {
    Fast => "fast", "Averaged-perceptron tagger and transition parser (models/tagger.bin, parser.bin)",
    Accurate => "accurate", "MiniLM tagger and biaffine parser (models/accurate/)",
});

/// The folder of the accurate model: `--syntax-model`, else
/// `accurate/` under [`crate::syntax::models_dir`].
pub fn model_dir(explicit: Option<&Path>) -> PathBuf {
    explicit
        .map(Path::to_path_buf)
        .unwrap_or_else(|| crate::syntax::models_dir().join("accurate"))
}

/// The pipeline choice of `--tagger`, `--syntax` and `--syntax-model`
/// together: `accurate` brings its own tagger, so it takes no `--tagger`
/// other than the default, and `--syntax-model` needs `accurate`.
pub fn choose(
    tagger: &str,
    mode: SyntaxMode,
    model: Option<&Path>,
) -> Result<crate::syntax::PipelineChoice> {
    match mode {
        SyntaxMode::Fast => {
            if let Some(m) = model {
                return Err(Error::Usage(format!(
                    "--syntax-model {}: only with --syntax accurate",
                    m.display()
                )));
            }
            tagger.parse()
        }
        SyntaxMode::Accurate => {
            if !matches!(tagger, "perceptron" | "") {
                return Err(Error::Usage(format!(
                    "--tagger {tagger}: --syntax accurate has its own tagger"
                )));
            }
            Ok(crate::syntax::PipelineChoice::Accurate(model_dir(model)))
        }
    }
}

#[cfg(feature = "transformer")]
pub use load::{Accurate, Guide, Mapped, Predicted};

#[cfg(feature = "transformer")]
mod load {
    use std::collections::HashMap;
    use std::path::Path;

    use candle_core::{DType, Device, Tensor, D};
    use tokenizers::Tokenizer;

    use super::model::{self, AccurateConfig, Biaffine, Decoder};
    use super::mst;
    use crate::error::{Error, Location, Result};

    /// One sentence's analysis: indices into the config's label sets, heads
    /// 0-based with the root pointing at itself.
    #[derive(Debug, Clone, PartialEq, Eq)]
    pub struct Predicted {
        /// UPOS ids.
        pub upos: Vec<usize>,
        /// XPOS ids.
        pub xpos: Vec<usize>,
        /// Head of each word (a root is its own head).
        pub heads: Vec<usize>,
        /// Label ids.
        pub labels: Vec<usize>,
    }

    /// A sentence, or a piece of one that fits the position table: its
    /// index, its first word's index, the pieces and the shape class of
    /// each of its words.
    type Unit = (usize, usize, Vec<Vec<u32>>, Vec<u32>);

    /// A tag id per slot of each sentence of a batch, `[B][N]`.
    type SlotTags = Vec<Vec<usize>>;

    /// The fast pipeline's choices for each word of each sentence, in the
    /// accurate model's ids ([`AccurateConfig::fast_guide`]): head (a
    /// root its own), (UPOS, XPOS) where the model has both tags, label
    /// where the model has it.
    #[derive(Debug, Clone, Default)]
    pub struct Guide {
        /// Head of each word.
        pub heads: Vec<Vec<usize>>,
        /// (UPOS, XPOS) ids of each word.
        pub tags: Vec<Vec<Option<(usize, usize)>>>,
        /// Label id of each word.
        pub labels: Vec<Vec<Option<usize>>>,
    }

    /// The guide's entry for slot `d` (1-based) of a unit starting at word
    /// `o` of sentence `si`.
    fn guide_at<T: Copy>(v: &[Vec<T>], si: usize, o: usize, d: usize) -> Option<T> {
        v.get(si)?.get(o + d - 1).copied()
    }

    /// Index of the best of `scores` with `w` added at `bonus` (the first
    /// of equal scores wins).
    fn best_with_bonus(scores: &[f32], bonus: Option<usize>, w: f32) -> usize {
        let mut best = (f32::NEG_INFINITY, 0);
        for (i, &v) in scores.iter().enumerate() {
            let v = v + if bonus == Some(i) { w } else { 0.0 };
            if v > best.0 {
                best = (v, i);
            }
        }
        best.1
    }

    /// The slot (0 = root) of sentence word `h`, the head of slot `d` of a
    /// unit of `len` words starting at word `o`; none outside the unit.
    fn slot_of(h: usize, o: usize, d: usize, len: usize) -> Option<usize> {
        if h == o + d - 1 {
            Some(0)
        } else if (o..o + len).contains(&h) {
            Some(h - o + 1)
        } else {
            None
        }
    }

    /// The loaded accurate pipeline: network, tokenizer, device.
    pub struct Accurate {
        /// The network.
        pub net: Biaffine,
        tok: Tokenizer,
        cls: u32,
        sep: u32,
        pad: u32,
        unk: u32,
        device: Device,
        /// [`AccurateConfig::tag_pairs`] as (UPOS, XPOS) indices.
        pairs: Vec<(usize, usize)>,
    }

    fn bad(path: &Path, msg: impl Into<String>) -> Error {
        Error::input(Location::file(path), msg)
    }

    /// A tokenizer file, its special pieces checked.
    pub(crate) fn tokenizer(path: &Path) -> Result<(Tokenizer, [u32; 4])> {
        if !path.is_file() {
            return Err(bad(
                path,
                "missing: expected the encoder's WordPiece tokenizer.json",
            ));
        }
        let tok = Tokenizer::from_file(path)
            .map_err(|e| bad(path, format!("not a tokenizers tokenizer.json: {e}")))?;
        let mut ids = [0u32; 4];
        for (k, name) in ["[CLS]", "[SEP]", "[PAD]", "[UNK]"].iter().enumerate() {
            ids[k] = tok
                .token_to_id(name)
                .ok_or_else(|| bad(path, format!("vocabulary lacks {name}")))?;
        }
        Ok((tok, ids))
    }

    /// Check named tensors against the shapes the config gives: every one
    /// present, with that shape and `dtype`, and nothing else.
    pub(crate) fn check_tensors(
        path: &Path,
        config: &AccurateConfig,
        t: &HashMap<String, Tensor>,
        dtype: DType,
    ) -> Result<()> {
        let want = model::tensor_shapes(config);
        for (name, shape) in &want {
            let got = t.get(name).ok_or_else(|| {
                bad(
                    path,
                    format!("tensor `{name}` missing (config.json expects shape {shape:?})"),
                )
            })?;
            if got.dims() != shape.as_slice() {
                return Err(bad(
                    path,
                    format!(
                        "tensor `{name}` has shape {:?}, config.json expects {shape:?}",
                        got.dims()
                    ),
                ));
            }
            if got.dtype() != dtype {
                return Err(bad(
                    path,
                    format!("tensor `{name}` is {:?}, expected {dtype:?}", got.dtype()),
                ));
            }
        }
        if let Some(extra) = t
            .keys()
            .filter(|k| !want.iter().any(|(n, _)| n == *k))
            .min()
        {
            return Err(bad(
                path,
                format!("unexpected tensor `{extra}` (not in config.json's model)"),
            ));
        }
        Ok(())
    }

    /// A model folder's f16 weights, checked against `config`, as f32 on
    /// the CPU.
    pub(crate) fn read_weights(
        wp: &Path,
        config: &AccurateConfig,
    ) -> Result<HashMap<String, Tensor>> {
        if !wp.is_file() {
            return Err(bad(
                wp,
                "missing: expected the accurate model's f16 weights",
            ));
        }
        let raw = candle_core::safetensors::load(wp, &Device::Cpu)
            .map_err(|e| bad(wp, format!("not a safetensors file: {e}")))?;
        check_tensors(wp, config, &raw, DType::F16)?;
        raw.into_iter()
            .map(|(k, t)| Ok((k, t.to_dtype(DType::F32)?)))
            .collect::<candle_core::Result<HashMap<_, _>>>()
            .map_err(crate::nn::cerr)
    }

    /// Read and check `config.json`.
    pub(crate) fn read_config(path: &Path) -> Result<AccurateConfig> {
        if !path.is_file() {
            return Err(bad(
                path,
                "missing: expected the accurate model's config.json (see models/README.md)",
            ));
        }
        let c: AccurateConfig = crate::io::read_json(path)?;
        let field =
            |f: &str, msg: String| Error::input(Location::file(path).with_field(Some(f)), msg);
        if c.format != model::FORMAT {
            return Err(field(
                "format",
                format!("expected `{}`, found `{}`", model::FORMAT, c.format),
            ));
        }
        if let Some((f, why)) = c.encoder.bert().problem() {
            return Err(field(
                &format!("encoder.{f}"),
                format!("not a usable encoder shape: {f} {why}"),
            ));
        }
        for (f, v) in [("upos", &c.upos), ("xpos", &c.xpos), ("labels", &c.labels)] {
            if v.is_empty() {
                return Err(field(f, "expected at least one tag".into()));
            }
        }
        if c.arc_dim == 0 || c.label_dim == 0 {
            return Err(field(
                "arc_dim",
                "arc_dim and label_dim must be at least 1".into(),
            ));
        }
        if !c.labels.iter().any(|l| l == "root") {
            return Err(field("labels", "expected a `root` label".into()));
        }
        for [u, x] in &c.tag_pairs {
            if !c.upos.contains(u) || !c.xpos.contains(x) {
                return Err(field(
                    "tag_pairs",
                    format!("[{u:?}, {x:?}]: expected a tag of `upos` and one of `xpos`"),
                ));
            }
        }
        Ok(c)
    }

    impl Accurate {
        /// Load and check a model folder.
        pub fn load(dir: &Path) -> Result<Accurate> {
            if !dir.is_dir() {
                return Err(bad(
                    dir,
                    "no accurate model folder here (expected config.json and model.safetensors; see models/README.md)",
                ));
            }
            let config = read_config(&dir.join("config.json"))?;
            let w = read_weights(&dir.join("model.safetensors"), &config)?;
            let dev = Device::Cpu;
            let tok_path = dir.join(config.tokenizer.as_deref().unwrap_or("tokenizer.json"));
            let (tok, [cls, sep, pad, unk]) = tokenizer(&tok_path)?;
            let net = Biaffine::from_tensors(config, &w).map_err(crate::nn::cerr)?;
            Ok(Accurate::new(net, tok, [cls, sep, pad, unk], dev))
        }

        /// A pipeline from parts (training builds one for dev scoring).
        pub(crate) fn new(
            net: Biaffine,
            tok: Tokenizer,
            ids: [u32; 4],
            device: Device,
        ) -> Accurate {
            let [cls, sep, pad, unk] = ids;
            let c = &net.config;
            let at = |v: &[String], t: &str| v.iter().position(|x| x == t);
            let pairs = c
                .tag_pairs
                .iter()
                .filter_map(|[u, x]| Some((at(&c.upos, u)?, at(&c.xpos, x)?)))
                .collect();
            Accurate {
                pairs,
                net,
                tok,
                cls,
                sep,
                pad,
                unk,
                device,
            }
        }

        /// The config.
        pub fn config(&self) -> &AccurateConfig {
            &self.net.config
        }

        /// WordPiece pieces of each word (a word without pieces gets `[UNK]`).
        pub fn pieces(&self, words: &[&str]) -> Result<Vec<Vec<u32>>> {
            let mut out = vec![Vec::new(); words.len()];
            if words.is_empty() {
                return Ok(out);
            }
            let enc = self
                .tok
                .encode(words.to_vec(), false)
                .map_err(|e| Error::Other(format!("tokenizer: {e}")))?;
            for (id, w) in enc.get_ids().iter().zip(enc.get_word_ids()) {
                if let Some(w) = w {
                    out[*w as usize].push(*id);
                }
            }
            for p in out.iter_mut().filter(|p| p.is_empty()) {
                p.push(self.unk);
            }
            Ok(out)
        }

        /// Most pieces a sentence may have between `[CLS]` and `[SEP]`.
        pub fn max_pieces(&self) -> usize {
            self.net.config.encoder.max_position_embeddings.min(512) - 2
        }

        /// Tag and parse sentences (gold-tokenized words).
        pub fn analyze(&self, sents: &[Vec<&str>]) -> Result<Vec<Predicted>> {
            self.analyze_guided(sents, None)
        }

        /// [`Accurate::analyze`], with the config's
        /// [`AccurateConfig::fast_guide`] weights added for the choices in
        /// `guide` (one entry per sentence).
        pub fn analyze_guided(
            &self,
            sents: &[Vec<&str>],
            guide: Option<&Guide>,
        ) -> Result<Vec<Predicted>> {
            let max = self.max_pieces();
            // units: (sentence, first word, pieces per word, word shapes),
            // each fitting
            let mut units: Vec<Unit> = Vec::new();
            for (si, words) in sents.iter().enumerate() {
                let pieces = self.pieces(words)?;
                let shapes = model::word_shapes(words);
                for (c, (chunk, sh)) in pieces
                    .chunks(max.max(1))
                    .zip(shapes.chunks(max.max(1)))
                    .enumerate()
                {
                    let mut chunk = chunk.to_vec();
                    let total: usize = chunk.iter().map(Vec::len).sum();
                    if total > max {
                        let cap = (max / chunk.len()).max(1);
                        for p in chunk.iter_mut() {
                            p.truncate(cap);
                        }
                    }
                    units.push((si, c * max.max(1), chunk, sh.to_vec()));
                }
            }
            let mut out: Vec<Predicted> = sents
                .iter()
                .map(|s| Predicted {
                    upos: vec![0; s.len()],
                    xpos: vec![0; s.len()],
                    heads: (0..s.len()).collect(),
                    labels: vec![0; s.len()],
                })
                .collect();
            let mut order: Vec<usize> = (0..units.len()).collect();
            let len = |u: &Unit| u.2.iter().map(Vec::len).sum::<usize>();
            order.sort_by_key(|&i| (len(&units[i]), i));
            let mut at = 0;
            while at < order.len() {
                // up to 64 sentences and about 8k padded pieces per batch
                let mut end = at + 1;
                while end < order.len()
                    && end - at < 64
                    && (end + 1 - at) * (len(&units[order[end]]) + 2) <= 8192
                {
                    end += 1;
                }
                let batch: Vec<&Unit> = order[at..end].iter().map(|&i| &units[i]).collect();
                let res = self.run_batch(&batch, guide).map_err(crate::nn::cerr)?;
                for (u, p) in batch.iter().zip(res) {
                    let o = &mut out[u.0];
                    for (k, w) in (u.1..u.1 + p.upos.len()).enumerate() {
                        o.upos[w] = p.upos[k];
                        o.xpos[w] = p.xpos[k];
                        o.heads[w] = p.heads[k] + u.1;
                        o.labels[w] = p.labels[k];
                    }
                }
                at = end;
            }
            Ok(out)
        }

        /// UPOS and XPOS of every slot `[B][N]`: the best of each apart, or,
        /// with tag pairs, the best pair (summed log-probabilities; ties go to
        /// the first pair).
        /// With a guide, the fast tagger's (UPOS, XPOS) of each slot gets
        /// the guide's tag weight (on the pair, or on each tag apart).
        fn tags(
            &self,
            s: &model::Scores,
            guided: Option<(&Guide, &[&Unit])>,
        ) -> candle_core::Result<(SlotTags, SlotTags)> {
            let to_usize = |v: Vec<Vec<u32>>| -> Vec<Vec<usize>> {
                v.into_iter()
                    .map(|r| r.into_iter().map(|t| t as usize).collect())
                    .collect()
            };
            let w = self.net.config.fast_guide.tag as f32;
            let guided = guided.filter(|_| w != 0.0);
            if self.pairs.is_empty() && guided.is_none() {
                let upos = s.upos.argmax(D::Minus1)?.to_vec2()?;
                let xpos = s.xpos.argmax(D::Minus1)?.to_vec2()?;
                return Ok((to_usize(upos), to_usize(xpos)));
            }
            let up: Vec<Vec<Vec<f32>>> =
                candle_nn::ops::log_softmax(&s.upos, D::Minus1)?.to_vec3()?;
            let xp: Vec<Vec<Vec<f32>>> =
                candle_nn::ops::log_softmax(&s.xpos, D::Minus1)?.to_vec3()?;
            let (mut upos, mut xpos) = (Vec::new(), Vec::new());
            for (k, (u, x)) in up.iter().zip(&xp).enumerate() {
                let mut best_u = Vec::with_capacity(u.len());
                let mut best_x = Vec::with_capacity(u.len());
                for (d, (pu, px)) in u.iter().zip(x).enumerate() {
                    let fast = guided.and_then(|(g, units)| {
                        guide_at(&g.tags, units[k].0, units[k].1, d.max(1)).flatten()
                    });
                    let best = if self.pairs.is_empty() {
                        // each tag apart, the fast one of each with the weight
                        (
                            best_with_bonus(pu, fast.map(|f| f.0), w),
                            best_with_bonus(px, fast.map(|f| f.1), w),
                        )
                    } else {
                        let mut best = (f32::NEG_INFINITY, self.pairs[0]);
                        for &(i, j) in &self.pairs {
                            let v = pu[i] + px[j] + if fast == Some((i, j)) { w } else { 0.0 };
                            if v > best.0 {
                                best = (v, (i, j));
                            }
                        }
                        best.1
                    };
                    best_u.push(best.0);
                    best_x.push(best.1);
                }
                upos.push(best_u);
                xpos.push(best_x);
            }
            Ok((upos, xpos))
        }

        fn run_batch(
            &self,
            units: &[&Unit],
            guide: Option<&Guide>,
        ) -> candle_core::Result<Vec<Predicted>> {
            let gw = self.net.config.fast_guide;
            let pieces: Vec<&[Vec<u32>]> = units.iter().map(|u| u.2.as_slice()).collect();
            let shapes: Vec<&[u32]> = units.iter().map(|u| u.3.as_slice()).collect();
            let c = &self.net.config;
            let b = model::make_batch(
                &pieces,
                &shapes,
                [self.cls, self.sep, self.pad],
                c,
                &self.device,
            )?;
            let s = self.net.forward(&b, None)?;
            let (upos, xpos) = self.tags(&s, guide.map(|g| (g, units)))?;
            let arcs: Vec<Vec<Vec<f32>>> =
                candle_nn::ops::log_softmax(&s.arcs, D::Minus1)?.to_vec3()?;
            let n = b.lens.iter().copied().max().unwrap_or(0) + 1;
            let mut heads_slot = vec![0u32; b.lens.len() * n];
            let mut trees = Vec::with_capacity(b.lens.len());
            for (k, &len) in b.lens.iter().enumerate() {
                let mut m: Vec<Vec<f64>> = (0..=len)
                    .map(|d| (0..=len).map(|h| arcs[k][d][h] as f64).collect())
                    .collect();
                if let Some(g) = guide.filter(|_| gw.arc != 0.0) {
                    let (si, o) = (units[k].0, units[k].1);
                    for (d, row) in m.iter_mut().enumerate().skip(1) {
                        if let Some(h) =
                            guide_at(&g.heads, si, o, d).and_then(|h| slot_of(h, o, d, len))
                        {
                            row[h] += gw.arc;
                        }
                    }
                }
                let h = match c.decoder {
                    Decoder::ChuLiuEdmonds => mst::decode(&m),
                    Decoder::Eisner => mst::decode_projective(&m),
                };
                for d in 1..=len {
                    heads_slot[k * n + d] = h[d] as u32;
                }
                trees.push(h);
            }
            let ht = Tensor::from_vec(heads_slot, (b.lens.len(), n), &self.device)?;
            let label_scores = self.net.labels(&s, &ht)?;
            let labels: Vec<Vec<u32>> = match guide.filter(|_| gw.label != 0.0) {
                None => label_scores.argmax(D::Minus1)?.to_vec2()?,
                Some(g) => {
                    // the fast label gets the bonus where the heads agree
                    let lp: Vec<Vec<Vec<f32>>> =
                        candle_nn::ops::log_softmax(&label_scores, D::Minus1)?.to_vec3()?;
                    lp.iter()
                        .enumerate()
                        .map(|(k, rows)| {
                            let (si, o, len) = (units[k].0, units[k].1, b.lens[k]);
                            rows.iter()
                                .enumerate()
                                .map(|(d, p)| {
                                    let agree = d >= 1
                                        && d <= len
                                        && guide_at(&g.heads, si, o, d)
                                            .and_then(|h| slot_of(h, o, d, len))
                                            == Some(trees[k][d]);
                                    let fast = guide_at(&g.labels, si, o, d.max(1)).flatten();
                                    let fast = fast.filter(|_| agree);
                                    best_with_bonus(p, fast, gw.label as f32) as u32
                                })
                                .collect()
                        })
                        .collect()
                }
            };
            Ok(b.lens
                .iter()
                .enumerate()
                .map(|(k, &len)| Predicted {
                    upos: upos[k][1..=len].to_vec(),
                    xpos: xpos[k][1..=len].to_vec(),
                    heads: (1..=len)
                        .map(|i| {
                            if trees[k][i] == 0 {
                                i - 1
                            } else {
                                trees[k][i] - 1
                            }
                        })
                        .collect(),
                    labels: (1..=len).map(|i| labels[k][i] as usize).collect(),
                })
                .collect())
        }
    }

    /// Write weights as f16 safetensors, atomically (a temporary file in the
    /// same folder, then renamed).
    pub(crate) fn save_f16(path: &Path, t: &HashMap<String, Tensor>) -> Result<()> {
        let half = t
            .iter()
            .map(|(k, v)| Ok((k.clone(), v.to_dtype(DType::F16)?)))
            .collect::<candle_core::Result<HashMap<_, _>>>()
            .map_err(crate::nn::cerr)?;
        save_raw(path, &half)
    }

    /// Write tensors as they are, atomically.
    pub(crate) fn save_raw(path: &Path, t: &HashMap<String, Tensor>) -> Result<()> {
        let tmp = path.with_extension("safetensors.tmp");
        candle_core::safetensors::save(t, &tmp)
            .map_err(|e| Error::Other(format!("{}: {e}", tmp.display())))?;
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(&tmp, std::fs::Permissions::from_mode(0o644))
                .map_err(|e| Error::io(&tmp, e))?;
        }
        std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
    }

    /// An [`Accurate`] model inside a [`crate::syntax::Pipeline`]: its
    /// (XPOS, UPOS) pairs and labels as the pipeline's tag classes and label
    /// indices (pairs and labels the perceptrons lack are appended to the
    /// pipeline's tables, which the accurate pipeline alone reads).
    pub struct Mapped {
        /// The model.
        pub model: Accurate,
        /// Tag class of `[xpos][upos]`.
        class: Vec<Vec<u16>>,
        /// Pipeline label index of each model label.
        label: Vec<u16>,
        /// Model (UPOS, XPOS) ids of each pipeline tag class, where the
        /// model has both tags.
        pair_of: Vec<Option<(usize, usize)>>,
        /// Model label id of each pipeline label, where the model has it.
        label_of: Vec<Option<usize>>,
    }

    impl Mapped {
        /// Load the model of `dir` and put it into `p`.
        pub fn attach(
            mut p: crate::syntax::Pipeline,
            dir: &Path,
        ) -> Result<crate::syntax::Pipeline> {
            let model = Accurate::load(dir)?;
            let c = model.config();
            let classes = &mut p.tagger.classes;
            let mut class = Vec::with_capacity(c.xpos.len());
            for x in &c.xpos {
                let mut row = Vec::with_capacity(c.upos.len());
                for u in &c.upos {
                    let at = match classes.iter().position(|(cx, cu)| cx == x && cu == u) {
                        Some(i) => i,
                        None => {
                            classes.push((x.clone(), u.clone()));
                            classes.len() - 1
                        }
                    };
                    row.push(
                        u16::try_from(at)
                            .map_err(|_| Error::Other("too many tag classes".into()))?,
                    );
                }
                class.push(row);
            }
            let labels = &mut p.parser.labels;
            let mut label = Vec::with_capacity(c.labels.len());
            for l in &c.labels {
                let at = match labels.iter().position(|pl| pl == l) {
                    Some(i) => i,
                    None => {
                        labels.push(l.clone());
                        labels.len() - 1
                    }
                };
                label.push(u16::try_from(at).map_err(|_| Error::Other("too many labels".into()))?);
            }
            let mut pair_of = vec![None; classes.len()];
            for (x, row) in class.iter().enumerate() {
                for (u, &c) in row.iter().enumerate() {
                    pair_of[c as usize] = Some((u, x));
                }
            }
            let mut label_of = vec![None; labels.len()];
            for (l, &pl) in label.iter().enumerate() {
                label_of[pl as usize] = Some(l);
            }
            p.accurate = Some(Mapped {
                model,
                class,
                label,
                pair_of,
                label_of,
            });
            Ok(p)
        }

        /// Whether the config asks for the fast pipeline's choices
        /// ([`AccurateConfig::fast_guide`]).
        pub fn wants_fast(&self) -> bool {
            !self.model.config().fast_guide.is_none()
        }

        /// Tag classes and parses of gold-tokenized sentences; `fast`, the
        /// fast pipeline's of the same sentences, guides the model where
        /// its config says so ([`Mapped::wants_fast`]).
        pub fn predict(
            &self,
            sents: &[Vec<&str>],
            fast: Option<&[(Vec<u16>, crate::syntax::parser::Parse)]>,
        ) -> Result<Vec<(Vec<u16>, crate::syntax::parser::Parse)>> {
            let guide = fast.filter(|_| self.wants_fast()).map(|f| Guide {
                heads: f.iter().map(|(_, p)| p.heads.clone()).collect(),
                tags: f
                    .iter()
                    .map(|(t, _)| {
                        t.iter()
                            .map(|&c| self.pair_of.get(c as usize).copied().flatten())
                            .collect()
                    })
                    .collect(),
                labels: f
                    .iter()
                    .map(|(_, p)| {
                        p.labels
                            .iter()
                            .map(|&l| self.label_of.get(l as usize).copied().flatten())
                            .collect()
                    })
                    .collect(),
            });
            Ok(self
                .model
                .analyze_guided(sents, guide.as_ref())?
                .into_iter()
                .map(|p| {
                    let tags = p
                        .xpos
                        .iter()
                        .zip(&p.upos)
                        .map(|(&x, &u)| self.class[x][u])
                        .collect();
                    let parse = crate::syntax::parser::Parse {
                        labels: p.labels.iter().map(|&l| self.label[l]).collect(),
                        heads: p.heads,
                    };
                    (tags, parse)
                })
                .collect())
        }

        /// Tag and parse every sentence of a document, filling its syntax layer.
        pub fn annotate(
            &self,
            doc: &mut crate::doc::Doc,
            fast: &crate::syntax::Pipeline,
        ) -> Result<()> {
            self.annotate_many(std::slice::from_mut(doc), fast)
        }

        /// [`Mapped::annotate`] for many documents at once: their sentences
        /// are batched together (sorted by length across documents, so a
        /// short document's sentences are not padded to its longest one).
        /// `fast` is the pipeline whose perceptrons give the guide.
        pub fn annotate_many(
            &self,
            docs: &mut [crate::doc::Doc],
            fast: &crate::syntax::Pipeline,
        ) -> Result<()> {
            let sents: Vec<Vec<&str>> = docs
                .iter()
                .flat_map(|doc| {
                    doc.sents.iter().map(move |&(a, b)| {
                        (a as usize..b as usize)
                            .map(|i| doc.token_text(i))
                            .collect()
                    })
                })
                .collect();
            let guide = self.wants_fast().then(|| fast.predict_fast(&sents));
            let mut pred = self.predict(&sents, guide.as_deref())?.into_iter();
            drop(sents);
            for doc in docs.iter_mut() {
                let n = doc.tokens.len();
                let mut syn = crate::doc::Syntax {
                    tags: Vec::with_capacity(n),
                    heads: Vec::with_capacity(n),
                    labels: Vec::with_capacity(n),
                };
                for &(a, _) in &doc.sents {
                    let (tags, p) = pred
                        .next()
                        .ok_or_else(|| Error::Other("accurate: a sentence went missing".into()))?;
                    syn.tags.extend(tags);
                    syn.heads.extend(p.heads.iter().map(|&h| a + h as u32));
                    syn.labels.extend(p.labels);
                }
                doc.syntax = Some(syn);
            }
            Ok(())
        }
    }
}
