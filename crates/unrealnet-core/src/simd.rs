//! Every `unsafe` of unrealnet: run-time CPU dispatch and one intrinsic.
//!
//! The hot loops of the crate (fusion, traversability, features, the
//! simulator's projection) are written once, as plain Rust marked
//! `#[inline(always)]`, and run through one of the functions here, which
//! call them inside a function compiled for a wider vector unit when the
//! CPU has it (checked at run time, so one binary runs on any x86-64), and
//! as they are otherwise. The result is the same on every path: enabling a
//! target feature changes the instructions LLVM may pick, not the floating-
//! point operations (no fusing of multiply and add unless the code asks for
//! `mul_add`).
//!
//! The rest of the workspace denies or forbids `unsafe_code`.

/// Runs `f`, compiled for AVX-512F where the CPU has it.
#[inline(always)]
pub fn with_avx512f<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the only requirement of calling a function compiled
            // with `target_feature(enable = "avx512f")` is that the CPU has
            // AVX-512F, which was just checked.
            return unsafe { avx512f(f) };
        }
    }
    f()
}

/// Runs `fused(arg)` compiled for AVX-512F + FMA or AVX2 + FMA where the CPU
/// has one of them (the widest), `plain(arg)` otherwise. `fused` is the
/// variant that calls `mul_add`, which is one instruction with FMA and a
/// slow library call without it.
#[inline(always)]
pub fn with_fma<A, R>(arg: A, fused: impl FnOnce(A) -> R, plain: impl FnOnce(A) -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        let fma = std::arch::is_x86_feature_detected!("fma");
        if fma && std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU was just checked to have AVX-512F and FMA.
            return unsafe { avx512f_fma(|| fused(arg)) };
        }
        if fma && std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU was just checked to have AVX2 and FMA.
            return unsafe { avx2_fma(|| fused(arg)) };
        }
    }
    let _ = fused;
    plain(arg)
}

/// Asks the CPU to bring the cache line of `base[index]` into all cache
/// levels; an index past the end is allowed and does nothing harmful.
#[inline(always)]
pub fn prefetch<T>(base: &[T], index: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        // SAFETY: SSE is part of the x86_64 baseline, and a prefetch neither
        // reads into the program nor faults, so an address past the end
        // (formed with `wrapping_add`, never dereferenced) is harmless.
        unsafe { _mm_prefetch::<_MM_HINT_T0>(base.as_ptr().wrapping_add(index).cast()) };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (base, index);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn avx512f<R>(f: impl FnOnce() -> R) -> R {
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
fn avx512f_fma<R>(f: impl FnOnce() -> R) -> R {
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn avx2_fma<R>(f: impl FnOnce() -> R) -> R {
    f()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_path_returns_what_the_closure_returns() {
        assert_eq!(with_avx512f(|| 2 + 2), 4);
        assert_eq!(
            with_fma(1.5f32, |x| x.mul_add(2.0, 1.0), |x| x * 2.0 + 1.0),
            4.0
        );
        prefetch(&[1u8, 2, 3], 10);
    }
}
