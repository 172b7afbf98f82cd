//! The touch sensor of activetouch, everything that does not need a
//! renderer: pinhole cameras, the touch signal computed from a sensor's
//! depth image (assets/paper.md §3), the touch's ground-truth local points
//! (back-projection), and the micrometre depth code the dataset stores
//! (`datasets/FORMAT.md`, stage `grasps`). The dataset reader derives touch
//! images and points with it; `activetouch-rendering` renders the depth.

pub mod camera;
pub mod depth_code;
pub mod touch;

pub use camera::{Camera, DepthImage};

/// Runs `f` compiled for AVX2 where the CPU has it (eight f32 lanes where
/// x86-64's baseline has four), else as built. What `f` computes must not
/// depend on the instruction set: Rust fuses no multiply-adds unless asked,
/// so loops of plain IEEE operations give the same bits either way
/// (`touch::tests` checks the shading).
#[inline(always)]
pub(crate) fn with_avx2<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        #[target_feature(enable = "avx2")]
        unsafe fn avx2<R>(f: impl FnOnce() -> R) -> R {
            f()
        }
        // SAFETY: the CPU has AVX2, checked just above.
        return unsafe { avx2(f) };
    }
    f()
}
pub use depth_code::TouchDepth;
