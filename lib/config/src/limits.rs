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

/// The most memory this process may use, and what sets it: the least of
/// this machine's physical memory ([`physical_memory`]), the process's
/// address-space limit (`ulimit -v`: the soft `Max address space` of
/// `/proc/self/limits`) and its cgroup's `memory.max` (cgroup v2, as
/// Slurm and Kubernetes set it); `None` where none can be read.
pub fn memory_limit() -> Option<(u64, &'static str)> {
    let mut limits: Vec<(u64, &'static str)> = Vec::new();
    if let Some(total) = physical_memory() {
        limits.push((total, "this machine's memory"));
    }
    if let Some(bytes) = std::fs::read_to_string("/proc/self/limits")
        .ok()
        .and_then(|text| address_space_limit(&text))
    {
        limits.push((bytes, "this process's address-space limit (ulimit -v)"));
    }
    if let Some(bytes) = std::fs::read_to_string("/sys/fs/cgroup/memory.max")
        .ok()
        .and_then(|text| text.trim().parse::<u64>().ok())
    {
        limits.push((bytes, "this process's cgroup memory limit (memory.max)"));
    }
    limits.into_iter().min_by_key(|&(bytes, _)| bytes)
}

/// The soft address-space limit (bytes) in the text of
/// `/proc/self/limits`; `None` when unlimited or absent.
fn address_space_limit(text: &str) -> Option<u64> {
    let line = text.lines().find(|l| l.starts_with("Max address space"))?;
    line["Max address space".len()..]
        .split_whitespace()
        .next()?
        .parse()
        .ok()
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_address_space_limit_is_read_from_proc_self_limits() {
        let limited = "Limit                     Soft Limit           Hard Limit           Units\n\
                       Max stack size            8388608              unlimited            bytes\n\
                       Max address space         8589934592           unlimited            bytes\n";
        assert_eq!(address_space_limit(limited), Some(8 << 30));
        let unlimited =
            "Max address space         unlimited            unlimited            bytes\n";
        assert_eq!(address_space_limit(unlimited), None);
        assert_eq!(address_space_limit(""), None);
        // This process's own limit, whatever it is, is at most the machine's.
        if let (Some((least, _)), Some(total)) = (memory_limit(), physical_memory()) {
            assert!(least <= total);
        }
    }
}
