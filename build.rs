//! Link libtorch so the binary finds it without LD_LIBRARY_PATH and really loads libtorch_cuda.
//!
//! torch-sys only passes its rpath to its own C++ shim, and rustc links with --as-needed, which
//! drops libtorch_cuda.so (nothing references its symbols); LaurentMazare/tch-rs issues #787,
//! #907, #980 and #984 give the fix: RUNPATH to torch/lib, --no-as-needed, -ltorch.
//! Cargo applies these link args to every binary, test and bench of this package.
//!
//! It also compiles `csrc/dist_shim.cpp`, the bridge to c10d (PyTorch's distributed engine),
//! against the same libtorch's headers; with NCCL where the CUDA build's headers are present
//! (`PDCAST_NCCL=0` leaves it out, `PDCAST_NCCL=1` insists on it).

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
    println!("cargo:rustc-check-cfg=cfg(pdcast_nccl)");
    if std::env::var("CARGO_CFG_TARGET_OS").as_deref() != Ok("linux") {
        return;
    }
    match std::env::var("DEP_TCH_LIBTORCH_LIB") {
        Ok(lib) => {
            println!("cargo:rustc-link-arg=-Wl,-rpath={lib}");
            println!("cargo:rustc-env=PDCAST_LIBTORCH_LIB={lib}");
            // torch/lib/../version.py holds `__version__ = '2.11.0+cu130'`
            let version_py = std::path::Path::new(&lib).join("..").join("version.py");
            println!("cargo:rerun-if-changed={}", version_py.display());
            let version = std::fs::read_to_string(&version_py)
                .ok()
                .and_then(|s| {
                    s.lines()
                        .find(|l| l.starts_with("__version__"))
                        .and_then(|l| l.split('\'').nth(1).map(str::to_string))
                })
                .unwrap_or_else(|| "unknown".into());
            println!("cargo:rustc-env=PDCAST_LIBTORCH_VERSION={version}");
            build_dist_shim(std::path::Path::new(&lib));
        }
        Err(_) => {
            panic!("DEP_TCH_LIBTORCH_LIB is not set: torch-sys must be a direct dependency (it gives libtorch's folder for the RUNPATH and the c10d shim)");
        }
    }
    println!("cargo:rustc-link-arg=-Wl,--no-as-needed");
    println!("cargo:rustc-link-arg=-ltorch");
}

/// The c10d shim: Gloo always, NCCL when its headers, CUDA's and libtorch_cuda are all there.
fn build_dist_shim(lib: &std::path::Path) {
    println!("cargo:rerun-if-changed=csrc");
    println!("cargo:rerun-if-env-changed=PDCAST_NCCL");
    let torch = lib.join("..");
    let include = torch.join("include");
    let mut b = cc::Build::new();
    b.cpp(true)
        .std("c++17")
        .file("csrc/dist_shim.cpp")
        .include(&include)
        .include(include.join("torch/csrc/api/include"))
        .include("csrc/gloo_decls")
        .define("USE_C10D_GLOO", None)
        .define("_GLIBCXX_USE_CXX11_ABI", "1")
        .flag_if_supported("-w")
        .opt_level(2);
    let want = std::env::var("PDCAST_NCCL").ok();
    // site-packages/nvidia/{nccl,cu13,...}/include of the PyPI CUDA build, and a CUDA toolkit's
    // include folder: the runtime wheel lacks the compiler's `crt/host_config.h`, which
    // `cuda_runtime.h` needs, so NCCL is built only where a toolkit is installed
    println!("cargo:rerun-if-env-changed=CUDA_HOME");
    let nvidia = torch.join("..").join("nvidia");
    let mut cuda_includes: Vec<std::path::PathBuf> = std::fs::read_dir(&nvidia)
        .map(|d| {
            d.filter_map(|e| e.ok().map(|e| e.path().join("include")))
                .filter(|p| p.is_dir())
                .collect()
        })
        .unwrap_or_default();
    let toolkit = std::env::var("CUDA_HOME").unwrap_or_else(|_| "/usr/local/cuda".into());
    let toolkit = std::path::Path::new(&toolkit).join("include");
    if toolkit.is_dir() {
        cuda_includes.push(toolkit);
    }
    let has = |h: &str| cuda_includes.iter().any(|p| p.join(h).is_file());
    let nccl_ok = lib.join("libtorch_cuda.so").is_file()
        && has("nccl.h")
        && has("cuda_runtime_api.h")
        && has("crt/host_config.h");
    let nccl = match want.as_deref() {
        Some("0") => false,
        Some("1") if !nccl_ok => panic!(
            "PDCAST_NCCL=1 but nccl.h, the CUDA headers (with crt/host_config.h: set CUDA_HOME to a toolkit) or libtorch_cuda.so are missing under {}",
            torch.display()
        ),
        _ => nccl_ok,
    };
    if nccl {
        b.define("PDCAST_NCCL", None).define("USE_C10D_NCCL", None);
        for p in &cuda_includes {
            b.include(p);
        }
        println!("cargo:rustc-cfg=pdcast_nccl");
    }
    b.compile("pdcast_dist_shim");
    if nccl {
        println!("cargo:rustc-link-lib=dylib=torch_cuda");
    }
    println!("cargo:rustc-link-lib=dylib=torch_cpu");
    println!("cargo:rustc-link-lib=dylib=c10");
}
