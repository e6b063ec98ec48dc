//! Link libtorch so the binary finds it without LD_LIBRARY_PATH and really loads libtorch_cuda.
//!
//! torch-sys only passes its rpath to its own C++ shim, and rustc links with --as-needed, which
//! drops libtorch_cuda.so (nothing references its symbols); LaurentMazare/tch-rs issues #787,
//! #907, #980 and #984 give the fix: RUNPATH to torch/lib, --no-as-needed, -ltorch.
//! Cargo applies these link args to every binary, test and bench of this package.

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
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
        }
        Err(_) => {
            println!("cargo:warning=DEP_TCH_LIBTORCH_LIB not set: no RUNPATH to libtorch");
            println!("cargo:rustc-env=PDCAST_LIBTORCH_LIB=");
            println!("cargo:rustc-env=PDCAST_LIBTORCH_VERSION=unknown");
        }
    }
    println!("cargo:rustc-link-arg=-Wl,--no-as-needed");
    println!("cargo:rustc-link-arg=-ltorch");
}
