//! `imface_gpu`: set when any GPU feature (wgpu, cuda) is on. It is the one condition under
//! which the fused ops' `#[backend_extension]` lists and their Cube implementations are
//! compiled, so that every GPU build has every fused op for its device (Burn's `Cube` covers
//! every CubeCL runtime, and an op missing from a list panics at its first call).
fn main() {
    println!("cargo::rustc-check-cfg=cfg(imface_gpu)");
    let gpu = ["WGPU", "CUDA"]
        .iter()
        .any(|f| std::env::var_os(format!("CARGO_FEATURE_{f}")).is_some());
    if gpu {
        println!("cargo::rustc-cfg=imface_gpu");
    }
}
