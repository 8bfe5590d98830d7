//! From a dataset argument to a [`Dataset`]: names, `synthetic[:SEED[:N]]`, folders and JSON-lines files.
//!
//! The data root, under which names resolve, is the first of
//! 1. `$SANG_DATA`, when set and not empty;
//! 2. `../shared/datasets` relative to the current directory (the project root's view, DESIGN.md);
//! 3. `shared/datasets` two levels above this crate's manifest folder, fixed at compile time, so tests
//!    (which cargo runs from `tools/`) and binaries run from elsewhere in the workspace find it too;
//!
//! and when none exists, `../shared/datasets`, so messages name the documented place.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

use std::path::{Path, PathBuf};

use anyhow::Context;

use super::{gcff, jsonl, synthetic, text, DataError, Dataset, Loaded, Place};

/// Dataset names and the folders (under the data root) they read, in order.
pub const DATASET_NAMES: [(&str, &[&str]); 5] = [
    ("salsa-ps", &["salsa/ps"]),
    ("salsa-cpp", &["salsa/cpp"]),
    ("salsa", &["salsa/ps", "salsa/cpp"]),
    ("cocktail-party", &["cocktail_party/gcff"]),
    ("synth", &["synth"]),
];

/// Seed and frame count of `synthetic` when the argument leaves them out.
pub const SYNTHETIC_DEFAULT_SEED: u64 = 0;
pub const SYNTHETIC_DEFAULT_FRAMES: usize = 200;

const DEFAULT_ROOT: &str = "../shared/datasets";

/// Where dataset names resolve (see the module docs for the order).
pub fn data_root() -> PathBuf {
    if let Some(root) = std::env::var_os("SANG_DATA").filter(|v| !v.is_empty()) {
        return PathBuf::from(root);
    }
    let from_cwd = PathBuf::from(DEFAULT_ROOT);
    if from_cwd.is_dir() {
        return from_cwd;
    }
    let from_workspace = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/datasets");
    if from_workspace.is_dir() {
        return from_workspace;
    }
    from_cwd
}

/// True when every named dataset's folder is under [`data_root`]; tests skip when it is false.
pub fn shared_data_available() -> bool {
    let root = data_root();
    DATASET_NAMES.iter().flat_map(|(_, dirs)| dirs.iter()).all(|d| root.join(d).is_dir())
}

/// Loads a dataset argument: a name, `synthetic[:SEED[:N]]`, a dataset folder or a frames JSON-lines
/// file. Names win over same-named paths in the current directory.
pub fn load(spec: &str) -> anyhow::Result<Dataset> {
    load_with_notes(spec).map(|loaded| loaded.dataset)
}

/// [`load`], also returning the flaws the readers tolerated (e.g. SALSA-PS's redundant singletons).
pub fn load_with_notes(spec: &str) -> anyhow::Result<Loaded> {
    if let Some((name, dirs)) = DATASET_NAMES.iter().find(|(name, _)| *name == spec) {
        let root = data_root();
        let mut frames = Vec::new();
        let mut notes = Vec::new();
        let mut gcff_stride_m = None;
        for dir in dirs.iter() {
            let path = root.join(dir);
            let loaded = read_folder(&path).with_context(|| {
                format!(
                    "dataset `{name}` reads {} (data root from $SANG_DATA, default {DEFAULT_ROOT})",
                    path.display()
                )
            })?;
            frames.extend(loaded.dataset.frames);
            notes.extend(loaded.notes);
            gcff_stride_m = gcff_stride_m.or(loaded.dataset.gcff_stride_m);
        }
        let folders: Vec<String> = dirs.iter().map(|d| root.join(d).display().to_string()).collect();
        let name = format!("{name} ({})", folders.join(" + "));
        return Ok(Loaded { dataset: Dataset { name, frames, gcff_stride_m }, notes });
    }
    if spec == "synthetic-venues" || spec.starts_with("synthetic-venues:") {
        let (seed, frames) = parse_synthetic(spec)?;
        return Ok(Loaded { dataset: synthetic::load_venues(seed, frames)?, notes: Vec::new() });
    }
    if spec == "synthetic" || spec.starts_with("synthetic:") {
        let (seed, frames) = parse_synthetic(spec)?;
        let dataset = synthetic::load(seed, frames)?;
        return Ok(Loaded { dataset, notes: Vec::new() });
    }
    let path = Path::new(spec);
    if path.is_dir() {
        return Ok(read_folder(path)?);
    }
    if path.is_file() {
        let frames = jsonl::read_frames(path)?;
        let dataset = Dataset { name: path.display().to_string(), frames, gcff_stride_m: None };
        return Ok(Loaded { dataset, notes: Vec::new() });
    }
    // A bare word is most likely a mistyped name; anything path-like is a missing file.
    if !spec.is_empty() && !spec.contains(['/', '\\', '.']) {
        let known: Vec<String> = DATASET_NAMES.iter().map(|(n, _)| format!("`{n}`")).collect();
        return Err(DataError::UnknownDataset { name: spec.to_string(), known: known.join(", ") }.into());
    }
    Err(DataError::MissingFile { at: Place::file(path) }.into())
}

/// A dataset folder, its format told by its files: text (`features.txt`) before GCFF (`features.mat`).
pub fn read_folder(dir: &Path) -> Result<Loaded, DataError> {
    if !dir.is_dir() {
        return Err(DataError::MissingFile { at: Place::file(dir) });
    }
    if dir.join("features.txt").is_file() {
        text::read_dir(dir)
    } else if dir.join("features.mat").is_file() {
        gcff::read_dir(dir)
    } else {
        Err(DataError::UnknownFormat { at: Place::file(dir) })
    }
}

/// `synthetic`, `synthetic:SEED` or `synthetic:SEED:N`.
fn parse_synthetic(spec: &str) -> Result<(u64, usize), DataError> {
    let bad = |detail: String| DataError::BadSpec { spec: spec.to_string(), detail };
    let mut parts = spec.split(':').skip(1);
    let seed = match parts.next() {
        Some(s) => s.parse().map_err(|_| bad(format!("seed `{s}` is not a non-negative integer")))?,
        None => SYNTHETIC_DEFAULT_SEED,
    };
    let frames = match parts.next() {
        Some(n) => match n.parse::<usize>() {
            Ok(n) if n > 0 => n,
            _ => return Err(bad(format!("frame count `{n}` is not a positive integer"))),
        },
        None => SYNTHETIC_DEFAULT_FRAMES,
    };
    if parts.next().is_some() {
        return Err(bad("expected synthetic, synthetic:SEED or synthetic:SEED:N".to_string()));
    }
    Ok((seed, frames))
}

/// Loads `input_spec` and writes it as frames JSON lines to `output`; returns the number of frames.
pub fn convert(input_spec: &str, output: &Path) -> anyhow::Result<usize> {
    let dataset = load(input_spec).with_context(|| format!("reading `{input_spec}`"))?;
    jsonl::write_frames_to_path(output, &dataset.frames)?;
    Ok(dataset.frames.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn synthetic_specs() {
        assert_eq!(parse_synthetic("synthetic").ok(), Some((0, 200)));
        assert_eq!(parse_synthetic("synthetic:7").ok(), Some((7, 200)));
        assert_eq!(parse_synthetic("synthetic:7:30").ok(), Some((7, 30)));
        assert!(parse_synthetic("synthetic:x").is_err());
        assert!(parse_synthetic("synthetic:1:0").is_err());
        assert!(parse_synthetic("synthetic:1:2:3").is_err());
    }

    #[test]
    fn synthetic_resolves_to_the_generator() {
        let d = load("synthetic:3:5").unwrap();
        assert_eq!(d.frames.len(), 5);
        assert!(d.frames.iter().all(|f| f.groups.is_some()));
        assert_eq!(load("synthetic").unwrap().frames.len(), SYNTHETIC_DEFAULT_FRAMES);
        let v = load("synthetic-venues:3:30").unwrap();
        assert_eq!((v.name.as_str(), v.frames.len()), ("synthetic-venues:3:30", 30));
    }
}
