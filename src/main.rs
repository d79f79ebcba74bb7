//! The `cito` binary: see `cito --help` and the README.

fn main() -> std::process::ExitCode {
    // The build targets x86-64-v3 (AVX2 + FMA, `.cargo/config.toml`): on an older CPU
    // the first vector instruction would kill the process with SIGILL. Check first,
    // with nothing vectorised before it, and explain.
    #[cfg(target_arch = "x86_64")]
    if !(std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma"))
    {
        eprintln!(
            "error: this build of cito needs a CPU with AVX2 and FMA (x86-64-v3, 2013 or later); \
             rebuild for this CPU with RUSTFLAGS=\"-C target-cpu=native\" cargo build --release \
             (the results are the same bits: no fused multiply-add is emitted)"
        );
        return std::process::ExitCode::from(2);
    }
    // `CITO_SIMD` (the vector width of the hot loops, `cito_paths::simd`): a value
    // that is not `auto`, `avx2` or `avx512`, or `avx512` on a CPU without it, is an
    // error here rather than a silent fallback.
    if let Err(e) = cito::paths::simd::check_env() {
        eprintln!("error: {e}");
        return std::process::ExitCode::from(2);
    }
    cito_cli::main()
}
