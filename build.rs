//! Embeds libtorch's directory as an rpath, so `hausr` and the test binaries run without the user
//! exporting `LD_LIBRARY_PATH`, and links libtorch without `--as-needed` so its CUDA half is
//! loaded when a GPU is present. Also records the git commit the binary is built from
//! (`HAUSR_GIT_COMMIT`, which checkpoints record as their provenance), when built inside git.
use std::process::Command;

fn main() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    if let Ok(libtorch) = std::env::var("LIBTORCH") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{libtorch}/lib");
        println!("cargo:rustc-link-arg=-Wl,--no-as-needed");
        println!("cargo:rustc-link-arg=-L{libtorch}/lib");
        println!("cargo:rustc-link-arg=-ltorch");
    }
    git_commit();
}

fn git(args: &[&str]) -> Option<String> {
    let output = Command::new("git").args(args).output().ok()?;
    let text = String::from_utf8(output.stdout).ok()?;
    (output.status.success() && !text.trim().is_empty()).then(|| text.trim().to_owned())
}

/// The commit, with "-dirty" when tracked files differ from it; nothing outside git. Reruns when
/// HEAD moves (the HEAD file, and the branch ref it points at) or the index changes.
fn git_commit() {
    let Some(commit) = git(&["rev-parse", "HEAD"]) else {
        return;
    };
    for path in ["HEAD", "index"] {
        if let Some(file) = git(&["rev-parse", "--git-path", path]) {
            println!("cargo:rerun-if-changed={file}");
        }
    }
    if let Some(branch) = git(&["symbolic-ref", "-q", "HEAD"]) {
        if let Some(file) = git(&["rev-parse", "--git-path", &branch]) {
            println!("cargo:rerun-if-changed={file}");
        }
    }
    let dirty = Command::new("git")
        .args(["diff-index", "--quiet", "HEAD", "--"])
        .status()
        .is_ok_and(|status| status.code() == Some(1));
    let suffix = if dirty { "-dirty" } else { "" };
    println!("cargo:rustc-env=HAUSR_GIT_COMMIT={commit}{suffix}");
}
