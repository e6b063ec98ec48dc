//! Device selection, mixed-precision autocast and environment facts for `pdcast doctor`.
//!
//! tch's `autocast` (tch-rs `src/wrappers/tensor.rs`) only toggles CUDA autocast at its default
//! dtype (fp16) and is a no-op without CUDA, so bf16 autocast calls the two libtorch 2.11 functions
//! below through their exported C++ symbols (read off `libtorch_cpu.so`). `DeviceType` and
//! `ScalarType` are `int8_t` enums: CPU = 0, CUDA = 1; BFloat16 = 15, Half = 5, Float = 6.
use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};
use tch::Device;

mod ffi {
    extern "C" {
        #[link_name = "_ZN2at8autocast18set_autocast_dtypeEN3c1010DeviceTypeENS1_10ScalarTypeE"]
        pub fn set_autocast_dtype(device_type: i8, dtype: i8);
        #[link_name = "_ZN2at8autocast18get_autocast_dtypeEN3c1010DeviceTypeE"]
        pub fn get_autocast_dtype(device_type: i8) -> i8;
        #[link_name = "_ZN2at8autocast20set_autocast_enabledEN3c1010DeviceTypeEb"]
        pub fn set_autocast_enabled(device_type: i8, enabled: bool);
        #[link_name = "_ZN2at8autocast19is_autocast_enabledEN3c1010DeviceTypeE"]
        pub fn is_autocast_enabled(device_type: i8) -> bool;
        #[link_name = "_ZN2at8autocast11clear_cacheEv"]
        pub fn clear_cache();
        // `at::Context& at::globalContext()` and three of its setters (`this` comes first)
        #[link_name = "_ZN2at13globalContextEv"]
        pub fn global_context() -> *mut std::ffi::c_void;
        #[link_name = "_ZN2at7Context21setDeterministicCuDNNEb"]
        pub fn set_deterministic_cudnn(ctx: *mut std::ffi::c_void, b: bool);
        #[link_name = "_ZN2at7Context17setBenchmarkCuDNNEb"]
        pub fn set_benchmark_cudnn(ctx: *mut std::ffi::c_void, b: bool);
        #[link_name = "_ZN2at7Context17setAllowTF32CuDNNEb"]
        pub fn set_allow_tf32_cudnn(ctx: *mut std::ffi::c_void, b: bool);
    }
}

const DEV_CPU: i8 = 0;
const DEV_CUDA: i8 = 1;
/// c10::ScalarType::BFloat16
pub const SCALAR_BF16: i8 = 15;

/// `device:` in a config.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum DeviceChoice {
    /// CUDA when available, else CPU
    #[default]
    Auto,
    Cpu,
    Cuda,
}

impl DeviceChoice {
    pub fn resolve(self) -> Result<Device> {
        Ok(match self {
            DeviceChoice::Auto => Device::cuda_if_available(),
            DeviceChoice::Cpu => Device::Cpu,
            DeviceChoice::Cuda => {
                if !tch::Cuda::is_available() {
                    bail!("device: cuda requested but no CUDA device is available (see `pdcast doctor`)");
                }
                Device::Cuda(0)
            }
        })
    }
}

/// `precision:` in a config.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// full fp32
    #[default]
    Fp32,
    /// bf16 autocast of the forward pass (weights and optimiser stay fp32)
    Bf16,
}

fn device_type(d: Device) -> i8 {
    if d.is_cuda() {
        DEV_CUDA
    } else {
        DEV_CPU
    }
}

/// `cudnn.mode`: how cuDNN picks its convolution algorithms (no effect on CPU).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum CudnnMode {
    /// libtorch's default: heuristics, non-deterministic algorithms allowed, no autotuning
    #[default]
    Default,
    /// deterministic algorithms only, no autotuning (`torch.backends.cudnn.deterministic = True`)
    Deterministic,
    /// autotuned per input shape, the fastest algorithm whatever its determinism
    /// (`torch.backends.cudnn.benchmark = True`)
    Benchmark,
}

/// The `cudnn:` section: cuDNN's algorithm choice and TF32 for convolutions (CUDA only).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CudnnConfig {
    pub mode: CudnnMode,
    /// TF32 tensor-core convolutions on Ampere and later; PyTorch's default true
    /// (`torch.backends.cudnn.allow_tf32`); false = convolutions in full fp32
    pub tf32: bool,
}

impl Default for CudnnConfig {
    fn default() -> Self {
        Self {
            mode: CudnnMode::Default,
            tf32: true,
        }
    }
}

/// Set libtorch's process-wide cuDNN flags from `cfg` (plain flags of `at::globalContext()`,
/// read when a convolution runs; harmless without CUDA).
pub fn apply_cudnn(cfg: &CudnnConfig) {
    let (det, bench) = match cfg.mode {
        CudnnMode::Default => (false, false),
        CudnnMode::Deterministic => (true, false),
        CudnnMode::Benchmark => (false, true),
    };
    // SAFETY: the global context lives for the whole process; the setters store a bool.
    unsafe {
        let ctx = ffi::global_context();
        ffi::set_deterministic_cudnn(ctx, det);
        ffi::set_benchmark_cudnn(ctx, bench);
        ffi::set_allow_tf32_cudnn(ctx, cfg.tf32);
    }
}

/// Run `f` with bf16 autocast on `device` when `precision` is bf16; restores the previous state.
pub fn autocast<T>(device: Device, precision: Precision, f: impl FnOnce() -> T) -> T {
    if precision == Precision::Fp32 {
        return f();
    }
    let dt = device_type(device);
    // SAFETY: plain setters/getters of libtorch's thread-local autocast state.
    let (prev_on, prev_dtype) =
        unsafe { (ffi::is_autocast_enabled(dt), ffi::get_autocast_dtype(dt)) };
    unsafe {
        ffi::set_autocast_dtype(dt, SCALAR_BF16);
        ffi::set_autocast_enabled(dt, true);
    }
    let out = f();
    unsafe {
        ffi::set_autocast_enabled(dt, prev_on);
        ffi::set_autocast_dtype(dt, prev_dtype);
        ffi::clear_cache();
    }
    out
}

/// The autocast dtype libtorch reports for a device (c10::ScalarType code).
pub fn autocast_dtype(device: Device) -> i8 {
    // SAFETY: reads thread-local autocast state.
    unsafe { ffi::get_autocast_dtype(device_type(device)) }
}

/// Whether libtorch_cuda.so is mapped into this process (the linking bug shows here, GPU or not).
pub fn libtorch_cuda_loaded() -> bool {
    std::fs::read_to_string("/proc/self/maps")
        .map(|m| m.contains("libtorch_cuda.so"))
        .unwrap_or(false)
}

/// CPU flags that give native bf16 arithmetic (AVX512-BF16 or AMX-BF16).
pub fn cpu_bf16_flags() -> Vec<String> {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let flags = info.lines().find(|l| l.starts_with("flags")).unwrap_or("");
    ["avx512_bf16", "amx_bf16"]
        .iter()
        .filter(|f| flags.split_whitespace().any(|x| x == **f))
        .map(|f| f.to_string())
        .collect()
}

/// Seed libtorch's CPU and CUDA generators.
pub fn seed_torch(seed: u64) {
    tch::manual_seed(seed as i64);
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Kind, Tensor};

    #[test]
    fn bf16_autocast_symbol_works_on_cpu() {
        let a = Tensor::ones([4, 4], (Kind::Float, Device::Cpu));
        let plain = a.matmul(&a);
        assert_eq!(plain.kind(), Kind::Float);
        let cast = autocast(Device::Cpu, Precision::Bf16, || {
            assert_eq!(autocast_dtype(Device::Cpu), SCALAR_BF16);
            a.matmul(&a)
        });
        assert_eq!(cast.kind(), Kind::BFloat16);
        // state restored
        assert_eq!(a.matmul(&a).kind(), Kind::Float);
    }
}
