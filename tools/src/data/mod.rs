//! Dataset readers: SALSA-style text, GCFF `.mat`, frames JSON lines and the built-in synthetic crowds,
//! all turned into one in-memory form, [`Dataset`], in metres and wrapped radians.
//!
//! A dataset argument (`--dataset`, `--input`, `sang data convert IN`) is one of
//! - a name: `salsa-ps`, `salsa-cpp`, `salsa` (PS then CPP), `cocktail-party`, `synth`, resolved under
//!   `$SANG_DATA` (default `../shared/datasets`);
//! - `synthetic`, `synthetic:SEED` or `synthetic:SEED:N`: the seeded generator in `sang-drivers`;
//! - `synthetic-venues[:SEED[:N]]`: the same generator, with venue-level variation (spacing, density,
//!   crowd size, people alone, noise) every 25 scenes;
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

pub mod error;
pub mod gcff;
pub mod jsonl;
pub mod resolve;
pub mod text;

pub use error::{DataError, Place};
pub use resolve::{convert, data_root, load, load_with_notes, shared_data_available};

use std::collections::BTreeMap;

/// A dataset together with the flaws its reader found and tolerated (one human-readable note each,
/// naming file and line), so a CLI can show them instead of the reader silently fixing data.
#[derive(Debug, Clone, PartialEq)]
pub struct Loaded {
    pub dataset: Dataset,
    pub notes: Vec<String>,
}

/// How strictly ground-truth groups are checked against the people of their frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GroupChecks {
    /// Drop (with a note) group members that are not among the frame's people, instead of failing.
    /// CocktailParty's GCFF ground truth lists a person the tracker lost in 9 frames.
    pub drop_unknown_ids: bool,
    /// Drop (with a note) a group of one that repeats a member of another group, instead of failing.
    /// SALSA-PS annotates three frames with a person both alone and in a group.
    pub drop_redundant_singletons: bool,
}

impl GroupChecks {
    /// Every flaw is an error.
    pub const STRICT: Self = Self { drop_unknown_ids: false, drop_redundant_singletons: false };
    /// The known flaws of the published datasets are tolerated and noted.
    pub const LENIENT: Self = Self { drop_unknown_ids: true, drop_redundant_singletons: true };
}

/// Checks annotated groups against the frame's people and completes them into a partition: every
/// person in exactly one group, people the annotation leaves out as groups of one (in people order).
/// Empty groups are dropped.
pub(crate) fn complete_groups(
    people: &[Person],
    annotated: Vec<Vec<u32>>,
    checks: GroupChecks,
    at: &Place,
    notes: &mut Vec<String>,
) -> Result<Vec<Vec<u32>>, DataError> {
    let mut groups: Vec<Vec<u32>> = Vec::with_capacity(annotated.len() + people.len());
    for group in annotated {
        let mut kept = Vec::with_capacity(group.len());
        for id in group {
            if people.iter().any(|p| p.id == id) {
                kept.push(id);
            } else if checks.drop_unknown_ids {
                notes.push(format!("{at}: group member {id} is not among the frame's people; dropped it"));
            } else {
                return Err(DataError::UnknownGroupId { at: at.clone(), id });
            }
        }
        if !kept.is_empty() {
            groups.push(kept);
        }
    }

    // Which groups each id is listed in (a BTreeMap so the notes come out in a fixed order).
    let mut listed_in: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
    for (g, group) in groups.iter().enumerate() {
        for &id in group {
            listed_in.entry(id).or_default().push(g);
        }
    }
    let mut redundant = vec![false; groups.len()];
    for (&id, gs) in &listed_in {
        if gs.len() < 2 {
            continue;
        }
        let repeated_within_one = gs.windows(2).any(|w| w[0] == w[1]);
        let shared: Vec<usize> = gs.iter().copied().filter(|&g| groups[g].len() > 1).collect();
        if checks.drop_redundant_singletons && !repeated_within_one && shared.len() <= 1 {
            // Keep the shared group if there is one, else the first singleton.
            let keep = shared.first().copied().unwrap_or(gs[0]);
            for &g in gs.iter().filter(|&&g| g != keep) {
                redundant[g] = true;
            }
            notes.push(format!(
                "{at}: id {id} is both alone and in group {:?}; kept that group",
                groups[keep]
            ));
        } else {
            let (first, second) = (gs[0], gs[1]);
            return Err(DataError::IdInTwoGroups {
                at: at.clone(),
                id,
                first: groups[first].clone(),
                second: groups[second].clone(),
            });
        }
    }
    let mut complete: Vec<Vec<u32>> =
        groups.into_iter().zip(redundant).filter(|(_, r)| !r).map(|(g, _)| g).collect();
    for p in people {
        if !listed_in.contains_key(&p.id) {
            complete.push(vec![p.id]);
        }
    }
    Ok(complete)
}

/// Wraps an angle in f64 before narrowing, so large unwrapped inputs (SALSA has -65.28) keep their
/// precision; `Person::new` wraps again in f32, which leaves an in-range value as it is.
pub(crate) fn wrap_to_f32(a: f64) -> f32 {
    use std::f64::consts::{PI, TAU};
    let w = a - TAU * ((a + PI) / TAU).floor();
    (if w <= -PI { w + TAU } else { w }) as f32
}

/// Fails when an id repeats among a frame's people or there are more than a frame holds.
pub(crate) fn check_people(people: &[Person], at: &Place) -> Result<(), DataError> {
    if people.len() > sang_perception::MAX_PEOPLE {
        return Err(DataError::TooManyPeople {
            at: at.clone(),
            count: people.len(),
            max: sang_perception::MAX_PEOPLE,
        });
    }
    for (i, p) in people.iter().enumerate() {
        if people[..i].iter().any(|q| q.id == p.id) {
            return Err(DataError::DuplicateId { at: at.clone(), id: p.id });
        }
    }
    Ok(())
}
