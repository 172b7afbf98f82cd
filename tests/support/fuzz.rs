//! The fuzz loop of the robustness tests: byte flips and truncations in a
//! dataset's shards, each checked by `gen-dataset verify` and the reader.

use std::path::Path;
use std::process::Command;

use super::cli::gen_dataset;

/// A small deterministic generator for the fuzz loop (xorshift64*).
struct Fuzz(u64);
impl Fuzz {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n.max(1)
    }
}

/// How one damaged-shard run of `gen-dataset verify` ended.
#[derive(Debug, PartialEq)]
enum Ending {
    /// Exit 0 with "no problems" (the damage left the bytes valid).
    Clean,
    /// Exit 1 with its problems listed.
    Reported,
    /// Anything else: a signal (abort), a panic (101), a clean exit on a
    /// damaged file.
    Crash(String),
}

/// Byte flips and truncations in every stage's shards of `dataset`; each
/// damaged copy is checked by `gen-dataset verify` (a process, so an abort
/// is counted, not fatal) and read through the library's reader in this
/// process. Half the trials also rewrite the manifest's and sidecar's hash
/// to the damaged file's, so verify decodes every message of it. Returns
/// the crashes.
pub fn fuzz_dataset(dataset: &Path, trials: u64, seed: u64) -> (Vec<String>, usize) {
    let manifest_path = dataset.join("manifest.json");
    let manifest_text = std::fs::read_to_string(&manifest_path).unwrap();
    let manifest: serde_json::Value = serde_json::from_str(&manifest_text).unwrap();
    let mut shards: Vec<(String, u64, String)> = Vec::new();
    for (stage, entries) in manifest["stages"].as_object().unwrap() {
        for (k, e) in entries.as_array().unwrap().iter().enumerate() {
            shards.push((
                stage.clone(),
                k as u64,
                e["file"].as_str().unwrap().to_string(),
            ));
        }
    }
    let mut r = Fuzz(seed | 1);
    let mut crashes = Vec::new();
    let mut reported = 0;
    for trial in 0..trials {
        let (stage, k, file) = &shards[r.below(shards.len() as u64) as usize];
        let path = dataset.join(file);
        let sidecar_path = path.with_extension("json");
        let original = std::fs::read(&path).unwrap();
        let sidecar = std::fs::read(&sidecar_path).unwrap();
        let mut bytes = original.clone();
        let what = match r.below(6) {
            0 => {
                let at = r.below(bytes.len() as u64) as usize;
                bytes[at] ^= 1 << r.below(8);
                format!("bit flip at {at}")
            }
            1 => {
                let n = 1 + r.below(16);
                for _ in 0..n {
                    let at = r.below(bytes.len() as u64) as usize;
                    bytes[at] = r.next() as u8;
                }
                format!("{n} random bytes")
            }
            2 => {
                // The summary and footer: the indexes a reader trusts.
                let tail = bytes.len().min(4096);
                let at = bytes.len() - 1 - r.below(tail as u64) as usize;
                bytes[at] = r.next() as u8;
                format!("summary byte at {at}")
            }
            3 => {
                // The first chunks' headers (sizes, compression).
                let at = r.below(bytes.len().min(512) as u64) as usize;
                bytes[at] = r.next() as u8;
                format!("head byte at {at}")
            }
            4 => {
                let len = r.below(bytes.len() as u64) as usize;
                bytes.truncate(len);
                format!("truncated to {len}")
            }
            _ => {
                // 8 bytes set to large values: lengths and offsets.
                let at = r.below(bytes.len().saturating_sub(8) as u64) as usize;
                bytes[at..at + 8].copy_from_slice(&(r.next() >> r.below(40)).to_le_bytes());
                format!("u64 at {at}")
            }
        };
        if bytes == original {
            // A random byte equal to the one it replaced: nothing damaged.
            continue;
        }
        let consistent = trial % 2 == 1;
        std::fs::write(&path, &bytes).unwrap();
        if consistent {
            // As if the manifest had been merged from the damaged files.
            use sha2::Digest;
            let sha: String = sha2::Sha256::digest(&bytes)
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect();
            let mut m = manifest.clone();
            m["stages"][stage][*k as usize]["sha256"] = sha.into();
            m["stages"][stage][*k as usize]["bytes"] = bytes.len().into();
            std::fs::write(&manifest_path, serde_json::to_string(&m).unwrap()).unwrap();
            std::fs::write(
                &sidecar_path,
                serde_json::to_string(&m["stages"][stage][*k as usize]).unwrap(),
            )
            .unwrap();
        }
        let out = gen_dataset().arg("verify").arg(dataset).output().unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        let ending = match out.status.code() {
            Some(0) if stdout.contains("no problems") => Ending::Clean,
            Some(1) if stdout.contains("problems") => Ending::Reported,
            code => Ending::Crash(format!(
                "exit {code:?}: {}",
                String::from_utf8_lossy(&out.stderr)
            )),
        };
        // A clean verify of changed bytes is only possible when the hash was
        // rewritten and the damage left a valid file.
        let ending = match ending {
            Ending::Clean if !consistent => Ending::Crash("damaged file passed verify".into()),
            e => e,
        };
        // The library reader, as a trainer reads: errors, never panics.
        let read = std::panic::catch_unwind(|| {
            if let Ok(d) = activetouch_shards::Dataset::open(dataset) {
                for id in 0..d.manifest().identity.objects {
                    let _ = d.object(id);
                }
            }
        });
        if let (Ending::Crash(_), Some(keep)) = (&ending, std::env::var_os("ACTIVETOUCH_FUZZ_KEEP"))
        {
            // For debugging: the damaged dataset of the first crash.
            let keep = std::path::PathBuf::from(keep);
            if !keep.exists() {
                Command::new("cp")
                    .arg("-r")
                    .arg(dataset)
                    .arg(&keep)
                    .status()
                    .unwrap();
            }
        }
        match (&ending, read) {
            (Ending::Crash(why), _) => crashes.push(format!("trial {trial} {file} {what}: {why}")),
            (_, Err(_)) => {
                crashes.push(format!("trial {trial} {file} {what}: the reader panicked"))
            }
            (Ending::Reported, Ok(())) => reported += 1,
            _ => {}
        }
        std::fs::write(&path, &original).unwrap();
        std::fs::write(&sidecar_path, &sidecar).unwrap();
        std::fs::write(&manifest_path, &manifest_text).unwrap();
    }
    (crashes, reported)
}
