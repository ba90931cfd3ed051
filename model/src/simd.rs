//! The fused CPU kernels compiled for the CPU's widest vector unit, chosen at run time: a
//! kernel is written once, as portable loops the compiler can vectorise (branch-free, free of
//! bounds checks), and [`widest`] runs it inlined into a function compiled with AVX-512 or with
//! AVX2 + FMA enabled where the CPU has them (else as it is), so that one binary runs on any
//! x86-64 and uses what each machine offers. Shared by the sine kernel (`sine::kernel`) and the
//! layer-norm kernels (`layer_norm::kernel`).

/// A kernel's body: its loops, inlined into each instruction set's copy.
pub(crate) trait Kernel {
    /// What the kernel returns.
    type Out;
    /// Runs the body. Implementations are `#[inline(always)]`, so that the body is compiled
    /// inside [`widest`]'s functions with their instruction sets enabled.
    fn run(self) -> Self::Out;
}

/// Runs `kernel` compiled for the widest instruction set this CPU has.
#[inline(always)]
pub(crate) fn widest<K: Kernel>(kernel: K) -> K::Out {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F, checked just above.
            return unsafe { avx512(kernel) };
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU has AVX2 and FMA, checked just above.
            return unsafe { avx2(kernel) };
        }
    }
    kernel.run()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn avx512<K: Kernel>(kernel: K) -> K::Out {
    kernel.run()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn avx2<K: Kernel>(kernel: K) -> K::Out {
    kernel.run()
}
