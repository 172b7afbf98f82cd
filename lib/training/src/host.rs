//! Helpers of the host (CPU) operations of training: loops compiled for
//! the vector units the CPU has, and buffers written without being zeroed
//! first.
//!
//! The crate is built for the baseline x86-64 (SSE2), so that its
//! binaries run on any x86-64 machine. Adam's loops and the batch norm's
//! forward are functions defined with [`vectorised!`](crate::vectorised),
//! which compiles them a second time for AVX2 and picks that copy at run
//! time where the CPU has it (the batch norm's masked loops are written
//! out in AVX2 intrinsics beside their portable versions, `norm.rs`).
//! Rust does not contract `a·b + c` into a fused multiply-add, so both
//! copies compute the same digits; only the width of the vectors differs.

use std::mem::MaybeUninit;

use rayon::prelude::*;

/// Keeps the memory this process frees for its next allocations instead
/// of handing it back to the kernel (mimalloc's purge delay set to
/// "never"), for processes whose allocator is mimalloc (the tools, the
/// benches). A training step frees and allocates the same buffers of
/// megabytes every step (activations, gradients, the fully connected
/// layers' products); returned to the kernel after each step, they came
/// back as page faults on zeroed pages (a touch CNN bench: 9,431 faults,
/// 521 with this; a T_G bench's CPU time 3,075 → 2,645 ms, its wall time
/// within the noise). The process keeps its peak memory, which every
/// step reaches anyway.
/// Without effect where mimalloc is not the global allocator.
pub fn keep_freed_memory() {
    // `mi_option_purge_delay` (the 16th option of mimalloc 2 and 3's
    // `mi_option_e`; the Rust bindings do not name it): −1 = never purge.
    const PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;
    // SAFETY: setting an option is thread-safe and takes any value.
    unsafe { libmimalloc_sys::mi_option_set(PURGE_DELAY, -1) };
}

/// Whether the CPU has AVX2 and FMA (checked once).
pub fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        static HAS: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
        *HAS.get_or_init(|| {
            std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
        })
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Defines a function whose body is compiled twice, for the baseline and
/// for AVX2, the copy chosen at run time by [`has_avx2`]:
///
/// ```ignore
/// vectorised! {
///     /// Doc comment.
///     fn scale(values: &mut [f32], by: f32) {
///         values.iter_mut().for_each(|v| *v *= by);
///     }
/// }
/// ```
///
/// Keep the body a plain loop over slices (its closures are inlined into
/// the AVX2 copy).
#[macro_export]
macro_rules! vectorised {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            fn body($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            if $crate::host::has_avx2() {
                #[target_feature(enable = "avx2,fma")]
                fn wide($($arg: $ty),*) $(-> $ret)? {
                    body($($arg),*)
                }
                // SAFETY: the CPU has AVX2 and FMA (checked above).
                return unsafe { wide($($arg),*) };
            }
            body($($arg),*)
        }
    };
}

/// `len` values written chunk by chunk (`chunk` values each, the last
/// shorter), in parallel, by `fill(first element, chunk)`, without
/// zeroing the buffer first. `fill` must write every element of its
/// chunk.
pub fn written(
    len: usize,
    chunk: usize,
    fill: impl Fn(usize, &mut [MaybeUninit<f32>]) + Sync,
) -> Vec<f32> {
    let chunk = chunk.max(1);
    let mut out = Vec::with_capacity(len);
    out.spare_capacity_mut()[..len]
        .par_chunks_mut(chunk)
        .enumerate()
        .for_each(|(c, values)| fill(c * chunk, values));
    // SAFETY: `fill` initialised all `len` elements.
    unsafe { out.set_len(len) };
    out
}

/// `Σ values` in f64, in 8 lanes (value `i` into lane `i mod 8`, the lanes
/// added in order at the end): a fixed order whatever the thread count,
/// and independent additions the CPU overlaps, where one running f64 sum
/// waits on every addition before the next.
pub fn sum_f64(values: &[f32]) -> f64 {
    let mut lanes = [0.0f64; 8];
    let whole = values.chunks_exact(8);
    let rest = whole.remainder();
    for chunk in whole {
        for (lane, &v) in lanes.iter_mut().zip(chunk) {
            *lane += v as f64;
        }
    }
    for (lane, &v) in lanes.iter_mut().zip(rest) {
        *lane += v as f64;
    }
    lanes.iter().sum()
}

/// `value` if `keep`, else +0.0, without a branch (what
/// `if keep { value } else { 0.0 }` computes, in a form the compiler
/// keeps in vector registers).
#[inline(always)]
pub fn select(keep: bool, value: f32) -> f32 {
    f32::from_bits(value.to_bits() & (keep as u32).wrapping_neg())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn select_is_the_branch() {
        for v in [1.5f32, -2.0, 0.0, -0.0, f32::INFINITY, f32::MIN_POSITIVE] {
            for keep in [true, false] {
                let branch = if keep { v } else { 0.0 };
                assert_eq!(select(keep, v).to_bits(), branch.to_bits());
            }
        }
    }

    #[test]
    fn lane_sums_equal_the_exact_sum() {
        // Integers: every order gives the exact sum.
        let v: Vec<f32> = (0..1003).map(|i| (i % 17) as f32 - 8.0).collect();
        let exact: i64 = (0..1003).map(|i| (i % 17) as i64 - 8).sum();
        assert_eq!(sum_f64(&v), exact as f64);
        assert_eq!(sum_f64(&[]), 0.0);
        assert_eq!(sum_f64(&[2.5]), 2.5);
    }

    #[test]
    fn written_fills_every_chunk() {
        let v = written(1000, 64, |first, out| {
            for (i, o) in out.iter_mut().enumerate() {
                o.write((first + i) as f32);
            }
        });
        assert_eq!(v, (0..1000).map(|i| i as f32).collect::<Vec<_>>());
        assert!(written(0, 64, |_, _| {}).is_empty());
    }

    crate::vectorised! {
        fn transform(x: &[f32]) -> Vec<f32> {
            x.iter().map(|&v| (v * 1.3 + 0.2).max(0.0).sqrt()).collect()
        }
    }

    #[test]
    fn vectorised_computes_the_same_digits() {
        let x: Vec<f32> = (0..1003).map(|i| (i as f32 * 0.37).sin()).collect();
        let plain: Vec<f32> = x.iter().map(|&v| (v * 1.3 + 0.2).max(0.0).sqrt()).collect();
        assert!(
            plain
                .iter()
                .zip(&transform(&x))
                .all(|(a, b)| a.to_bits() == b.to_bits())
        );
    }
}
