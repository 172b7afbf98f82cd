//! Weights, optimiser state and checkpoints on disk: safetensors with a
//! canonical header, so the same model gives the same bytes, and every load
//! names the file it failed on.

use anyhow::{Context, Result, bail};
use burn::store::{BurnpackStore, ModuleSnapshot, ModuleStore, SafetensorsStore};
use std::path::Path;

pub(crate) fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

pub(crate) fn sha256_file(path: &Path) -> Result<String> {
    use sha2::Digest;
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    Ok(hex(&sha2::Sha256::digest(&bytes)))
}

/// Saves `model` into `store` (the file at `path`).
pub(crate) fn save_with<M: ModuleSnapshot, S: ModuleStore>(
    model: &M,
    mut store: S,
    path: &Path,
) -> Result<()>
where
    S::Error: std::fmt::Debug,
{
    model
        .save_into(&mut store)
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e:?}", path.display()))
}

/// Loads `model`'s tensors from `store` (the file at `path`); a file
/// without this network's names and shapes (`what`) is refused.
pub(crate) fn load_with<M: ModuleSnapshot, S: ModuleStore>(
    mut model: M,
    mut store: S,
    path: &Path,
    what: &str,
) -> Result<M>
where
    S::Error: std::fmt::Debug,
{
    if !path.exists() {
        bail!("{}: no such checkpoint", path.display());
    }
    let result = model
        .load_from(&mut store)
        .map_err(|e| anyhow::anyhow!("{}: not a {what} checkpoint: {e:?}", path.display()))?;
    if !result.errors.is_empty() || !result.missing.is_empty() {
        bail!(
            "{}: not a {what} checkpoint: {} tensors missing, errors: {:?}",
            path.display(),
            result.missing.len(),
            result.errors
        );
    }
    Ok(model)
}

/// Saves a module's weights as safetensors at `path` (tensor names are the
/// module's field paths, e.g. `convs.0.weight`).
pub fn save_weights<M: ModuleSnapshot>(model: &M, path: &Path) -> Result<()> {
    save_with(
        model,
        SafetensorsStore::from_file(path).overwrite(true),
        path,
    )?;
    canonical_safetensors_header(path)
}

/// Rewrites a safetensors file's JSON header with its keys sorted (burn
/// writes the `__metadata__` table from a hash map, in a different order
/// each run): same weights, same bytes. The tensor data is untouched (its
/// offsets are relative to the end of the header).
pub(crate) fn canonical_safetensors_header(path: &Path) -> Result<()> {
    use std::collections::BTreeMap;
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let bad = || anyhow::anyhow!("{}: not a safetensors file", path.display());
    let n =
        u64::from_le_bytes(bytes.get(..8).ok_or_else(bad)?.try_into().expect("8 bytes")) as usize;
    let header = bytes.get(8..8 + n).ok_or_else(bad)?;
    let value: BTreeMap<String, serde_json::Value> =
        serde_json::from_slice(header).map_err(|_| bad())?;
    let sorted: BTreeMap<&String, serde_json::Value> = value
        .iter()
        .map(|(k, v)| {
            let v = match v.as_object() {
                Some(o) => serde_json::to_value(o.iter().collect::<BTreeMap<_, _>>())
                    .expect("a JSON object"),
                None => v.clone(),
            };
            (k, v)
        })
        .collect();
    let mut text = serde_json::to_vec(&sorted)?;
    // The format pads the header with spaces to a multiple of 8 bytes.
    while text.len() % 8 != 0 {
        text.push(b' ');
    }
    let mut out = Vec::with_capacity(bytes.len());
    out.extend_from_slice(&(text.len() as u64).to_le_bytes());
    out.extend_from_slice(&text);
    out.extend_from_slice(&bytes[8 + n..]);
    if out != bytes {
        std::fs::write(path, out).with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

/// Loads weights saved by [`save_weights`] into `model`; a file whose
/// tensors do not have the module's names and shapes is refused, naming
/// `what` the module is.
pub fn load_weights<M: ModuleSnapshot>(model: M, path: &Path, what: &str) -> Result<M> {
    load_with(model, SafetensorsStore::from_file(path), path, what)
}

/// Checkpoints keep the module in burnpack format, which keeps parameter
/// ids, so the optimizer state finds its parameters again on resume.
pub fn save_checkpoint_model<M: ModuleSnapshot>(model: &M, path: &Path) -> Result<()> {
    save_with(model, BurnpackStore::from_file(path).overwrite(true), path)
}

pub fn load_checkpoint_model<M: ModuleSnapshot>(model: M, path: &Path, what: &str) -> Result<M> {
    load_with(model, BurnpackStore::from_file(path), path, what)
}

/// Saves an optimizer's state (Adam's moments, by parameter id) at `path`.
pub fn save_optimizer(optimizer: &burn::optim::ModuleOptimizer, path: &Path) -> Result<()> {
    let bytes = optimizer
        .into_bytes()
        .map_err(|e| anyhow::anyhow!("cannot serialise the optimizer: {e:?}"))?;
    std::fs::write(path, &bytes[..]).with_context(|| format!("cannot write {}", path.display()))
}

/// Loads into `optimizer` the state [`save_optimizer`] wrote at `path`.
pub fn load_optimizer(
    optimizer: burn::optim::ModuleOptimizer,
    path: &Path,
) -> Result<burn::optim::ModuleOptimizer> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    optimizer
        .from_bytes(burn::tensor::Bytes::from_bytes_vec(bytes))
        .map_err(|e| anyhow::anyhow!("{}: bad optimizer state: {e:?}", path.display()))
}
