//! Model folders in Hugging Face's layout: `config.json`,
//! `model.safetensors`, and a tokenizer (`tokenizer.json`, or GPT-2's
//! `vocab.json` + `merges.txt`). Writes are atomic (temp file + rename).

use std::collections::HashMap;
use std::path::Path;

use candle_core::{Device, Tensor};

use crate::error::{Error, Result};
use crate::lm::gpt2::{Config, Gpt2};
use crate::lm::tokenizer::Bpe;
use crate::nn::weights::load_f32;

/// Write a GPT-2 `config.json` that both corplex and `transformers` read.
pub fn write_config(path: &Path, c: &Config) -> Result<()> {
    let v = serde_json::json!({
        "architectures": ["GPT2LMHeadModel"],
        "model_type": "gpt2",
        "vocab_size": c.vocab_size,
        "n_positions": c.n_positions,
        "n_ctx": c.n_positions,
        "n_embd": c.n_embd,
        "n_layer": c.n_layer,
        "n_head": c.n_head,
        "n_inner": c.n_inner,
        "layer_norm_epsilon": c.layer_norm_epsilon,
        "activation_function": "gelu_new",
        "resid_pdrop": 0.0,
        "embd_pdrop": 0.0,
        "attn_pdrop": 0.0,
        "tie_word_embeddings": true,
    });
    crate::io::write_json(path, &v)
}

/// Write named tensors as safetensors, atomically.
pub fn write_weights(path: &Path, w: &HashMap<String, Tensor>) -> Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let tmp = tempfile::Builder::new()
        .prefix(".weights-")
        .tempfile_in(dir)
        .map_err(|e| Error::io(dir, e))?;
    candle_core::safetensors::save(w, tmp.path())
        .map_err(|e| Error::Other(format!("{}: {e}", path.display())))?;
    tmp.as_file().sync_all().map_err(|e| Error::io(path, e))?;
    tmp.persist(path).map_err(|e| Error::io(path, e.error))?;
    Ok(())
}

/// The tokenizer of a model folder.
pub fn load_tokenizer(dir: &Path) -> Result<Bpe> {
    let tj = dir.join("tokenizer.json");
    if tj.exists() {
        return Bpe::load(&tj);
    }
    let (v, m) = (dir.join("vocab.json"), dir.join("merges.txt"));
    if v.exists() && m.exists() {
        return Bpe::load_vocab_merges(&v, &m);
    }
    Err(Error::Usage(format!(
        "{}: no tokenizer (tokenizer.json, or vocab.json + merges.txt)",
        dir.display()
    )))
}

/// Read `config.json`.
pub fn load_config(dir: &Path) -> Result<Config> {
    let p = dir.join("config.json");
    let s = std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
    let bad = |e: serde_json::Error| {
        Error::input(
            crate::error::Location::file(&p).at_line(e.line() as u64),
            format!("not a GPT-2 config: {e}"),
        )
    };
    let mut v: serde_json::Value = serde_json::from_str(&s).map_err(bad)?;
    if let Some(o) = v.as_object_mut() {
        if !o.contains_key("n_positions") {
            if let Some(n) = o.get("n_ctx").cloned() {
                o.insert("n_positions".into(), n);
            }
        }
    }
    let c: Config = serde_json::from_value(v).map_err(bad)?;
    if let Some((field, why)) = c.problem() {
        return Err(Error::input(
            crate::error::Location::file(&p).with_field(Some(field)),
            format!("not a usable GPT-2 config: {field} {why}"),
        ));
    }
    Ok(c)
}

/// Tokenizer, config and raw tensors of a Hugging Face GPT-2 folder.
pub fn load_hf(dir: &Path, dev: &Device) -> Result<(Bpe, Config, HashMap<String, Tensor>)> {
    let config = load_config(dir)?;
    let tok = load_tokenizer(dir)?;
    let wp = dir.join("model.safetensors");
    if !wp.exists() {
        return Err(Error::Usage(format!(
            "{}: no model.safetensors (download e.g. `gpt2` from Hugging Face into this folder yourself; corplex fetches nothing)",
            dir.display()
        )));
    }
    Ok((tok, config, load_f32(&wp, dev)?))
}

/// A model ready to generate.
pub fn load_model(dir: &Path, dev: &Device) -> Result<(Bpe, Gpt2)> {
    let (tok, config, w) = load_hf(dir, dev)?;
    if tok.vocab_size() > config.vocab_size {
        return Err(Error::Usage(format!(
            "{}: the tokenizer has {} tokens (with <|sos|> <|eos|> <|pad|>) but the model only {}; fine-tune it first (`corplex train --init {}`)",
            dir.display(),
            tok.vocab_size(),
            config.vocab_size,
            dir.display()
        )));
    }
    let m = Gpt2::from_tensors(config, &w)
        .map_err(|e| Error::Other(format!("{}: {e}", dir.display())))?;
    Ok((tok, m))
}
