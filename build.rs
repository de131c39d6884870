//! Embeds libtorch's directory as an rpath, so `hausr` and the test binaries run without the user
//! exporting `LD_LIBRARY_PATH`, and links libtorch without `--as-needed` so its CUDA half is
//! loaded when a GPU is present.
fn main() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    if let Ok(libtorch) = std::env::var("LIBTORCH") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{libtorch}/lib");
        println!("cargo:rustc-link-arg=-Wl,--no-as-needed");
        println!("cargo:rustc-link-arg=-L{libtorch}/lib");
        println!("cargo:rustc-link-arg=-ltorch");
    }
}
