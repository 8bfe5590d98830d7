//! The onboard stack's normal dependency tree holds no off-board crate: no training (candle, gemm,
//! tokenizers, rayon), plotting (plotters, statrs), terminal UI (crossterm, indicatif) or
//! command-line framework (clap). Read with `cargo tree -e normal`; skipped, saying so, where no
//! cargo can be run (the test binary copied elsewhere).

use std::process::Command;

/// Crates that must not be in `sang-stack`'s normal dependency tree (matched as name prefixes:
/// `candle-core`, `gemm-common`, ...).
const OFF_BOARD: [&str; 9] =
    ["candle", "plotters", "crossterm", "statrs", "tokenizers", "gemm", "rayon", "indicatif", "clap"];

#[test]
fn the_onboard_dependency_tree_has_no_off_board_crate() {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(&cargo)
        .args(["tree", "-e", "normal", "-p", "sang-stack", "--prefix", "none", "--offline"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output();
    let out = match out {
        Ok(o) => o,
        Err(e) => {
            eprintln!("skipped: cannot run {cargo} ({e}); the onboard dependency tree is not checked");
            return;
        }
    };
    assert!(out.status.success(), "cargo tree failed: {}", String::from_utf8_lossy(&out.stderr));
    let tree = String::from_utf8_lossy(&out.stdout);
    let crates: Vec<&str> = tree.lines().filter_map(|l| l.split_whitespace().next()).collect();
    assert!(crates.contains(&"sang-runtime") && crates.contains(&"tract-onnx"), "not a tree:\n{tree}");
    let off_board: Vec<&str> =
        crates.iter().copied().filter(|c| OFF_BOARD.iter().any(|o| c.starts_with(o))).collect();
    assert!(off_board.is_empty(), "off-board crates in sang-stack's normal dependency tree: {off_board:?}");
}
