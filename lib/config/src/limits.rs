//! Upper bounds of the size and count fields, and the memory check.
//!
//! Every size field has a ceiling far above any value the paper or a
//! cluster run uses (each is 30–1,000× the paper's largest), set so that a
//! value a user can type (1e12, a typo with three extra zeros) is refused
//! at load with its range instead of overflowing an allocation, aborting
//! the process or running for days. Where a config's memory follows from
//! several fields at once (a network's width × depth × batch), the config
//! also estimates the bytes its largest buffers need and refuses the
//! config, with the figure, when they exceed this machine's memory
//! ([`Checks::fits_in_memory`](crate::Checks::fits_in_memory)). The
//! estimates count only what a run must hold at once (a lower bound), so
//! a config refused by them could not have run here.

/// Points of one sampled or stored cloud (a ground-truth cloud, a
/// training or evaluation sampling): the paper's largest is 30,000.
pub const MAX_POINTS: usize = 1_000_000;

/// Width of a hidden layer (the paper's widest grid value: 400; the
/// FoldingNet decoder's 512).
pub const MAX_WIDTH: usize = 65_536;

/// Layers of a network (the paper's deepest GCN: 15).
pub const MAX_LAYERS: usize = 1_000;

/// Examples in one batch (the paper's largest: 256).
pub const MAX_BATCH: usize = 65_536;

/// Repeated evaluation samplings (the paper: 3).
pub const MAX_SAMPLINGS: usize = 100;

/// Objects in a dataset (the paper: 26,100): a manifest, the split table
/// and the shard plan hold a few bytes per object before any is made.
pub const MAX_OBJECTS: u64 = 10_000_000;

/// Replay-memory transitions (the appendix's largest: 300,000).
pub const MAX_MEMORY: usize = 100_000_000;

/// Bytes of physical memory on this machine (Linux: `MemTotal` of
/// `/proc/meminfo`); `None` where it cannot be read, and then only the
/// fixed ceilings apply.
pub fn physical_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// `bytes` as GiB for messages ("12.5 GiB", "3.1e+09 GiB").
pub fn gib(bytes: f64) -> String {
    let g = bytes / (1u64 << 30) as f64;
    if g < 1e6 {
        format!("{g:.1} GiB")
    } else {
        format!("{g:.1e} GiB")
    }
}
