//! Dataset readers: SALSA-style text, GCFF `.mat`, frames JSON lines and the built-in synthetic crowds,
//! all turned into one in-memory form, [`Dataset`], in metres and wrapped radians.
//!
//! A dataset argument (`--dataset`, `--input`, `sang data convert IN`) is one of
//! - a name: `salsa-ps`, `salsa-cpp`, `salsa` (PS then CPP), `cocktail-party`, `synth`, resolved under
//!   `$SANG_DATA` (default `../shared/datasets`);
//! - `synthetic`, `synthetic:SEED` or `synthetic:SEED:N`: the seeded generator in `sang-drivers`;
//! - a dataset folder (text `features.txt`/`groups.txt` or GCFF `features.mat`/`groundtruth.mat`);
//! - a frames JSON-lines file.

pub mod synthetic;

use sang_perception::Person;

/// One annotated instant of a dataset.
#[derive(Debug, Clone, PartialEq)]
pub struct AnnotatedFrame {
    /// Timestamp as the dataset gives it, seconds.
    pub t: f64,
    /// People with metres and wrapped radians; `theta_head` set where the dataset has it.
    pub people: Vec<Person>,
    /// Ground-truth groups as lists of person ids, when annotated. Loaders complete them so that every
    /// person of the frame is in exactly one group (people the annotation leaves out stand alone).
    pub groups: Option<Vec<Vec<u32>>>,
}

/// A whole dataset in memory (off-board code: it may allocate freely).
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// What the dataset argument resolved to, for reports.
    pub name: String,
    pub frames: Vec<AnnotatedFrame>,
    /// GCFF's own person-to-o-space-centre distance for this data, in metres, when the dataset ships one.
    pub gcff_stride_m: Option<f64>,
}
