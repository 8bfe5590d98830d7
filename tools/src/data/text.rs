//! The SALSA / CocktailParty text format: `features.txt` and `groups.txt` in one folder.
//!
//! `features.txt`: one frame per line, `t  ID_<n> x y [theta_head] theta_body  ID_<n> ...`. SALSA has five
//! fields per person (`ID x y theta_head theta_body`), `cocktail_party/text` four (`ID x y theta`). The
//! width is decided once per file from where the `ID_` tokens are (a token count alone is ambiguous:
//! 20 fields are 4 people of 5 or 5 people of 4); a record of another width is an error.
//! `groups.txt`: `t < ID_a ID_b > < ID_c > ...`, joined to the features on `t` (equal within 1e-6 s), not on
//! line order. Feature frames without a groups line keep `groups: None`.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

use std::path::Path;

use sang_perception::Person;

use super::error::read_text;
use super::{check_people, complete_groups, wrap_to_f32, AnnotatedFrame, Dataset, GroupChecks, Loaded};
use super::{DataError, Place};

/// Timestamps of a groups line and a features line are the same instant when this close, in seconds.
pub const TIME_TOLERANCE_S: f64 = 1e-6;

/// Reads `dir/features.txt` and `dir/groups.txt` with the default checks: unknown group members are
/// errors, a redundant group of one (SALSA-PS has three) is dropped with a note.
pub fn read_dir(dir: &Path) -> Result<Loaded, DataError> {
    read_dir_with(dir, GroupChecks { drop_unknown_ids: false, drop_redundant_singletons: true })
}

/// [`read_dir`] with explicit group checks.
pub fn read_dir_with(dir: &Path, checks: GroupChecks) -> Result<Loaded, DataError> {
    read_files(&dir.join("features.txt"), &dir.join("groups.txt"), checks, &dir.display().to_string())
}

/// Reads a features file and a groups file, joined on `t`; `name` becomes the dataset's name.
pub fn read_files(
    features_path: &Path,
    groups_path: &Path,
    checks: GroupChecks,
    name: &str,
) -> Result<Loaded, DataError> {
    let features = parse_features(features_path, &read_text(features_path)?)?;
    let groups = parse_groups(groups_path, &read_text(groups_path)?)?;
    join(features, groups, features_path, groups_path, checks, name)
}

/// One line of `features.txt`.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureLine {
    /// 1-based line number.
    pub line: usize,
    pub t: f64,
    pub people: Vec<Person>,
}

/// One line of `groups.txt`, groups as written (not yet checked against the people).
#[derive(Debug, Clone, PartialEq)]
pub struct GroupsLine {
    pub line: usize,
    pub t: f64,
    pub groups: Vec<Vec<u32>>,
}

/// Non-blank lines as (1-based line number, tokens).
fn token_lines(content: &str) -> Vec<(usize, Vec<&str>)> {
    content
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.split_whitespace().collect::<Vec<_>>()))
        .filter(|(_, tokens)| !tokens.is_empty())
        .collect()
}

/// A token that starts a person record: it begins with a letter and is not a float literal such as
/// `nan` or `inf` (those are numbers, rejected later as non-finite). `1.2.3` is a bad number, not an id.
fn starts_record(token: &str) -> bool {
    token.starts_with(|c: char| c.is_ascii_alphabetic()) && token.parse::<f64>().is_err()
}

/// Parses `ID_<digits>` to its integer.
fn parse_id(token: &str, at: &Place) -> Result<u32, DataError> {
    let bad = || DataError::BadId { at: at.clone(), token: token.to_string() };
    let digits = token.strip_prefix("ID_").ok_or_else(bad)?;
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return Err(bad());
    }
    digits.parse::<u32>().map_err(|_| bad())
}

/// Parses a finite number; `what` names it in errors.
fn parse_number(token: &str, what: &str, at: &Place) -> Result<f64, DataError> {
    let value: f64 = token.parse().map_err(|_| DataError::BadNumber {
        at: at.clone(),
        what: what.to_string(),
        token: token.to_string(),
    })?;
    if !value.is_finite() {
        return Err(DataError::NonFinite { at: at.clone(), what: what.to_string(), value });
    }
    Ok(value)
}

/// A coordinate in metres, checked to stay finite as f32.
fn parse_coordinate(token: &str, what: &str, at: &Place) -> Result<f32, DataError> {
    let value = parse_number(token, what, at)?;
    let narrowed = value as f32;
    if !narrowed.is_finite() {
        return Err(DataError::NonFinite { at: at.clone(), what: what.to_string(), value });
    }
    Ok(narrowed)
}

/// Parses `features.txt`.
pub fn parse_features(path: &Path, content: &str) -> Result<Vec<FeatureLine>, DataError> {
    let lines = token_lines(content);
    if lines.is_empty() {
        return Err(DataError::EmptyFile { at: Place::file(path), what: "feature frames" });
    }

    // Split each line after `t` into records, each starting at an id token.
    let mut split: Vec<(usize, &str, Vec<&[&str]>)> = Vec::with_capacity(lines.len());
    for (line, tokens) in &lines {
        let at = Place::line(path, *line);
        let (t, rest) = match tokens.split_first() {
            Some(parts) => parts,
            None => continue,
        };
        if let Some(first) = rest.first() {
            if !starts_record(first) {
                return Err(DataError::BadId { at, token: (*first).to_string() });
            }
        }
        let mut records: Vec<&[&str]> = Vec::new();
        let mut start = 0;
        for i in 1..=rest.len() {
            if i == rest.len() || starts_record(rest[i]) {
                records.push(&rest[start..i]);
                start = i;
            }
        }
        split.push((*line, t, records));
    }

    // Decide the record width for the whole file: the more frequent of 5 and 4 (ties go to 5, so a
    // truncated 5-field record is reported as truncated rather than the file read as 4 fields).
    let count = |w: usize| split.iter().flat_map(|(_, _, r)| r.iter()).filter(|r| r.len() == w).count();
    let (fives, fours) = (count(5), count(4));
    let any_record = split.iter().any(|(_, _, r)| !r.is_empty());
    let width = if fives >= fours { 5 } else { 4 };
    if any_record && fives == 0 && fours == 0 {
        return Err(DataError::Malformed {
            at: Place::file(path),
            detail: "no person record has 4 fields (ID x y theta) or 5 (ID x y theta_head theta_body)"
                .to_string(),
        });
    }

    let mut frames: Vec<FeatureLine> = Vec::with_capacity(split.len());
    for (line, t_token, records) in split {
        let at = Place::line(path, line);
        let t = parse_number(t_token, "the timestamp", &at)?;
        if records.len() > sang_perception::MAX_PEOPLE {
            return Err(DataError::TooManyPeople {
                at,
                count: records.len(),
                max: sang_perception::MAX_PEOPLE,
            });
        }
        let mut people = Vec::with_capacity(records.len());
        for record in records {
            let (id_token, fields) = match record.split_first() {
                Some(parts) => parts,
                None => continue,
            };
            let id = parse_id(id_token, &at)?;
            if record.len() < width {
                return Err(DataError::TruncatedRecord {
                    at,
                    id: (*id_token).to_string(),
                    found: record.len(),
                    expected: width,
                });
            }
            if record.len() > width {
                return Err(DataError::Malformed {
                    at,
                    detail: format!(
                        "person record `{id_token}` has {} fields, but this file has {width} per person",
                        record.len()
                    ),
                });
            }
            let x = parse_coordinate(fields[0], &format!("x of {id_token}"), &at)?;
            let y = parse_coordinate(fields[1], &format!("y of {id_token}"), &at)?;
            let person = if width == 5 {
                let head = parse_number(fields[2], &format!("theta_head of {id_token}"), &at)?;
                let body = parse_number(fields[3], &format!("theta_body of {id_token}"), &at)?;
                Person::new(id, x, y, wrap_to_f32(body)).with_head(wrap_to_f32(head))
            } else {
                let theta = parse_number(fields[2], &format!("theta of {id_token}"), &at)?;
                Person::new(id, x, y, wrap_to_f32(theta))
            };
            people.push(person);
        }
        check_people(&people, &at)?;
        frames.push(FeatureLine { line, t, people });
    }

    // Two frames at one instant would make the join on `t` ambiguous.
    let mut by_time: Vec<&FeatureLine> = frames.iter().collect();
    by_time.sort_by(|a, b| a.t.total_cmp(&b.t).then(a.line.cmp(&b.line)));
    for pair in by_time.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        if b.t - a.t <= TIME_TOLERANCE_S {
            let (first, later) = if a.line < b.line { (a, b) } else { (b, a) };
            let at = Place::line(path, later.line);
            return Err(DataError::DuplicateTime { at, t: later.t, first_line: first.line });
        }
    }
    Ok(frames)
}

/// Parses `groups.txt`. Brackets may be glued to ids (`<ID_1 ID_2>`).
pub fn parse_groups(path: &Path, content: &str) -> Result<Vec<GroupsLine>, DataError> {
    let spaced = content.replace('<', " < ").replace('>', " > ");
    let lines = token_lines(&spaced);
    if lines.is_empty() {
        return Err(DataError::EmptyFile { at: Place::file(path), what: "groups lines" });
    }
    let mut out = Vec::with_capacity(lines.len());
    for (line, tokens) in lines {
        let at = Place::line(path, line);
        let (t_token, rest) = match tokens.split_first() {
            Some(parts) => parts,
            None => continue,
        };
        let t = parse_number(t_token, "the timestamp", &at)?;
        let mut groups = Vec::new();
        let mut open: Option<Vec<u32>> = None;
        for &token in rest {
            match token {
                "<" => {
                    if open.is_some() {
                        let detail = "`<` inside a group that is still open".to_string();
                        return Err(DataError::UnbalancedBrackets { at, detail });
                    }
                    open = Some(Vec::new());
                }
                ">" => match open.take() {
                    Some(group) => groups.push(group),
                    None => {
                        let detail = "`>` without a matching `<`".to_string();
                        return Err(DataError::UnbalancedBrackets { at, detail });
                    }
                },
                id_token => {
                    let id = parse_id(id_token, &at)?;
                    match open.as_mut() {
                        Some(group) => group.push(id),
                        None => {
                            let detail = format!("`{id_token}` outside `< >`");
                            return Err(DataError::UnbalancedBrackets { at, detail });
                        }
                    }
                }
            }
        }
        if open.is_some() {
            let detail = "a group is opened with `<` but never closed".to_string();
            return Err(DataError::UnbalancedBrackets { at, detail });
        }
        out.push(GroupsLine { line, t, groups });
    }
    Ok(out)
}

/// Joins groups lines to feature frames on `t` and completes the groups.
fn join(
    features: Vec<FeatureLine>,
    groups: Vec<GroupsLine>,
    features_path: &Path,
    groups_path: &Path,
    checks: GroupChecks,
    name: &str,
) -> Result<Loaded, DataError> {
    let mut notes = Vec::new();
    // Feature frame indices sorted by t, for a nearest-time lookup that does not assume line order.
    let mut by_time: Vec<usize> = (0..features.len()).collect();
    by_time.sort_by(|&a, &b| features[a].t.total_cmp(&features[b].t));

    let mut frames: Vec<AnnotatedFrame> =
        features.iter().map(|f| AnnotatedFrame { t: f.t, people: f.people.clone(), groups: None }).collect();
    let mut groups_line_of: Vec<Option<usize>> = vec![None; features.len()];
    let mut unmatched: Vec<usize> = Vec::new();
    for g in groups {
        let at = Place::line(groups_path, g.line);
        let pos = by_time.partition_point(|&i| features[i].t < g.t);
        let nearest = [pos.checked_sub(1), Some(pos)]
            .into_iter()
            .flatten()
            .filter_map(|p| by_time.get(p).copied())
            .filter(|&i| (features[i].t - g.t).abs() <= TIME_TOLERANCE_S)
            .min_by(|&a, &b| (features[a].t - g.t).abs().total_cmp(&(features[b].t - g.t).abs()));
        let Some(frame) = nearest else {
            unmatched.push(g.line);
            continue;
        };
        if let Some(first_line) = groups_line_of[frame] {
            return Err(DataError::DuplicateTime { at, t: g.t, first_line });
        }
        groups_line_of[frame] = Some(g.line);
        let complete = complete_groups(&features[frame].people, g.groups, checks, &at, &mut notes)?;
        frames[frame].groups = Some(complete);
    }

    if !unmatched.is_empty() {
        notes.push(format!(
            "{}: {} groups line(s) match no feature frame and were ignored (lines {:?})",
            groups_path.display(),
            unmatched.len(),
            unmatched
        ));
    }
    let without: Vec<usize> =
        features.iter().zip(&groups_line_of).filter(|(_, g)| g.is_none()).map(|(f, _)| f.line).collect();
    if !without.is_empty() {
        notes.push(format!(
            "{}: {} frame(s) have no groups line, left unannotated (lines {:?})",
            features_path.display(),
            without.len(),
            without
        ));
    }
    Ok(Loaded { dataset: Dataset { name: name.to_string(), frames, gcff_stride_m: None }, notes })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unwrapped_angles_are_wrapped() {
        let path = Path::new("features.txt");
        let frames = parse_features(path, "0.2 ID_001 1.0 2.0 9.6 -4.76\n").unwrap();
        let p = frames[0].people[0];
        // 9.6 - 4 pi and -4.76 + 2 pi.
        assert!((p.theta_head - (9.6 - 4.0 * std::f64::consts::PI) as f32).abs() < 1e-6, "{p:?}");
        assert!((p.theta - (-4.76 + 2.0 * std::f64::consts::PI) as f32).abs() < 1e-6, "{p:?}");
        assert!(p.has_head());
    }

    #[test]
    fn four_and_five_fields_are_told_apart_by_id_positions() {
        let path = Path::new("features.txt");
        // 20 fields after t: 4 people of 5 fields, not 5 of 4.
        let five = "1 ID_1 0 0 0 0 ID_2 1 0 0 0 ID_3 2 0 0 0 ID_4 3 0 0 0\n";
        assert_eq!(parse_features(path, five).unwrap()[0].people.len(), 4);
        let four = "1 ID_1 0 0 0 ID_2 1 0 0 ID_3 2 0 0 ID_4 3 0 0 ID_5 4 0 0\n";
        let people = &parse_features(path, four).unwrap()[0].people;
        assert_eq!(people.len(), 5);
        assert!(!people[0].has_head());
    }

    #[test]
    fn glued_brackets_parse() {
        let g = parse_groups(Path::new("groups.txt"), "3.2 <ID_1 ID_2><ID_3>\n").unwrap();
        assert_eq!(g[0].groups, vec![vec![1, 2], vec![3]]);
    }
}
