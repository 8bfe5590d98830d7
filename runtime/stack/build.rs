//! `SANG_ONBOARD_FINGERPRINT`: FNV-1a over the sources of the onboard crates, the built-in models
//! and the lockfile. The launcher runs `sang-node` only when that binary reports the fingerprint
//! the launcher was built with: a `sang-node` left beside it by an earlier build (`cargo build -p
//! sang-tools` does not rebuild it) would run other stage code and silently publish other bytes.

use std::path::{Path, PathBuf};

fn files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            files(&p, out);
        } else {
            out.push(p);
        }
    }
}

fn main() {
    let manifest = std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR");
    let root = Path::new(&manifest).join("../..");
    let mut all = Vec::new();
    for dir in ["runtime/src", "runtime/stack/src", "perception/src", "planner/src", "drivers/src", "models"]
    {
        println!("cargo:rerun-if-changed={}", root.join(dir).display());
        files(&root.join(dir), &mut all);
    }
    for f in [
        "Cargo.lock",
        "runtime/Cargo.toml",
        "perception/Cargo.toml",
        "planner/Cargo.toml",
        "drivers/Cargo.toml",
    ] {
        println!("cargo:rerun-if-changed={}", root.join(f).display());
        all.push(root.join(f));
    }
    all.sort();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for p in &all {
        let name = p.strip_prefix(&root).unwrap_or(p).to_string_lossy().into_owned();
        for b in name.bytes().chain(std::fs::read(p).unwrap_or_default()) {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    println!("cargo:rustc-env=SANG_ONBOARD_FINGERPRINT={h:016x}");
}
