//! Every `unsafe` of unrealnet: run-time CPU dispatch and one intrinsic.
//!
//! The hot loops of the crate (fusion, traversability, the PointNet, the
//! simulator's projection) are written once, as plain Rust functions marked
//! `#[inline(always)]`, and run through one of the functions here, which
//! call them inside a function compiled for a wider vector unit when the
//! CPU has it (checked at run time, so one binary runs on any x86-64), and
//! as they are otherwise.
//!
//! **A kernel is a type implementing [`Kernel`] or [`FmaKernel`] whose
//! `run` is `#[inline(always)]`, never a closure or fn item.** A closure's
//! body (and a fn item's `FnOnce::call_once` shim, into which the item gets
//! inlined) is a function of its own without the wider unit's features;
//! LLVM inlines it into the dispatching function only when its cost model
//! agrees, and for a hot loop it does not: the loop then runs on the
//! baseline unit, with `mul_add` a call to the C library's `fmaf` per value
//! (the PointNet took 66 ms instead of 0.3 ms at 68k points). A trait
//! method called directly is always inlined when `#[inline(always)]`, so it
//! is compiled with the dispatcher's features. No test can see the
//! difference in results; `unrealnet bench` and `cargo bench --bench core`
//! see it in time, and `objdump -d` in the absence of `call fmaf`. The result is the same on every path: enabling a
//! target feature changes the instructions LLVM may pick, not the floating-
//! point operations (no fusing of multiply and add unless the code asks for
//! `mul_add`).
//!
//! The rest of the workspace denies or forbids `unsafe_code`.

/// A hot loop, run by [`with_avx512f`]. Implement `run` with
/// `#[inline(always)]` (see the module's note).
pub trait Kernel {
    /// What the loop returns.
    type Output;
    /// The loop.
    fn run(self) -> Self::Output;
}

/// A hot loop with a fused and a plain variant, run by [`with_fma`].
/// Implement `run` with `#[inline(always)]`; `FMA` says whether it may call
/// `mul_add` (one instruction with FMA, a slow library call without).
pub trait FmaKernel {
    /// What the loop returns.
    type Output;
    /// The loop.
    fn run<const FMA: bool>(self) -> Self::Output;
}

/// Runs `kernel`, compiled for AVX-512F where the CPU has it, else for AVX2
/// where it has that, else as it is.
#[inline(always)]
pub fn with_avx512f<K: Kernel>(kernel: K) -> K::Output {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the only requirement of calling a function compiled
            // with `target_feature(enable = "avx512f")` is that the CPU has
            // AVX-512F, which was just checked.
            return unsafe { avx512f(kernel) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU was just checked to have AVX2.
            return unsafe { avx2(kernel) };
        }
    }
    kernel.run()
}

/// Runs `kernel.run::<true>()` compiled for AVX-512F + FMA or AVX2 + FMA
/// where the CPU has one of them (the widest), `kernel.run::<false>()`
/// otherwise.
#[inline(always)]
pub fn with_fma<K: FmaKernel>(kernel: K) -> K::Output {
    #[cfg(target_arch = "x86_64")]
    {
        let fma = std::arch::is_x86_feature_detected!("fma");
        if fma && std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU was just checked to have AVX-512F and FMA.
            return unsafe { avx512f_fma(kernel) };
        }
        if fma && std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU was just checked to have AVX2 and FMA.
            return unsafe { avx2_fma(kernel) };
        }
    }
    kernel.run::<false>()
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
fn avx512f<K: Kernel>(k: K) -> K::Output {
    k.run()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn avx2<K: Kernel>(k: K) -> K::Output {
    k.run()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
fn avx512f_fma<K: FmaKernel>(k: K) -> K::Output {
    k.run::<true>()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn avx2_fma<K: FmaKernel>(k: K) -> K::Output {
    k.run::<true>()
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Double(i32);

    impl Kernel for Double {
        type Output = i32;
        #[inline(always)]
        fn run(self) -> i32 {
            2 * self.0
        }
    }

    struct Affine(f32);

    impl FmaKernel for Affine {
        type Output = f32;
        #[inline(always)]
        fn run<const FMA: bool>(self) -> f32 {
            if FMA {
                self.0.mul_add(2.0, 1.0)
            } else {
                self.0 * 2.0 + 1.0
            }
        }
    }

    #[test]
    fn every_path_returns_what_the_kernel_returns() {
        assert_eq!(with_avx512f(Double(2)), 4);
        assert_eq!(with_fma(Affine(1.5)), 4.0);
        prefetch(&[1u8, 2, 3], 10);
    }
}
