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
/// without this network's names and shapes (`what`), or with a weight that
/// is not finite, is refused.
pub(crate) fn load_with<M: ModuleSnapshot + burn::module::Module, S: ModuleStore>(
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
    let (bad, total) = super::non_finite_weights(&model);
    if bad > 0 {
        bail!(
            "{}: {bad} of the {what}'s {total} weights are not finite (NaN or infinite): the \
             file is damaged or the training that wrote it diverged; train again, or restore \
             the file",
            path.display()
        );
    }
    Ok(model)
}

/// The `__metadata__` key of a weights file that holds the SHA-256 (hex)
/// of its tensor data (the bytes after the header), recorded when the file
/// is written and compared when it is read.
pub const DATA_SHA256_KEY: &str = "activetouch.data_sha256";

/// The header's length and JSON of a safetensors file's bytes.
fn safetensors_header(
    bytes: &[u8],
    path: &Path,
) -> Result<(usize, std::collections::BTreeMap<String, serde_json::Value>)> {
    let bad = || anyhow::anyhow!("{}: not a safetensors file", path.display());
    let n =
        u64::from_le_bytes(bytes.get(..8).ok_or_else(bad)?.try_into().expect("8 bytes")) as usize;
    let header = bytes
        .get(8..8usize.checked_add(n).ok_or_else(bad)?)
        .ok_or_else(bad)?;
    Ok((n, serde_json::from_slice(header).map_err(|_| bad())?))
}

/// Checks a weights file's tensor data against the SHA-256 its header
/// records ([`DATA_SHA256_KEY`]); a file of an earlier version, which
/// records none, passes (its values are still checked when loaded).
pub fn check_weights_digest(path: &Path) -> Result<()> {
    use sha2::Digest;
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let (n, header) = safetensors_header(&bytes, path)?;
    let recorded = header
        .get("__metadata__")
        .and_then(|m| m.get(DATA_SHA256_KEY))
        .and_then(|v| v.as_str());
    let Some(recorded) = recorded else {
        return Ok(());
    };
    let actual = hex(&sha2::Sha256::digest(&bytes[8 + n..]));
    if actual != recorded {
        bail!(
            "{}: its weights' SHA-256 is {actual}, but the file records {recorded} from when it \
             was written: the file was changed or damaged since; train again, or restore it",
            path.display()
        );
    }
    Ok(())
}

/// Saves a module's weights as safetensors at `path` (tensor names are the
/// module's field paths, e.g. `convs.0.weight`), with the SHA-256 of the
/// tensor data in the header ([`DATA_SHA256_KEY`]); the file is written
/// beside itself, flushed and renamed ([`durable`](super::durable)), so a
/// kill leaves the old file or the new one.
pub fn save_weights<M: ModuleSnapshot>(model: &M, path: &Path) -> Result<()> {
    super::durable::replace_with(path, |tmp| {
        save_with(model, SafetensorsStore::from_file(tmp).overwrite(true), tmp)?;
        canonical_safetensors_header(tmp)
    })
}

/// Rewrites a safetensors file's JSON header with its keys sorted (burn
/// writes the `__metadata__` table from a hash map, in a different order
/// each run) and the SHA-256 of its tensor data added
/// ([`DATA_SHA256_KEY`]): same weights, same bytes. The tensor data is
/// untouched (its offsets are relative to the end of the header).
pub(crate) fn canonical_safetensors_header(path: &Path) -> Result<()> {
    use sha2::Digest;
    use std::collections::BTreeMap;
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let (n, mut value) = safetensors_header(&bytes, path)?;
    let digest = hex(&sha2::Sha256::digest(&bytes[8 + n..]));
    let metadata = value
        .entry("__metadata__".to_string())
        .or_insert_with(|| serde_json::json!({}));
    if let Some(m) = metadata.as_object_mut() {
        m.insert(DATA_SHA256_KEY.into(), serde_json::Value::String(digest));
    }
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
/// tensor data does not match the SHA-256 it records, whose tensors do not
/// have the module's names and shapes, or with a weight that is not
/// finite, is refused, naming the file and `what` the module is.
pub fn load_weights<M: ModuleSnapshot + burn::module::Module>(
    model: M,
    path: &Path,
    what: &str,
) -> Result<M> {
    if !path.exists() {
        bail!("{}: no such checkpoint", path.display());
    }
    check_weights_digest(path)?;
    load_with(model, SafetensorsStore::from_file(path), path, what)
}

/// Checkpoints keep the module in burnpack format, which keeps parameter
/// ids, so the optimizer state finds its parameters again on resume.
pub fn save_checkpoint_model<M: ModuleSnapshot>(model: &M, path: &Path) -> Result<()> {
    save_with(model, BurnpackStore::from_file(path).overwrite(true), path)
}

pub fn load_checkpoint_model<M: ModuleSnapshot + burn::module::Module>(
    model: M,
    path: &Path,
    what: &str,
) -> Result<M> {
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
