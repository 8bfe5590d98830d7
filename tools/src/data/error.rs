//! Typed errors of the dataset readers. Every message names the input and, where the input is text, the
//! 1-based line, so a user can open the file at the offending spot.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

use std::fmt;
use std::path::{Path, PathBuf};

/// Where in an input a problem sits.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Place {
    /// A whole file or folder.
    File(PathBuf),
    /// A 1-based line of a text file.
    Line(PathBuf, usize),
    /// Part of a binary file, e.g. `GTgroups{12}{2}` of a MAT file (MATLAB's 1-based indices).
    Element(PathBuf, String),
}

impl Place {
    pub fn file(path: &Path) -> Self {
        Self::File(path.to_path_buf())
    }

    pub fn line(path: &Path, line: usize) -> Self {
        Self::Line(path.to_path_buf(), line)
    }

    pub fn element(path: &Path, element: impl Into<String>) -> Self {
        Self::Element(path.to_path_buf(), element.into())
    }
}

impl fmt::Display for Place {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::File(p) => write!(f, "{}", p.display()),
            Self::Line(p, line) => write!(f, "{}:{line}", p.display()),
            Self::Element(p, element) => write!(f, "{}, {element}", p.display()),
        }
    }
}

/// Why a dataset could not be read.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("{at}: no such file or folder")]
    MissingFile { at: Place },

    #[error("{at}: cannot read: {source}")]
    Io {
        at: Place,
        #[source]
        source: std::io::Error,
    },

    #[error("{at}: empty file: no {what}")]
    EmptyFile { at: Place, what: &'static str },

    #[error("{at}: person record `{id}` is truncated: {found} of {expected} fields")]
    TruncatedRecord { at: Place, id: String, found: usize, expected: usize },

    #[error("{at}: bad number `{token}` for {what}")]
    BadNumber { at: Place, what: String, token: String },

    #[error("{at}: bad id `{token}`: expected ID_<digits> (a non-negative integer in binary files)")]
    BadId { at: Place, token: String },

    #[error("{at}: {what} is not a finite number ({value})")]
    NonFinite { at: Place, what: String, value: f64 },

    #[error("{at}: id {id} appears twice among the frame's people")]
    DuplicateId { at: Place, id: u32 },

    #[error("{at}: group member {id} is not among the people of that frame")]
    UnknownGroupId { at: Place, id: u32 },

    #[error("{at}: id {id} is in two groups: {first:?} and {second:?}")]
    IdInTwoGroups { at: Place, id: u32, first: Vec<u32>, second: Vec<u32> },

    #[error("{at}: unbalanced `<`/`>`: {detail}")]
    UnbalancedBrackets { at: Place, detail: String },

    #[error("{at}: {count} people in one frame, more than the {max} a frame can hold")]
    TooManyPeople { at: Place, count: usize, max: usize },

    #[error("{at}: timestamp {t} repeats the one on line {first_line}")]
    DuplicateTime { at: Place, t: f64, first_line: usize },

    #[error("{at}: {detail}")]
    Malformed { at: Place, detail: String },

    #[error("{at}: cannot read MAT file: {detail}")]
    MatRead { at: Place, detail: String },

    /// A MAT variable is missing or has the wrong type or shape; `at` names the variable or element.
    #[error("{at}: {problem}")]
    MatVariable { at: Place, problem: String },

    #[error("{at}: JSON: {detail}")]
    Json { at: Place, detail: String },

    #[error(
        "unknown dataset `{name}`: known names are {known}; or give `synthetic[:SEED[:N]]`, a dataset \
         folder or a frames JSON-lines file"
    )]
    UnknownDataset { name: String, known: String },

    #[error(
        "{at}: not a dataset folder: expected features.txt + groups.txt (text) or features.mat + \
         groundtruth.mat (GCFF)"
    )]
    UnknownFormat { at: Place },

    #[error("bad dataset argument `{spec}`: {detail}")]
    BadSpec { spec: String, detail: String },
}

impl DataError {
    /// An I/O failure on `path`, with "not found" told apart because it is the common, fixable one.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        if source.kind() == std::io::ErrorKind::NotFound {
            Self::MissingFile { at: Place::file(path) }
        } else {
            Self::Io { at: Place::file(path), source }
        }
    }

    /// Where the problem is, when it is in an input (not for bad names or arguments).
    pub fn place(&self) -> Option<&Place> {
        match self {
            Self::MissingFile { at }
            | Self::Io { at, .. }
            | Self::EmptyFile { at, .. }
            | Self::TruncatedRecord { at, .. }
            | Self::BadNumber { at, .. }
            | Self::BadId { at, .. }
            | Self::NonFinite { at, .. }
            | Self::DuplicateId { at, .. }
            | Self::UnknownGroupId { at, .. }
            | Self::IdInTwoGroups { at, .. }
            | Self::UnbalancedBrackets { at, .. }
            | Self::TooManyPeople { at, .. }
            | Self::DuplicateTime { at, .. }
            | Self::Malformed { at, .. }
            | Self::MatRead { at, .. }
            | Self::MatVariable { at, .. }
            | Self::Json { at, .. }
            | Self::UnknownFormat { at } => Some(at),
            Self::UnknownDataset { .. } | Self::BadSpec { .. } => None,
        }
    }
}

/// Reads a whole text file, mapping failures to [`DataError`].
pub(crate) fn read_text(path: &Path) -> Result<String, DataError> {
    std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))
}
