//! The GCFF `.mat` format (Setti et al. 2015): `features.mat`, `groundtruth.mat` and optionally
//! `settings_gc.mat` in one folder, MATLAB v5 files read with `matrw`.
//!
//! - `features`: cell array, one cell per video frame, each an N x 4 matrix `[id x y theta]` (may be empty);
//!   `timestamp`: one per cell.
//! - `GTgroups`: cell array, one cell per annotated frame, each a cell array of vectors of ids (people
//!   standing alone are usually omitted); `GTtimestamp`: one per annotated frame. Each annotated frame takes
//!   the people of the feature frame with the nearest timestamp.
//! - `settings_gc.mat`'s `stride`: GCFF's person-to-o-space-centre distance.
//!
//! Lengths are centimetres in every GCFF set here and become metres. Timestamps stored as 64-bit integers
//! (CocktailParty: `timestamp` int64, `GTtimestamp` uint64) are microseconds and become seconds; other
//! timestamps (Synth's frame numbers 1..100) are taken as they are.
//!
//! matrw 0.1.4 parses all of these files, int64 and uint64 included, but panics in places (its scalar
//! accessors such as `to_f64` unwrap when the stored class differs, and the parser has `panic!`s and
//! `expect`s), so this reader reads the public `NumericArray`/`CellArray` fields itself, converting every
//! numeric class, and runs the parser under `catch_unwind` so a panic becomes a [`DataError`].
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

use std::path::Path;

use matrw::{MatFile, MatVariable, MatlabType};
use sang_perception::Person;

use super::{check_people, complete_groups, wrap_to_f32, AnnotatedFrame, Dataset, GroupChecks, Loaded};
use super::{DataError, Place};

/// GCFF lengths are centimetres.
pub const CM_PER_M: f64 = 100.0;

/// Reads a GCFF folder, tolerating (with notes) the known ground-truth flaws: group members missing
/// from the matched feature frame and redundant groups of one.
pub fn read_dir(dir: &Path) -> Result<Loaded, DataError> {
    read_dir_with(dir, GroupChecks::LENIENT)
}

/// [`read_dir`] with explicit group checks.
pub fn read_dir_with(dir: &Path, checks: GroupChecks) -> Result<Loaded, DataError> {
    let features_path = dir.join("features.mat");
    let groundtruth_path = dir.join("groundtruth.mat");
    let settings_path = dir.join("settings_gc.mat");

    let features_mat = load_mat(&features_path)?;
    let features = cells(variable(&features_mat, &features_path, "features")?, || {
        Place::element(&features_path, "features")
    })?;
    let timestamps = numbers(variable(&features_mat, &features_path, "timestamp")?, || {
        Place::element(&features_path, "timestamp")
    })?;
    if timestamps.values.len() != features.len() {
        return Err(DataError::MatVariable {
            at: Place::element(&features_path, "timestamp"),
            problem: format!(
                "has {} elements but `features` has {} cells",
                timestamps.values.len(),
                features.len()
            ),
        });
    }
    check_finite(&timestamps.values, &features_path, "timestamp")?;

    let gt_mat = load_mat(&groundtruth_path)?;
    let gt_groups = cells(variable(&gt_mat, &groundtruth_path, "GTgroups")?, || {
        Place::element(&groundtruth_path, "GTgroups")
    })?;
    let gt_times = numbers(variable(&gt_mat, &groundtruth_path, "GTtimestamp")?, || {
        Place::element(&groundtruth_path, "GTtimestamp")
    })?;
    if gt_times.values.len() != gt_groups.len() {
        return Err(DataError::MatVariable {
            at: Place::element(&groundtruth_path, "GTtimestamp"),
            problem: format!(
                "has {} elements but `GTgroups` has {} cells",
                gt_times.values.len(),
                gt_groups.len()
            ),
        });
    }
    check_finite(&gt_times.values, &groundtruth_path, "GTtimestamp")?;
    if gt_groups.is_empty() {
        return Err(DataError::EmptyFile { at: Place::file(&groundtruth_path), what: "annotated frames" });
    }
    if features.is_empty() {
        return Err(DataError::EmptyFile { at: Place::file(&features_path), what: "feature frames" });
    }

    // Both time lines in seconds, so files whose two timestamps use different classes still match.
    let seconds = |n: &Numbers| -> Vec<f64> {
        let scale = seconds_per_unit(n.class);
        n.values.iter().map(|v| v * scale).collect()
    };
    let (feature_times, gt_times) = (seconds(&timestamps), seconds(&gt_times));

    let mut notes = Vec::new();
    let mut frames = Vec::with_capacity(gt_groups.len());
    let (mut inexact, mut largest_gap) = (0usize, 0.0f64);
    for (g, (gt_cell, &gt_time)) in gt_groups.iter().zip(&gt_times).enumerate() {
        let gt_at = Place::element(&groundtruth_path, format!("GTgroups{{{}}}", g + 1));
        // Nearest feature frame in time; a linear scan, so the file need not be sorted (25k frames).
        let Some((f, gap)) =
            feature_times.iter().map(|&t| (t - gt_time).abs()).enumerate().min_by(|a, b| a.1.total_cmp(&b.1))
        else {
            continue;
        };
        if gap > 0.0 {
            inexact += 1;
            largest_gap = largest_gap.max(gap);
        }
        let people = frame_people(&features[f], f, &features_path)?;
        let annotated = frame_groups(gt_cell, &groundtruth_path, g)?;
        let groups = complete_groups(&people, annotated, checks, &gt_at, &mut notes)?;
        frames.push(AnnotatedFrame { t: feature_times[f], people, groups: Some(groups) });
    }
    if inexact > 0 {
        notes.push(format!(
            "{}: {inexact} of {} annotated frames have no feature frame at exactly their time; took the \
             nearest (largest gap {largest_gap} s)",
            groundtruth_path.display(),
            gt_groups.len()
        ));
    }

    let gcff_stride_m = read_stride(&settings_path)?;
    Ok(Loaded { dataset: Dataset { name: dir.display().to_string(), frames, gcff_stride_m }, notes })
}

/// `settings_gc.mat`'s `stride` in metres, or `None` when the folder has no `settings_gc.mat`.
fn read_stride(path: &Path) -> Result<Option<f64>, DataError> {
    if !path.exists() {
        return Ok(None);
    }
    let mat = load_mat(path)?;
    let stride = numbers(variable(&mat, path, "stride")?, || Place::element(path, "stride"))?;
    match stride.values.as_slice() {
        [value] if value.is_finite() && *value > 0.0 => Ok(Some(value / CM_PER_M)),
        [value] => Err(DataError::MatVariable {
            at: Place::element(path, "stride"),
            problem: format!("is {value}, expected a positive distance"),
        }),
        values => Err(DataError::MatVariable {
            at: Place::element(path, "stride"),
            problem: format!("has {} elements, expected one", values.len()),
        }),
    }
}

/// Loads a MAT file, turning both matrw's errors and its panics into [`DataError::MatRead`].
pub fn load_mat(path: &Path) -> Result<MatFile, DataError> {
    std::fs::metadata(path).map_err(|e| DataError::io(path, e))?;
    let at = || Place::file(path);
    let path_str =
        path.to_str().ok_or_else(|| DataError::MatRead { at: at(), detail: "path is not UTF-8".into() })?;
    match std::panic::catch_unwind(|| matrw::load_matfile(path_str)) {
        Ok(Ok(mat)) => Ok(mat),
        Ok(Err(e)) => Err(DataError::MatRead { at: at(), detail: e.to_string() }),
        Err(payload) => {
            let message = payload
                .downcast_ref::<&str>()
                .map(|s| (*s).to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "no message".to_string());
            Err(DataError::MatRead {
                at: at(),
                detail: format!("the MAT reader (matrw) panicked: {message}"),
            })
        }
    }
}

/// A top-level variable, or an error listing the variables the file does have.
fn variable<'a>(mat: &'a MatFile, path: &Path, name: &str) -> Result<&'a MatVariable, DataError> {
    mat.iter().find(|(n, _)| n.as_str() == name).map(|(_, v)| v).ok_or_else(|| {
        let present: Vec<&str> = mat.iter().map(|(n, _)| n.as_str()).collect();
        DataError::MatVariable {
            at: Place::element(path, name),
            problem: format!("missing (the file has: {})", present.join(", ")),
        }
    })
}

/// What a MAT variable is, for messages.
fn kind(var: &MatVariable) -> &'static str {
    match var {
        MatVariable::NumericArray(a) => class_name(&a.value),
        MatVariable::SparseArray(_) => "a sparse matrix",
        MatVariable::StructureArray(_) | MatVariable::Structure(_) => "a struct",
        MatVariable::CellArray(_) => "a cell array",
        MatVariable::Null => "nothing",
        MatVariable::Compressed(_) => "a compressed element",
        MatVariable::Unsupported => "an unsupported object",
    }
}

fn class_name(value: &MatlabType) -> &'static str {
    match value {
        MatlabType::U8(_) => "uint8",
        MatlabType::I8(_) => "int8",
        MatlabType::U16(_) => "uint16",
        MatlabType::I16(_) => "int16",
        MatlabType::U32(_) => "uint32",
        MatlabType::I32(_) => "int32",
        MatlabType::U64(_) => "uint64",
        MatlabType::I64(_) => "int64",
        MatlabType::F32(_) => "single",
        MatlabType::F64(_) => "double",
        MatlabType::UTF8(_) | MatlabType::UTF16(_) => "char",
        MatlabType::BOOL(_) => "logical",
    }
}

/// Seconds per stored timestamp unit: 64-bit integer timestamps are microseconds (see module docs).
fn seconds_per_unit(class: &str) -> f64 {
    if matches!(class, "int64" | "uint64") {
        1e-6
    } else {
        1.0
    }
}

/// A real numeric array as f64, column-major, with its dimensions and MATLAB class.
struct Numbers {
    dims: Vec<usize>,
    values: Vec<f64>,
    class: &'static str,
}

/// Reads any numeric class as f64. 64-bit integers convert exactly below 2^53 (CocktailParty's
/// microsecond timestamps are about 1.3e15, well below 9e15).
fn numbers(var: &MatVariable, at: impl Fn() -> Place) -> Result<Numbers, DataError> {
    let MatVariable::NumericArray(array) = var else {
        return Err(DataError::MatVariable {
            at: at(),
            problem: format!("is {}, expected a numeric array", kind(var)),
        });
    };
    if array.value_cmp.is_some() {
        return Err(DataError::MatVariable { at: at(), problem: "is complex, expected real numbers".into() });
    }
    fn widen<T: Copy + Into<f64>>(v: &[T]) -> Vec<f64> {
        v.iter().map(|&x| x.into()).collect()
    }
    let values = match &array.value {
        MatlabType::U8(v) => widen(v),
        MatlabType::I8(v) => widen(v),
        MatlabType::U16(v) => widen(v),
        MatlabType::I16(v) => widen(v),
        MatlabType::U32(v) => widen(v),
        MatlabType::I32(v) => widen(v),
        MatlabType::U64(v) => v.iter().map(|&x| x as f64).collect(),
        MatlabType::I64(v) => v.iter().map(|&x| x as f64).collect(),
        MatlabType::F32(v) => widen(v),
        MatlabType::F64(v) => v.clone(),
        other @ (MatlabType::UTF8(_) | MatlabType::UTF16(_) | MatlabType::BOOL(_)) => {
            return Err(DataError::MatVariable {
                at: at(),
                problem: format!("is {}, expected numbers", class_name(other)),
            });
        }
    };
    let class = class_name(&array.value);
    Ok(Numbers { dims: array.dim.clone(), values, class })
}

/// The cells of a cell array, column-major.
fn cells(var: &MatVariable, at: impl Fn() -> Place) -> Result<&[MatVariable], DataError> {
    match var {
        MatVariable::CellArray(c) => Ok(&c.value),
        other => Err(DataError::MatVariable {
            at: at(),
            problem: format!("is {}, expected a cell array", kind(other)),
        }),
    }
}

fn check_finite(values: &[f64], path: &Path, name: &str) -> Result<(), DataError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(DataError::NonFinite {
            at: Place::element(path, format!("{name}({})", i + 1)),
            what: name.to_string(),
            value: values[i],
        }),
        None => Ok(()),
    }
}

/// An id stored as a number: a non-negative integer that fits u32.
fn id_from(value: f64, at: &Place) -> Result<u32, DataError> {
    if value.is_finite() && value.fract() == 0.0 && (0.0..=f64::from(u32::MAX)).contains(&value) {
        Ok(value as u32)
    } else {
        Err(DataError::BadId { at: at.clone(), token: value.to_string() })
    }
}

/// The people of feature frame `f` (0-based), metres and wrapped radians.
fn frame_people(cell: &MatVariable, f: usize, path: &Path) -> Result<Vec<Person>, DataError> {
    let name = format!("features{{{}}}", f + 1);
    let at = Place::element(path, &name);
    let m = numbers(cell, || at.clone())?;
    if m.values.is_empty() {
        return Ok(Vec::new());
    }
    let rows = match m.dims.as_slice() {
        [rows, 4] => *rows,
        dims => {
            return Err(DataError::MatVariable {
                at,
                problem: format!("is {dims:?}, expected N x 4 rows [id x y theta]"),
            });
        }
    };
    if m.values.len() != rows * 4 {
        let problem = format!("holds {} numbers for {rows} x 4", m.values.len());
        return Err(DataError::MatVariable { at, problem });
    }
    let column = |c: usize| &m.values[c * rows..(c + 1) * rows];
    let (ids, xs, ys, thetas) = (column(0), column(1), column(2), column(3));
    let mut people = Vec::with_capacity(rows);
    for r in 0..rows {
        let row_at = Place::element(path, format!("{name} row {}", r + 1));
        let id = id_from(ids[r], &row_at)?;
        let metres = |v: f64, what: &str| {
            let m = (v / CM_PER_M) as f32;
            if m.is_finite() {
                Ok(m)
            } else {
                Err(DataError::NonFinite { at: row_at.clone(), what: format!("{what} of id {id}"), value: v })
            }
        };
        let (x, y) = (metres(xs[r], "x")?, metres(ys[r], "y")?);
        if !thetas[r].is_finite() {
            let what = format!("theta of id {id}");
            return Err(DataError::NonFinite { at: row_at, what, value: thetas[r] });
        }
        people.push(Person::new(id, x, y, wrap_to_f32(thetas[r])));
    }
    check_people(&people, &at)?;
    Ok(people)
}

/// The groups of `GTgroups` cell `g` (0-based): a cell array of id vectors (an empty numeric array
/// means none).
fn frame_groups(cell: &MatVariable, path: &Path, g: usize) -> Result<Vec<Vec<u32>>, DataError> {
    let element = format!("GTgroups{{{}}}", g + 1);
    let members = match cell {
        MatVariable::CellArray(c) => &c.value,
        MatVariable::NumericArray(a) if a.value.is_empty() => return Ok(Vec::new()),
        other => {
            return Err(DataError::MatVariable {
                at: Place::element(path, &element),
                problem: format!("is {}, expected a cell array of id vectors", kind(other)),
            });
        }
    };
    let mut groups = Vec::with_capacity(members.len());
    for (k, member) in members.iter().enumerate() {
        let group_at = Place::element(path, format!("{element}{{{}}}", k + 1));
        let ids = numbers(member, || group_at.clone())?;
        if ids.dims.iter().filter(|&&d| d > 1).count() > 1 {
            return Err(DataError::MatVariable {
                at: group_at,
                problem: format!("is {:?}, expected a vector of ids", ids.dims),
            });
        }
        let group = ids.values.iter().map(|&v| id_from(v, &group_at)).collect::<Result<Vec<u32>, _>>()?;
        groups.push(group);
    }
    Ok(groups)
}
