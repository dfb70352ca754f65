//! Process-level libtorch settings that every lpnav process makes
//! explicitly rather than inheriting libtorch's defaults.
//!
//! ```
//! lpnav_model::runtime::enable_flush_to_zero();
//! lpnav_model::runtime::set_threads(1).unwrap();
//! assert_eq!(tch::get_num_threads(), 1);
//! ```
use crate::error::ModelError;

/// Sets libtorch's intra-op thread count and checks that it took.
///
/// libtorch's default is one thread per core, which on a shared 2-core
/// machine next to MuJoCo actors oversubscribes the cores (the baseline saw
/// a 2-thread update slow ~5x with one core busy). Every process therefore
/// says how many threads it wants. Under OpenMP the setting is recorded
/// globally and applied to each thread on its first parallel region, so
/// call it once at start-up, before the first tensor operation.
pub fn set_threads(threads: usize) -> Result<(), ModelError> {
    if threads == 0 {
        return Err(ModelError::Config("thread count must be at least 1".into()));
    }
    let requested = i32::try_from(threads).map_err(|_| ModelError::Config(format!("{threads} threads")))?;
    tch::set_num_threads(requested);
    let actual = tch::get_num_threads();
    if actual != requested {
        return Err(ModelError::Threads { requested: threads, actual: actual.max(0) as usize });
    }
    Ok(())
}

/// Makes the CPU flush denormal results to zero (FTZ) and treat denormal
/// inputs as zero (DAZ) on the calling thread; returns whether the platform
/// supports it (x86-64 MXCSR, aarch64 FPCR.FZ).
///
/// Why: PPO's probability ratios `exp(logp_new - logp_old)`, Adam's
/// second moments and ELU's `exp` tails produce values below f32's
/// normal range (~1.2e-38). x86 handles such denormals in microcode, up to
/// ~100x slower per operation; the baseline saw an update whose ratios
/// underflowed run 3.4x slower. Values that small carry no information for
/// training, so flushing them is harmless.
///
/// The flags live in a per-thread register. Linux copies the register into
/// every thread created afterwards, so call this first thing in `main`
/// (before libtorch starts its OpenMP or autograd threads) and all of
/// libtorch's worker threads inherit it. Rust code on this thread is
/// affected too: denormal arithmetic rounds to zero from then on.
pub fn enable_flush_to_zero() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        // MXCSR bit 15 = FTZ, bit 6 = DAZ.
        const FLUSH_TO_ZERO: u32 = 1 << 15;
        const DENORMALS_ARE_ZERO: u32 = 1 << 6;
        let mut csr: u32 = 0;
        // SAFETY: stmxcsr/ldmxcsr only read/write the SSE control register
        // through a pointer to a live local u32.
        unsafe {
            std::arch::asm!("stmxcsr [{}]", in(reg) &mut csr as *mut u32, options(nostack, preserves_flags));
            csr |= FLUSH_TO_ZERO | DENORMALS_ARE_ZERO;
            std::arch::asm!("ldmxcsr [{}]", in(reg) &csr as *const u32, options(nostack, preserves_flags));
        }
        true
    }
    #[cfg(target_arch = "aarch64")]
    {
        // FPCR bit 24 = FZ (flush inputs and results).
        // SAFETY: reads and writes the floating-point control register only.
        unsafe {
            let mut fpcr: u64;
            std::arch::asm!("mrs {}, fpcr", out(reg) fpcr, options(nomem, nostack, preserves_flags));
            fpcr |= 1 << 24;
            std::arch::asm!("msr fpcr, {}", in(reg) fpcr, options(nomem, nostack, preserves_flags));
        }
        true
    }
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    {
        false
    }
}

/// Whether flush-to-zero is on for the calling thread.
pub fn flush_to_zero_enabled() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        let mut csr: u32 = 0;
        // SAFETY: see `enable_flush_to_zero`.
        unsafe {
            std::arch::asm!("stmxcsr [{}]", in(reg) &mut csr as *mut u32, options(nostack, preserves_flags));
        }
        csr & (1 << 15) != 0 && csr & (1 << 6) != 0
    }
    #[cfg(target_arch = "aarch64")]
    {
        let fpcr: u64;
        // SAFETY: reads the floating-point control register only.
        unsafe {
            std::arch::asm!("mrs {}, fpcr", out(reg) fpcr, options(nomem, nostack, preserves_flags));
        }
        fpcr & (1 << 24) != 0
    }
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    {
        false
    }
}
