//! The replay memory and its file in a run folder (resumed runs continue
//! from it), and the small file helpers the trainers share.

use crate::policy::ACTIONS;
use anyhow::{Context, Result};
use std::collections::VecDeque;

/// One stored step.
#[derive(Clone, Debug, PartialEq)]
pub struct Transition {
    pub mask: [bool; ACTIONS],
    pub latents: Vec<f32>,
    pub action: usize,
    pub reward: f32,
    pub next_mask: [bool; ACTIONS],
    pub next_latents: Vec<f32>,
    pub done: bool,
}

/// Writes a file whole or not at all (flushed, then renamed into place).
pub(crate) fn write_file(path: &std::path::Path, bytes: &[u8]) -> Result<()> {
    activetouch_training::run::durable::write_file(path, bytes)
}

pub(crate) fn read_json<T: serde::de::DeserializeOwned>(path: &std::path::Path) -> Result<T> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: not a valid state", path.display()))
}

/// The replay memory and the episode returns as safetensors (one row per
/// transition: masks, states, actions, rewards, next masks, next states,
/// done flags). Safetensors rather than burn's record store or a serde
/// format (bincode, MessagePack): the file is named columns of plain
/// arrays, so Python opens it with `safetensors.numpy.load_file` and
/// neither burn's record layout nor our struct's field order is part of
/// the format; the weights of the same run use the same container.
pub(crate) fn write_memory(
    path: &std::path::Path,
    memory: &VecDeque<Transition>,
    returns: &[f64],
) -> Result<()> {
    use safetensors::tensor::{Dtype, TensorView};
    let n = memory.len();
    let width = memory.front().map_or(0, |t| t.latents.len());
    let masks = |f: fn(&Transition) -> &[bool; ACTIONS]| -> Vec<u8> {
        memory
            .iter()
            .flat_map(|t| f(t).iter().map(|&m| m as u8))
            .collect()
    };
    let floats = |f: fn(&Transition) -> &[f32]| -> Vec<u8> {
        memory
            .iter()
            .flat_map(|t| f(t).iter().flat_map(|x| x.to_le_bytes()))
            .collect()
    };
    let columns: Vec<(&str, Dtype, Vec<usize>, Vec<u8>)> = vec![
        ("mask", Dtype::U8, vec![n, ACTIONS], masks(|t| &t.mask)),
        ("state", Dtype::F32, vec![n, width], floats(|t| &t.latents)),
        (
            "action",
            Dtype::I64,
            vec![n],
            memory
                .iter()
                .flat_map(|t| (t.action as i64).to_le_bytes())
                .collect(),
        ),
        (
            "reward",
            Dtype::F32,
            vec![n],
            memory.iter().flat_map(|t| t.reward.to_le_bytes()).collect(),
        ),
        (
            "next_mask",
            Dtype::U8,
            vec![n, ACTIONS],
            masks(|t| &t.next_mask),
        ),
        (
            "next_state",
            Dtype::F32,
            vec![n, width],
            floats(|t| &t.next_latents),
        ),
        (
            "done",
            Dtype::U8,
            vec![n],
            memory.iter().map(|t| t.done as u8).collect(),
        ),
        (
            "returns",
            Dtype::F64,
            vec![returns.len()],
            returns.iter().flat_map(|x| x.to_le_bytes()).collect(),
        ),
    ];
    let views = columns
        .iter()
        .map(|(name, dtype, shape, bytes)| {
            Ok((*name, TensorView::new(*dtype, shape.clone(), bytes)?))
        })
        .collect::<Result<Vec<_>, safetensors::SafeTensorError>>()
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    safetensors::serialize_to_file(views, None, path)
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))
}

/// Reads what [`write_memory`] wrote; a file whose columns do not have
/// the layout `write_memory` gives them (names, types, shapes, one row per
/// transition, actions below 50) is a clear error, never an out-of-bounds
/// read.
pub(crate) fn read_memory(path: &std::path::Path) -> Result<(VecDeque<Transition>, Vec<f64>)> {
    use safetensors::tensor::Dtype;
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let bad = |what: String| anyhow::anyhow!("{}: not a replay memory: {what}", path.display());
    let file = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| bad(e.to_string()))?;
    let column = |name: &str, dtype: Dtype, rank: usize| -> Result<(Vec<usize>, &[u8])> {
        let t = file.tensor(name).map_err(|e| bad(e.to_string()))?;
        if t.dtype() != dtype || t.shape().len() != rank {
            return Err(bad(format!(
                "column {name} is {:?} {:?}, expected {dtype:?} of rank {rank}",
                t.dtype(),
                t.shape()
            )));
        }
        Ok((t.shape().to_vec(), t.data()))
    };
    let f32s = |b: &[u8]| -> Vec<f32> {
        b.chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
            .collect()
    };
    let (shape, state) = column("state", Dtype::F32, 2)?;
    let (n, width) = (shape[0], shape[1]);
    let expect = |name: &str, got: &[usize], want: &[usize]| -> Result<()> {
        if got != want {
            return Err(bad(format!(
                "column {name} has shape {got:?}, expected {want:?} (one row per transition)"
            )));
        }
        Ok(())
    };
    let (s, next_state) = column("next_state", Dtype::F32, 2)?;
    expect("next_state", &s, &[n, width])?;
    let (s, mask) = column("mask", Dtype::U8, 2)?;
    expect("mask", &s, &[n, ACTIONS])?;
    let (s, next_mask) = column("next_mask", Dtype::U8, 2)?;
    expect("next_mask", &s, &[n, ACTIONS])?;
    let (s, action) = column("action", Dtype::I64, 1)?;
    expect("action", &s, &[n])?;
    let (s, reward) = column("reward", Dtype::F32, 1)?;
    expect("reward", &s, &[n])?;
    let (s, done) = column("done", Dtype::U8, 1)?;
    expect("done", &s, &[n])?;
    let (_, returns) = column("returns", Dtype::F64, 1)?;
    let (state, next_state, reward) = (f32s(state), f32s(next_state), f32s(reward));
    let actions: Vec<i64> = action
        .chunks_exact(8)
        .map(|c| i64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect();
    if let Some(a) = actions.iter().find(|&&a| !(0..ACTIONS as i64).contains(&a)) {
        return Err(bad(format!(
            "action {a} is not one of the {ACTIONS} actions"
        )));
    }
    let to_mask = |m: &[u8]| -> [bool; ACTIONS] { std::array::from_fn(|a| m[a] != 0) };
    let memory = (0..n)
        .map(|i| Transition {
            mask: to_mask(&mask[i * ACTIONS..]),
            latents: state[i * width..(i + 1) * width].to_vec(),
            action: actions[i] as usize,
            reward: reward[i],
            next_mask: to_mask(&next_mask[i * ACTIONS..]),
            next_latents: next_state[i * width..(i + 1) * width].to_vec(),
            done: done[i] != 0,
        })
        .collect();
    let returns = returns
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect();
    Ok((memory, returns))
}
