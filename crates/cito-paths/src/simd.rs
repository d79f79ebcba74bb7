//! The vector width of the hot loops, chosen once per process at run time.
//!
//! The build targets x86-64-v3 (AVX2 + FMA, 4 lanes of `f64`, 16 vector registers).
//! Each hot loop — the normal generator, the 2-D closed-loop kernel, the limit
//! cycle's block functions, the quadratic target's value and linearisation, the
//! statistics' sums (weighted ones too), the weighted sampler's linear weights and
//! resampling slots — is compiled twice, as written and once more with AVX-512
//! enabled ([`multiversion!`](crate::multiversion)); on a CPU with AVX-512 (F, VL, DQ,
//! BW) the second copy runs: 8 lanes and 32 registers.
//!
//! **The bits do not depend on the choice.** Both copies are the same Rust code, and
//! the code asks for every fused multiply-add it uses (`mul_add`), sums in a fixed
//! order of its own (16 accumulator lanes, whatever the vector width) and never lets
//! the compiler reassociate; vectorising a loop over independent lanes 4 or 8 at a
//! time then computes the same value for every lane. The tests `vector_width.rs`
//! (the workspace's, and those of `cito-paths` and `cito-model`) run the loops and
//! whole `cito run`s both ways and compare the bits; `CITO_SIMD=avx2
//! scripts/check-bytes.sh` compares every output against the default.
//!
//! `CITO_SIMD` (read once, at the first hot loop): unset or `auto` picks AVX-512
//! where the CPU has it, `avx2` keeps the x86-64-v3 copies (to compare, or to measure
//! the narrow path on a wide machine), `avx512` asks for the wide copies and is an
//! error on a CPU without them ([`check_env`], which the `cito` binary calls first).
//! Under valgrind (which emulates no AVX-512) the x86-64-v3 copies run, so
//! `scripts/instructions.sh` counts those.

use std::sync::atomic::{AtomicU8, Ordering};

/// The environment variable that overrides the choice.
pub const ENV: &str = "CITO_SIMD";

const UNKNOWN: u8 = 0;
const NARROW: u8 = 1;
const WIDE: u8 = 2;

static CHOICE: AtomicU8 = AtomicU8::new(UNKNOWN);

/// Whether this CPU has the AVX-512 subsets the wide copies are compiled for.
pub fn cpu_has_avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512vl")
            && std::arch::is_x86_feature_detected!("avx512dq")
            && std::arch::is_x86_feature_detected!("avx512bw")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The choice `CITO_SIMD = value` asks for on this CPU: `Ok(true)` for the wide
/// copies, or an error naming the variable and its value.
pub fn parse_choice(value: Option<&str>) -> Result<bool, String> {
    match value.map(str::trim) {
        None | Some("") | Some("auto") => Ok(cpu_has_avx512()),
        Some("avx2") => Ok(false),
        Some("avx512") if cpu_has_avx512() => Ok(true),
        Some("avx512") => Err(format!(
            "{ENV}=avx512, but this CPU lacks AVX-512 (F, VL, DQ, BW); unset {ENV} or set it to auto or avx2"
        )),
        Some(other) => Err(format!(
            "{ENV}={other:?} is not a vector width: use auto (the default), avx2 or avx512"
        )),
    }
}

/// Checks `CITO_SIMD` (for a front end, before any work): a clear error for a value
/// that is not `auto`, `avx2` or `avx512`, or for `avx512` on a CPU without it.
pub fn check_env() -> Result<(), String> {
    let value = std::env::var(ENV).ok();
    parse_choice(value.as_deref()).map(|_| ())
}

/// Whether the hot loops take their AVX-512 copies (decided at the first call; an
/// invalid `CITO_SIMD` counts as `avx2` here — [`check_env`] reports it).
#[inline]
pub fn wide() -> bool {
    match CHOICE.load(Ordering::Relaxed) {
        NARROW => false,
        WIDE => true,
        _ => decide(),
    }
}

#[cold]
fn decide() -> bool {
    let value = std::env::var(ENV).ok();
    let wide = parse_choice(value.as_deref()).unwrap_or(false);
    CHOICE.store(if wide { WIDE } else { NARROW }, Ordering::Relaxed);
    wide
}

/// Sets the choice for the rest of the process, for tests that run a computation
/// both ways and compare the bits. `wide = true` on a CPU without AVX-512 is
/// refused (returns `false`, the choice unchanged): the wide copies would fault.
pub fn force_wide(wide: bool) -> bool {
    if wide && !cpu_has_avx512() {
        return false;
    }
    CHOICE.store(if wide { WIDE } else { NARROW }, Ordering::Relaxed);
    true
}

/// Defines a function whose body is compiled twice: as written (for the build's
/// x86-64-v3 target) and with AVX-512 enabled; each call takes the wide copy when
/// [`wide`] says so. The body is the same code, so the result is the same bits.
///
/// For free functions with plain `name: Type` arguments and optionally const
/// generics (`fn f<const A: bool>(…)`) or type parameters with one bound each
/// (`fn f<T: Trait>(…)`), not both. The function's attributes stay on the
/// dispatching function, into which the x86-64-v3 copy is inlined (so that path
/// costs what the function cost before: one load and branch more per call); the
/// AVX-512 copy is a function of its own.
#[macro_export]
macro_rules! multiversion {
    // The two copies and the dispatch, for both forms below: `[$decl]` is the generic
    // parameter list as declared (or nothing), `[$turbofish]` the same names as
    // generic arguments (or nothing), `[$ret]` the return type with its arrow.
    (@copies [$($meta:meta)*] $vis:vis $name:ident [$($decl:tt)*] [$($turbofish:tt)*]
        ($($arg:ident : $ty:ty),*) [$($ret:tt)*] $body:block
    ) => {
        $(#[$meta])*
        #[allow(unsafe_code, clippy::too_many_arguments)]
        $vis fn $name $($decl)* ($($arg: $ty),*) $($ret)* {
            // The AVX-512 copy is a function of its own, its arguments its own
            // `noalias` parameters as the function's were (a body inlined into a
            // wrapper keeps only scoped alias metadata). The x86-64-v3 copy is inlined
            // here: measured 0.14 instructions per closed-loop path-step more than the
            // function before, against 1.67 out of line (the 2-D kernel's 13
            // arguments passed twice).
            #[inline(always)]
            #[allow(clippy::too_many_arguments)]
            fn portable $($decl)* ($($arg: $ty),*) $($ret)* $body

            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f,avx512vl,avx512dq,avx512bw")]
            #[inline(never)]
            #[allow(clippy::too_many_arguments)]
            fn avx512 $($decl)* ($($arg: $ty),*) $($ret)* $body

            #[cfg(target_arch = "x86_64")]
            if $crate::simd::wide() {
                // SAFETY: `wide()` is true only when the CPU has AVX-512 F, VL, DQ and
                // BW (`cpu_has_avx512`), the features `avx512` is compiled for.
                return unsafe { avx512 $($turbofish)* ($($arg),*) };
            }
            portable $($turbofish)* ($($arg),*)
        }
    };
    (
        $(#[$meta:meta])*
        $vis:vis fn $name:ident $(<$(const $cn:ident : $ct:ty),+ $(,)?>)?
            ($($arg:ident : $ty:ty),* $(,)?) $(-> $ret:ty)?
        $body:block
    ) => {
        $crate::multiversion! { @copies [$($meta)*] $vis $name
            [$(<$(const $cn: $ct),+>)?] [$(::<$($cn),+>)?]
            ($($arg: $ty),*) [$(-> $ret)?] $body
        }
    };
    (
        $(#[$meta:meta])*
        $vis:vis fn $name:ident <$($tn:ident : $tb:path),+ $(,)?>
            ($($arg:ident : $ty:ty),* $(,)?) $(-> $ret:ty)?
        $body:block
    ) => {
        $crate::multiversion! { @copies [$($meta)*] $vis $name
            [<$($tn: $tb),+>] [::<$($tn),+>]
            ($($arg: $ty),*) [$(-> $ret)?] $body
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_variable_is_checked() {
        assert_eq!(parse_choice(Some("avx2")), Ok(false));
        assert_eq!(parse_choice(None), Ok(cpu_has_avx512()));
        assert_eq!(parse_choice(Some("auto")), Ok(cpu_has_avx512()));
        let err = parse_choice(Some("sse")).unwrap_err();
        assert!(err.contains("CITO_SIMD") && err.contains("sse"), "{err}");
        match parse_choice(Some("avx512")) {
            Ok(w) => assert!(w && cpu_has_avx512()),
            Err(e) => assert!(!cpu_has_avx512() && e.contains("lacks AVX-512"), "{e}"),
        }
    }

    multiversion! {
        fn scaled_roots<const NEG: bool>(x: &[f64], out: &mut [f64]) -> usize {
            let out = &mut out[..x.len()];
            for (o, &v) in out.iter_mut().zip(x) {
                let r = v.sqrt().mul_add(3.0, 1.0) / (v + 2.0);
                *o = if NEG { -r } else { r };
            }
            out.len()
        }
    }

    #[test]
    fn both_copies_give_the_same_bits() {
        let x: Vec<f64> = (0..1001).map(|i| (i as f64) * 0.37 + 1e-3).collect();
        let (mut a, mut b) = (vec![0.0; x.len()], vec![0.0; x.len()]);
        assert!(force_wide(false));
        scaled_roots::<true>(&x, &mut a);
        if force_wide(true) {
            scaled_roots::<true>(&x, &mut b);
            assert!(a.iter().zip(&b).all(|(p, q)| p.to_bits() == q.to_bits()));
        } else {
            eprintln!("no AVX-512 on this CPU: the wide copy cannot run here");
        }
        assert!(a[7] < 0.0);
    }
}
