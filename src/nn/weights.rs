//! Model weights from safetensors files.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{Device, Tensor};

use crate::error::{Error, Result};

/// Every tensor of a safetensors file, as f32 (checkpoints may be f16/bf16).
pub fn load_f32(path: &Path, dev: &Device) -> Result<HashMap<String, Tensor>> {
    let bad = |e: candle_core::Error| Error::Other(format!("{}: {e}", path.display()));
    candle_core::safetensors::load(path, dev)
        .map_err(bad)?
        .into_iter()
        .map(|(k, t)| Ok((k, t.to_dtype(candle_core::DType::F32).map_err(bad)?)))
        .collect()
}
