//! Frames as JSON lines (DESIGN.md, "Interchange formats"), one scene per line:
//! `{"t": 3.2, "people": [{"id": 4, "x": 1.2, "y": 0.5, "theta": 1.57, "theta_head": 1.4}], "groups": [[4, 7], [9]]}`
//! in metres and radians; `theta_head` and `groups` optional. Groupings output (`sang groups`) is the same
//! with only `t` and `groups`; [`read_predictions`] reads it.
//!
//! Unknown fields are rejected so a misspelt `theta_haed` is an error, not a silently missing head.
//! Times read back bit-exact only with serde_json's `float_roundtrip` feature (tools/Cargo.toml turns it
//! on); its default float parser can be one unit in the last place off for 17-digit numbers.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::Path;

use sang_perception::Person;
use serde::{Deserialize, Serialize};

use super::{check_people, complete_groups, AnnotatedFrame, DataError, GroupChecks, Place};

/// One predicted grouping: the frame's time and its groups of ids.
pub type Prediction = (f64, Vec<Vec<u32>>);

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PersonIn {
    id: u32,
    x: f64,
    y: f64,
    theta: f64,
    #[serde(default)]
    theta_head: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FrameIn {
    t: f64,
    #[serde(default)]
    people: Option<Vec<PersonIn>>,
    #[serde(default)]
    groups: Option<Vec<Vec<u32>>>,
}

// Written as f32 so serde_json prints the shortest text that reads back to the same f32 (`1.2`, not
// `1.2000000476837158`).
#[derive(Serialize)]
struct PersonOut {
    id: u32,
    x: f32,
    y: f32,
    theta: f32,
    #[serde(skip_serializing_if = "Option::is_none")]
    theta_head: Option<f32>,
}

#[derive(Serialize)]
struct FrameOut<'a> {
    t: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    people: Option<Vec<PersonOut>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    groups: Option<&'a [Vec<u32>]>,
}

/// Reads a frames file. Every line needs `people`; groups, when present, are checked and completed.
pub fn read_frames(path: &Path) -> Result<Vec<AnnotatedFrame>, DataError> {
    let file = File::open(path).map_err(|e| DataError::io(path, e))?;
    read_frames_from(BufReader::new(file), path)
}

/// [`read_frames`] from any reader (e.g. stdin); `source` names it in errors.
pub fn read_frames_from(
    reader: impl BufRead,
    source: impl AsRef<Path>,
) -> Result<Vec<AnnotatedFrame>, DataError> {
    let source = source.as_ref();
    let mut frames = Vec::new();
    for_each_record(reader, source, |record, at| {
        let Some(people_in) = record.people else {
            return Err(DataError::Json {
                at: at.clone(),
                detail: "missing field `people` (a groupings file? read it as predictions)".to_string(),
            });
        };
        let people = people_from(people_in, at)?;
        let groups = match record.groups {
            Some(g) => Some(complete_groups(&people, g, GroupChecks::STRICT, at, &mut Vec::new())?),
            None => None,
        };
        frames.push(AnnotatedFrame { t: record.t, people, groups });
        Ok(())
    })?;
    Ok(frames)
}

/// Reads a groupings file (`{"t": ..., "groups": [...]}` per line). A frames file with ground truth
/// reads too; then its groups are checked against its people.
pub fn read_predictions(path: &Path) -> Result<Vec<Prediction>, DataError> {
    let file = File::open(path).map_err(|e| DataError::io(path, e))?;
    read_predictions_from(BufReader::new(file), path)
}

/// [`read_predictions`] from any reader; `source` names it in errors.
pub fn read_predictions_from(
    reader: impl BufRead,
    source: impl AsRef<Path>,
) -> Result<Vec<Prediction>, DataError> {
    let source = source.as_ref();
    let mut predictions = Vec::new();
    for_each_record(reader, source, |record, at| {
        let Some(groups) = record.groups else {
            return Err(DataError::Json { at: at.clone(), detail: "missing field `groups`".to_string() });
        };
        let groups = match record.people {
            Some(people_in) => {
                let people = people_from(people_in, at)?;
                complete_groups(&people, groups, GroupChecks::STRICT, at, &mut Vec::new())?
            }
            None => {
                check_disjoint(&groups, at)?;
                groups.into_iter().filter(|g| !g.is_empty()).collect()
            }
        };
        predictions.push((record.t, groups));
        Ok(())
    })?;
    Ok(predictions)
}

/// Parses each non-blank line, failing with file:line on bad JSON, a bad schema or a non-finite time.
fn for_each_record(
    reader: impl BufRead,
    source: &Path,
    mut each: impl FnMut(FrameIn, &Place) -> Result<(), DataError>,
) -> Result<(), DataError> {
    let mut records = 0usize;
    for (i, line) in reader.lines().enumerate() {
        let at = Place::line(source, i + 1);
        let line = line.map_err(|e| DataError::Io { at: at.clone(), source: e })?;
        if line.trim().is_empty() {
            continue;
        }
        let record: FrameIn = serde_json::from_str(&line).map_err(|e| json_error(&e, &at))?;
        if !record.t.is_finite() {
            return Err(DataError::NonFinite { at, what: "t".to_string(), value: record.t });
        }
        each(record, &at)?;
        records += 1;
    }
    if records == 0 {
        return Err(DataError::EmptyFile { at: Place::file(source), what: "JSON lines" });
    }
    Ok(())
}

/// serde_json's message without its "at line 1" (each line is parsed alone), with the column kept.
fn json_error(e: &serde_json::Error, at: &Place) -> DataError {
    let message = e.to_string();
    let message = message.rsplit_once(" at line ").map_or(message.as_str(), |(m, _)| m);
    DataError::Json { at: at.clone(), detail: format!("{message} (column {})", e.column()) }
}

fn people_from(records: Vec<PersonIn>, at: &Place) -> Result<Vec<Person>, DataError> {
    let narrow = |value: f64, what: &str, id: u32| {
        let narrowed = value as f32;
        if narrowed.is_finite() {
            Ok(narrowed)
        } else {
            Err(DataError::NonFinite { at: at.clone(), what: format!("{what} of id {id}"), value })
        }
    };
    let mut people = Vec::with_capacity(records.len());
    for r in &records {
        let person = Person::new(
            r.id,
            narrow(r.x, "x", r.id)?,
            narrow(r.y, "y", r.id)?,
            narrow(r.theta, "theta", r.id)?,
        );
        people.push(match r.theta_head {
            Some(head) => person.with_head(narrow(head, "theta_head", r.id)?),
            None => person,
        });
    }
    check_people(&people, at)?;
    Ok(people)
}

/// Fails when an id is in two groups (predictions without people cannot be checked further).
fn check_disjoint(groups: &[Vec<u32>], at: &Place) -> Result<(), DataError> {
    for (g, group) in groups.iter().enumerate() {
        for (k, &id) in group.iter().enumerate() {
            let earlier = groups[..g].iter().find(|other| other.contains(&id));
            let repeated = group[..k].contains(&id).then_some(group);
            if let Some(first) = earlier.or(repeated) {
                return Err(DataError::IdInTwoGroups {
                    at: at.clone(),
                    id,
                    first: first.clone(),
                    second: group.clone(),
                });
            }
        }
    }
    Ok(())
}

fn invalid(message: String) -> std::io::Error {
    std::io::Error::new(std::io::ErrorKind::InvalidData, message)
}

/// Writes one JSON line; non-finite numbers are refused (JSON cannot hold them).
fn write_line<W: Write>(w: &mut W, frame: &FrameOut<'_>) -> std::io::Result<()> {
    if !frame.t.is_finite() {
        return Err(invalid(format!("t = {} is not finite", frame.t)));
    }
    for p in frame.people.iter().flatten() {
        let finite = [p.x, p.y, p.theta, p.theta_head.unwrap_or(0.0)].iter().all(|v| v.is_finite());
        if !finite {
            return Err(invalid(format!("person {} at t = {} has a non-finite value", p.id, frame.t)));
        }
    }
    serde_json::to_writer(&mut *w, frame).map_err(std::io::Error::other)?;
    w.write_all(b"\n")
}

/// Writes frames as JSON lines (`theta_head` only where set, `groups` only where annotated).
pub fn write_frames<W: Write>(mut w: W, frames: &[AnnotatedFrame]) -> std::io::Result<()> {
    for f in frames {
        let people = f
            .people
            .iter()
            .map(|p| PersonOut {
                id: p.id,
                x: p.x,
                y: p.y,
                theta: p.theta,
                theta_head: p.has_head().then_some(p.theta_head),
            })
            .collect();
        write_line(&mut w, &FrameOut { t: f.t, people: Some(people), groups: f.groups.as_deref() })?;
    }
    w.flush()
}

/// [`write_frames`] to a file, created or truncated.
pub fn write_frames_to_path(path: &Path, frames: &[AnnotatedFrame]) -> Result<(), DataError> {
    let file = File::create(path).map_err(|e| DataError::io(path, e))?;
    write_frames(BufWriter::new(file), frames).map_err(|e| DataError::Io { at: Place::file(path), source: e })
}

/// Writes one grouping line `{"t": ..., "groups": [...]}` (for streaming output).
pub fn write_grouping<W: Write>(w: &mut W, t: f64, groups: &[Vec<u32>]) -> std::io::Result<()> {
    write_line(w, &FrameOut { t, people: None, groups: Some(groups) })
}

/// Writes groupings as JSON lines, the format [`read_predictions`] reads.
pub fn write_predictions<W: Write>(mut w: W, predictions: &[Prediction]) -> std::io::Result<()> {
    for (t, groups) in predictions {
        write_grouping(&mut w, *t, groups)?;
    }
    w.flush()
}
