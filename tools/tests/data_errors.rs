//! Every error path of the dataset readers, on small files written to a temporary folder: the error is
//! the expected one and its message names the file and (for text) the 1-based line.

use std::fs;
use std::ops::Deref;
use std::path::{Path, PathBuf};

use matrw::{CellArray, MatFile, MatVariable, MatlabType, NumericArray};
use sang_tools::data::{self, gcff, jsonl, text, AnnotatedFrame, DataError, GroupChecks};

/// A fresh, empty folder unique to this process and test, removed when dropped.
struct TempDir(PathBuf);

impl Deref for TempDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = fs::remove_dir_all(&self.0);
    }
}

fn temp_dir(name: &str) -> TempDir {
    let dir = std::env::temp_dir().join(format!("sang-data-errors-{}-{name}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    TempDir(dir)
}

/// A file in its own [`TempDir`].
struct TempFile {
    path: PathBuf,
    _dir: TempDir,
}

impl Deref for TempFile {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.path
    }
}

/// A text dataset folder with the given files (`None` leaves a file out).
fn text_dir(name: &str, features: Option<&str>, groups: Option<&str>) -> TempDir {
    let dir = temp_dir(name);
    if let Some(f) = features {
        fs::write(dir.join("features.txt"), f).unwrap();
    }
    if let Some(g) = groups {
        fs::write(dir.join("groups.txt"), g).unwrap();
    }
    dir
}

fn text_error(name: &str, features: &str, groups: &str) -> (TempDir, DataError) {
    let dir = text_dir(name, Some(features), Some(groups));
    match text::read_dir(&dir) {
        Ok(loaded) => panic!("{name}: expected an error, read {:?}", loaded.dataset.frames),
        Err(e) => (dir, e),
    }
}

fn assert_names_line(e: &DataError, file: &Path, line: usize) {
    let msg = e.to_string();
    let want = format!("{}:{line}:", file.display());
    assert!(msg.contains(&want), "message `{msg}` should name `{want}`");
}

fn assert_names_file(e: &DataError, file: &Path) {
    let msg = e.to_string();
    assert!(msg.contains(&file.display().to_string()), "message `{msg}` should name {}", file.display());
}

const TWO_PEOPLE: &str = "0.2 ID_1 1 2 0.1 0.2 ID_2 3 4 0.5 0.6\n";
const GROUPS_OK: &str = "0.2 < ID_1 ID_2 >\n";

// ---------------------------------------------------------------- text format

#[test]
fn truncated_person_record() {
    let features = format!("{TWO_PEOPLE}3.2 ID_1 1 2 0.1 0.2 ID_2 3 4\n");
    let (dir, e) = text_error("truncated", &features, GROUPS_OK);
    assert!(matches!(e, DataError::TruncatedRecord { found: 3, expected: 5, .. }), "{e}");
    assert_names_line(&e, &dir.join("features.txt"), 2);
    assert!(e.to_string().contains("ID_2"), "{e}");
}

#[test]
fn record_wider_than_the_file() {
    let later = TWO_PEOPLE.replace("0.2", "3.2");
    let features = format!("{TWO_PEOPLE}{later}6.2 ID_1 1 2 3 4 5 6\n");
    let (dir, e) = text_error("wider", &features, GROUPS_OK);
    assert!(matches!(e, DataError::Malformed { .. }), "{e}");
    assert_names_line(&e, &dir.join("features.txt"), 3);
}

#[test]
fn bad_number_shows_the_token() {
    let (dir, e) = text_error("bad-number", "0.2 ID_1 1 2x 0.1 0.2\n", GROUPS_OK);
    assert!(matches!(e, DataError::BadNumber { .. }), "{e}");
    assert_names_line(&e, &dir.join("features.txt"), 1);
    assert!(e.to_string().contains("`2x`"), "{e}");

    let (dir, e) = text_error("bad-time", TWO_PEOPLE, "0.2 < ID_1 > \n0,5 < ID_2 >\n");
    assert!(matches!(e, DataError::BadNumber { .. }), "{e}");
    assert_names_line(&e, &dir.join("groups.txt"), 2);
    assert!(e.to_string().contains("`0,5`"), "{e}");
}

#[test]
fn bad_id_token() {
    let (dir, e) = text_error("bad-id", "0.2 ID_1 1 2 0.1 0.2 IDX_2 3 4 0.5 0.6\n", GROUPS_OK);
    assert!(matches!(e, DataError::BadId { .. }), "{e}");
    assert_names_line(&e, &dir.join("features.txt"), 1);
    assert!(e.to_string().contains("`IDX_2`"), "{e}");

    let (dir, e) = text_error("bad-id-digits", "0.2 ID_1a 1 2 0.1 0.2\n", GROUPS_OK);
    assert!(matches!(e, DataError::BadId { .. }), "{e}");
    assert_names_line(&e, &dir.join("features.txt"), 1);

    let (dir, e) = text_error("bad-id-groups", TWO_PEOPLE, "0.2 < ID_1 ID_ >\n");
    assert!(matches!(e, DataError::BadId { .. }), "{e}");
    assert_names_line(&e, &dir.join("groups.txt"), 1);
}

#[test]
fn unknown_id_in_a_group() {
    let (dir, e) = text_error("unknown-id", TWO_PEOPLE, "0.2 < ID_1 ID_9 >\n");
    assert!(matches!(e, DataError::UnknownGroupId { id: 9, .. }), "{e}");
    assert_names_line(&e, &dir.join("groups.txt"), 1);
}

#[test]
fn duplicate_id_in_a_frame() {
    let (dir, e) = text_error("dup-id", "0.2 ID_1 1 2 0.1 0.2 ID_001 3 4 0.5 0.6\n", GROUPS_OK);
    assert!(matches!(e, DataError::DuplicateId { id: 1, .. }), "{e}");
    assert_names_line(&e, &dir.join("features.txt"), 1);
}

#[test]
fn id_in_two_groups() {
    let features = "0.2 ID_1 1 2 0 0 ID_2 3 4 0 0 ID_3 5 6 0 0\n";
    let (dir, e) = text_error("two-groups", features, "0.2 < ID_1 ID_2 > < ID_2 ID_3 >\n");
    assert!(matches!(e, DataError::IdInTwoGroups { id: 2, .. }), "{e}");
    assert_names_line(&e, &dir.join("groups.txt"), 1);

    let (dir, e) = text_error("twice-in-one", features, "0.2 < ID_1 ID_1 >\n");
    assert!(matches!(e, DataError::IdInTwoGroups { id: 1, .. }), "{e}");
    assert_names_line(&e, &dir.join("groups.txt"), 1);
}

#[test]
fn redundant_singleton_is_dropped_with_a_note_unless_strict() {
    let features = "0.2 ID_1 1 2 0 0 ID_2 3 4 0 0 ID_3 5 6 0 0\n";
    let dir = text_dir("redundant", Some(features), Some("0.2 < ID_1 ID_2 > < ID_2 >\n"));
    let loaded = text::read_dir(&dir).unwrap();
    assert_eq!(loaded.dataset.frames[0].groups, Some(vec![vec![1, 2], vec![3]]));
    assert_eq!(loaded.notes.len(), 1, "{:?}", loaded.notes);
    assert!(loaded.notes[0].contains("groups.txt:1"), "{:?}", loaded.notes);

    let e = text::read_dir_with(&dir, GroupChecks::STRICT).unwrap_err();
    assert!(matches!(e, DataError::IdInTwoGroups { id: 2, .. }), "{e}");
    assert_names_line(&e, &dir.join("groups.txt"), 1);
}

#[test]
fn groups_line_without_a_frame_is_not_an_error() {
    let features = format!("{TWO_PEOPLE}3.2 ID_1 1 2 0.1 0.2 ID_2 3 4 0.5 0.6\n");
    // 3.2 has no groups line; 99 matches no frame; 0.2000000001 is 0.2 within the tolerance.
    let dir = text_dir("join", Some(&features), Some("99 < ID_1 >\n0.2000000001 < ID_2 >\n"));
    let loaded = text::read_dir(&dir).unwrap();
    let frames = &loaded.dataset.frames;
    assert_eq!(frames.len(), 2);
    assert_eq!(frames[0].groups, Some(vec![vec![2], vec![1]]), "completed with a singleton");
    assert_eq!(frames[1].groups, None);
    assert!(loaded.notes.iter().any(|n| n.contains("match no feature frame")), "{:?}", loaded.notes);
    assert!(loaded.notes.iter().any(|n| n.contains("no groups line")), "{:?}", loaded.notes);
}

#[test]
fn duplicate_timestamps() {
    let features = format!("{TWO_PEOPLE}{TWO_PEOPLE}");
    let (dir, e) = text_error("dup-time", &features, GROUPS_OK);
    assert!(matches!(e, DataError::DuplicateTime { first_line: 1, .. }), "{e}");
    assert_names_line(&e, &dir.join("features.txt"), 2);

    let (dir, e) = text_error("dup-time-groups", TWO_PEOPLE, "0.2 < ID_1 >\n\n0.2 < ID_2 >\n");
    assert!(matches!(e, DataError::DuplicateTime { first_line: 1, .. }), "{e}");
    assert_names_line(&e, &dir.join("groups.txt"), 3);
}

#[test]
fn empty_files() {
    let (dir, e) = text_error("empty-features", "  \n\n", GROUPS_OK);
    assert!(matches!(e, DataError::EmptyFile { .. }), "{e}");
    assert_names_file(&e, &dir.join("features.txt"));

    let (dir, e) = text_error("empty-groups", TWO_PEOPLE, "");
    assert!(matches!(e, DataError::EmptyFile { .. }), "{e}");
    assert_names_file(&e, &dir.join("groups.txt"));
}

#[test]
fn unbalanced_brackets() {
    let cases = [
        ("open", "0.2 < ID_1 ID_2\n"),
        ("close", "0.2 ID_1 >\n"),
        ("nested", "0.2 < ID_1 < ID_2 > >\n"),
        ("outside", "0.2 < ID_1 > ID_2\n"),
        ("stray-close", "0.2 < ID_1 > >\n"),
    ];
    for (name, groups) in cases {
        let groups = format!("{GROUPS_OK}{groups}").replace("\n0.2", "\n3.2");
        let features = format!("{TWO_PEOPLE}{}", TWO_PEOPLE.replace("0.2", "3.2"));
        let (dir, e) = text_error(&format!("unbalanced-{name}"), &features, &groups);
        assert!(matches!(e, DataError::UnbalancedBrackets { .. }), "{name}: {e}");
        assert_names_line(&e, &dir.join("groups.txt"), 2);
    }
}

#[test]
fn non_finite_values() {
    let (dir, e) = text_error("nan", "0.2 ID_1 nan 2 0.1 0.2\n", GROUPS_OK);
    assert!(matches!(e, DataError::NonFinite { .. }), "{e}");
    assert_names_line(&e, &dir.join("features.txt"), 1);

    let (dir, e) = text_error("inf-time", "inf ID_1 1 2 0.1 0.2\n", GROUPS_OK);
    assert!(matches!(e, DataError::NonFinite { .. }), "{e}");
    assert_names_line(&e, &dir.join("features.txt"), 1);

    // Finite as f64 but not as f32.
    let (dir, e) = text_error("huge", "0.2 ID_1 1e39 2 0.1 0.2\n", GROUPS_OK);
    assert!(matches!(e, DataError::NonFinite { .. }), "{e}");
    assert_names_line(&e, &dir.join("features.txt"), 1);
}

#[test]
fn too_many_people() {
    let n = sang_perception::MAX_PEOPLE + 1;
    let records: String = (1..=n).map(|i| format!(" ID_{i} {i} 0 0 0")).collect();
    let (dir, e) = text_error("crowd", &format!("0.2{records}\n"), GROUPS_OK);
    assert!(matches!(e, DataError::TooManyPeople { count, .. } if count == n), "{e}");
    assert_names_line(&e, &dir.join("features.txt"), 1);
}

#[test]
fn missing_files() {
    let dir = text_dir("missing-groups", Some(TWO_PEOPLE), None);
    let e = text::read_dir(&dir).unwrap_err();
    assert!(matches!(e, DataError::MissingFile { .. }), "{e}");
    assert_names_file(&e, &dir.join("groups.txt"));

    let path = temp_dir("missing-jsonl").join("nope.jsonl");
    let e = data::load(path.to_str().unwrap()).unwrap_err();
    assert!(e.to_string().contains(&path.display().to_string()), "{e}");
    let e = jsonl::read_frames(&path).unwrap_err();
    assert!(matches!(e, DataError::MissingFile { .. }), "{e}");
}

#[test]
fn unknown_folder_format() {
    let dir = temp_dir("no-format");
    let e = data::resolve::read_folder(&dir).unwrap_err();
    assert!(matches!(e, DataError::UnknownFormat { .. }), "{e}");
    assert_names_file(&e, &dir);
}

#[test]
fn unknown_dataset_name_lists_the_known_ones() {
    let e = data::load("salsa-pss").unwrap_err().to_string();
    for name in ["salsa-ps", "salsa-cpp", "`salsa`", "cocktail-party", "synth", "synthetic"] {
        assert!(e.contains(name), "`{e}` should list {name}");
    }
    let e = data::load("synthetic:seven").unwrap_err().to_string();
    assert!(e.contains("synthetic:seven"), "{e}");
}

#[test]
fn text_reads_four_fields_without_head_and_wraps_angles() {
    let features = "1.5 ID_003 0.5 1.5 9.6 ID_0010 2 3 -4.76\n";
    let dir = text_dir("four-fields", Some(features), Some("1.5 < ID_003 ID_0010 >\n"));
    let frame = &text::read_dir(&dir).unwrap().dataset.frames[0];
    let (a, b) = (frame.people[0], frame.people[1]);
    assert_eq!((a.id, b.id), (3, 10));
    assert!(!a.has_head() && !b.has_head());
    assert!((a.theta - (9.6 - 4.0 * std::f32::consts::PI)).abs() < 1e-5, "{a:?}");
    assert!((b.theta - (-4.76 + 2.0 * std::f32::consts::PI)).abs() < 1e-5, "{b:?}");
    assert_eq!(frame.groups, Some(vec![vec![3, 10]]));
}

// ---------------------------------------------------------------- frames JSON lines

fn jsonl_file(name: &str, content: &str) -> TempFile {
    let dir = temp_dir(name);
    let path = dir.join("frames.jsonl");
    fs::write(&path, content).unwrap();
    TempFile { path, _dir: dir }
}

const FRAME_OK: &str =
    r#"{"t": 0.5, "people": [{"id": 4, "x": 1.2, "y": 0.5, "theta": 1.57}], "groups": [[4]]}"#;

#[test]
fn json_syntax_error_names_the_line() {
    let path = jsonl_file("json-syntax", &format!("{FRAME_OK}\n{{\"t\": 1,\n"));
    let e = jsonl::read_frames(&path).unwrap_err();
    assert!(matches!(e, DataError::Json { .. }), "{e}");
    assert_names_line(&e, &path, 2);
}

#[test]
fn json_schema_errors_name_the_line() {
    let cases = [
        ("type", r#"{"t": "soon", "people": []}"#),
        ("unknown-field", r#"{"t": 1, "people": [{"id": 1, "x": 0, "y": 0, "theta": 0, "theta_haed": 1}]}"#),
        ("missing-t", r#"{"people": []}"#),
        ("negative-id", r#"{"t": 1, "people": [{"id": -1, "x": 0, "y": 0, "theta": 0}]}"#),
        ("no-people", r#"{"t": 1, "groups": [[1]]}"#),
    ];
    for (name, line) in cases {
        let path = jsonl_file(&format!("json-{name}"), &format!("{FRAME_OK}\n\n{line}\n"));
        let e = jsonl::read_frames(&path).unwrap_err();
        assert!(matches!(e, DataError::Json { .. }), "{name}: {e}");
        assert_names_line(&e, &path, 3);
    }
}

#[test]
fn json_frame_checks() {
    type Case = (&'static str, &'static str, fn(&DataError) -> bool);
    let cases: [Case; 5] = [
        (
            "dup-id",
            r#"{"t": 1, "people": [{"id": 1, "x": 0, "y": 0, "theta": 0}, {"id": 1, "x": 1, "y": 0, "theta": 0}]}"#,
            |e| matches!(e, DataError::DuplicateId { id: 1, .. }),
        ),
        (
            "unknown-group-id",
            r#"{"t": 1, "people": [{"id": 1, "x": 0, "y": 0, "theta": 0}], "groups": [[1, 2]]}"#,
            |e| matches!(e, DataError::UnknownGroupId { id: 2, .. }),
        ),
        (
            "two-groups",
            r#"{"t": 1, "people": [{"id": 1, "x": 0, "y": 0, "theta": 0}], "groups": [[1], [1]]}"#,
            |e| matches!(e, DataError::IdInTwoGroups { id: 1, .. }),
        ),
        ("huge", r#"{"t": 1, "people": [{"id": 1, "x": 1e39, "y": 0, "theta": 0}]}"#, |e| {
            matches!(e, DataError::NonFinite { .. })
        }),
        ("time-overflow", r#"{"t": 1e400, "people": []}"#, |e| matches!(e, DataError::Json { .. })),
    ];
    for (name, line, expected) in cases {
        let path = jsonl_file(&format!("json-check-{name}"), &format!("{FRAME_OK}\n{line}\n"));
        let e = jsonl::read_frames(&path).unwrap_err();
        assert!(expected(&e), "{name}: {e}");
        assert_names_line(&e, &path, 2);
    }

    let people: Vec<String> = (0..=sang_perception::MAX_PEOPLE)
        .map(|i| format!(r#"{{"id": {i}, "x": {i}, "y": 0, "theta": 0}}"#))
        .collect();
    let path = jsonl_file("json-crowd", &format!("{{\"t\": 1, \"people\": [{}]}}\n", people.join(", ")));
    let e = jsonl::read_frames(&path).unwrap_err();
    assert!(matches!(e, DataError::TooManyPeople { .. }), "{e}");
    assert_names_line(&e, &path, 1);
}

#[test]
fn json_empty_file() {
    let path = jsonl_file("json-empty", "\n  \n");
    let e = jsonl::read_frames(&path).unwrap_err();
    assert!(matches!(e, DataError::EmptyFile { .. }), "{e}");
    assert_names_file(&e, &path);
}

#[test]
fn predictions_round_trip_and_checks() {
    let predictions = vec![
        (0.5, vec![vec![4, 7], vec![9]]),
        (3.2000200000000003, vec![vec![1]]),
        (9.200019999999999, vec![]),
    ];
    let mut buf = Vec::new();
    jsonl::write_predictions(&mut buf, &predictions).unwrap();
    let text = String::from_utf8(buf).unwrap();
    assert!(text.starts_with(r#"{"t":0.5,"groups":[[4,7],[9]]}"#), "{text}");
    let path = jsonl_file("predictions", &text);
    assert_eq!(jsonl::read_predictions(&path).unwrap(), predictions);
    // A frames file with ground truth reads as predictions too; a predictions file is not frames.
    assert_eq!(
        jsonl::read_predictions(&jsonl_file("pred-frames", FRAME_OK)).unwrap(),
        vec![(0.5, vec![vec![4]])]
    );
    assert!(matches!(jsonl::read_frames(&path), Err(DataError::Json { .. })));

    let path = jsonl_file(
        "pred-two-groups",
        "{\"t\": 1, \"groups\": [[1, 2]]}\n{\"t\": 2, \"groups\": [[1], [2, 1]]}\n",
    );
    let e = jsonl::read_predictions(&path).unwrap_err();
    assert!(matches!(e, DataError::IdInTwoGroups { id: 1, .. }), "{e}");
    assert_names_line(&e, &path, 2);
}

#[test]
fn frames_round_trip_and_writer_refuses_nan() {
    use sang_perception::Person;
    let frames = vec![
        AnnotatedFrame {
            t: 0.2,
            people: vec![Person::new(1, 1.2, 0.5, 1.57).with_head(1.4), Person::new(2, -3.0, 7.25, 9.6)],
            groups: Some(vec![vec![2], vec![1]]),
        },
        // 17 significant digits: needs serde_json's `float_roundtrip` to read back exactly.
        AnnotatedFrame { t: 9.200019999999999, people: vec![], groups: None },
    ];
    let mut buf = Vec::new();
    jsonl::write_frames(&mut buf, &frames).unwrap();
    let text = String::from_utf8(buf).unwrap();
    assert!(text.contains(r#""x":1.2,"y":0.5"#), "shortest f32 text: {text}");
    assert!(!text.lines().nth(1).unwrap().contains("groups"), "{text}");
    let path = jsonl_file("round-trip", &text);
    assert_eq!(jsonl::read_frames(&path).unwrap(), frames);

    let bad = vec![AnnotatedFrame { t: 1.0, people: vec![Person::new(1, f32::NAN, 0.0, 0.0)], groups: None }];
    assert!(jsonl::write_frames(Vec::new(), &bad).is_err());
}

// ---------------------------------------------------------------- GCFF .mat

fn numeric(dims: Vec<usize>, value: MatlabType) -> MatVariable {
    MatVariable::NumericArray(NumericArray::new(dims, value, None).unwrap())
}

fn cell_row(cells: Vec<MatVariable>) -> MatVariable {
    MatVariable::CellArray(CellArray::new(vec![1, cells.len()], cells).unwrap())
}

/// An N x 4 `[id x y theta]` double matrix, column-major as MATLAB stores it.
fn feature_rows(rows: &[[f64; 4]]) -> MatVariable {
    let n = rows.len();
    let mut values = vec![0.0; n * 4];
    for (r, row) in rows.iter().enumerate() {
        for (c, v) in row.iter().enumerate() {
            values[c * n + r] = *v;
        }
    }
    numeric(vec![n, 4], MatlabType::F64(values))
}

fn save(path: &Path, vars: Vec<(&str, MatVariable)>) {
    let mut mat = MatFile::new();
    for (name, var) in vars {
        mat.insert(name, var);
    }
    matrw::save_matfile_v7(path.to_str().unwrap(), mat, false).unwrap();
}

/// A two-frame GCFF folder in CocktailParty's element types (int64/uint64 microsecond timestamps);
/// frame 2 (ids 1, 2, 3) is annotated with `gt_ids` as its only group.
fn gcff_dir(name: &str, gt_ids: &[f64]) -> TempDir {
    let dir = temp_dir(name);
    let frame1 = feature_rows(&[[1.0, 100.0, 200.0, 0.5]]);
    let frame2 = feature_rows(&[[1.0, 150.0, 250.0, 3.5], [2.0, 300.0, 50.0, -1.0], [3.0, 0.0, 0.0, 0.0]]);
    save(
        &dir.join("features.mat"),
        vec![
            ("features", cell_row(vec![frame1, frame2])),
            (
                "timestamp",
                numeric(vec![1, 2], MatlabType::I64(vec![1_275_403_283_290_866, 1_275_403_283_357_610])),
            ),
        ],
    );
    let group = numeric(vec![1, gt_ids.len()], MatlabType::F64(gt_ids.to_vec()));
    save(
        &dir.join("groundtruth.mat"),
        vec![
            ("GTgroups", cell_row(vec![cell_row(vec![group])])),
            ("GTtimestamp", numeric(vec![1, 1], MatlabType::U64(vec![1_275_403_283_357_600]))),
        ],
    );
    save(&dir.join("settings_gc.mat"), vec![("stride", numeric(vec![1, 1], MatlabType::U8(vec![70])))]);
    dir
}

#[test]
fn gcff_reads_int64_microseconds_and_centimetres() {
    let dir = gcff_dir("gcff-ok", &[2.0, 1.0]);
    let loaded = gcff::read_dir(&dir).unwrap();
    let d = &loaded.dataset;
    assert_eq!(d.frames.len(), 1);
    let f = &d.frames[0];
    assert!((f.t - 1_275_403_283.357_61).abs() < 1e-6, "nearest feature frame's time in seconds: {}", f.t);
    assert_eq!(f.people.len(), 3);
    assert!((f.people[0].x - 1.5).abs() < 1e-6 && (f.people[1].y - 0.5).abs() < 1e-6, "{:?}", f.people);
    assert!((f.people[0].theta - (3.5 - 2.0 * std::f32::consts::PI)).abs() < 1e-6, "wrapped");
    assert_eq!(f.groups, Some(vec![vec![2, 1], vec![3]]));
    assert_eq!(d.gcff_stride_m, Some(0.7));
    assert_eq!(loaded.notes.len(), 1, "the 10 us gap is noted: {:?}", loaded.notes);
}

#[test]
fn gcff_unknown_group_id_is_an_error_when_strict_and_a_note_by_default() {
    let dir = gcff_dir("gcff-unknown", &[1.0, 9.0]);
    let e = gcff::read_dir_with(&dir, GroupChecks::STRICT).unwrap_err();
    assert!(matches!(e, DataError::UnknownGroupId { id: 9, .. }), "{e}");
    assert!(e.to_string().contains("groundtruth.mat, GTgroups{1}"), "{e}");
    let loaded = gcff::read_dir(&dir).unwrap();
    assert_eq!(loaded.dataset.frames[0].groups, Some(vec![vec![1], vec![2], vec![3]]));
    assert!(loaded.notes.iter().any(|n| n.contains("9")), "{:?}", loaded.notes);
}

#[test]
fn gcff_bad_id() {
    let dir = gcff_dir("gcff-bad-id", &[1.5]);
    let e = gcff::read_dir(&dir).unwrap_err();
    assert!(matches!(e, DataError::BadId { .. }), "{e}");
    assert!(e.to_string().contains("GTgroups{1}{1}"), "{e}");
}

#[test]
fn gcff_missing_variable_names_file_and_variable() {
    let dir = gcff_dir("gcff-missing-var", &[1.0]);
    save(
        &dir.join("features.mat"),
        vec![("features", cell_row(vec![feature_rows(&[[1.0, 0.0, 0.0, 0.0]])]))],
    );
    let e = gcff::read_dir(&dir).unwrap_err();
    assert!(matches!(e, DataError::MatVariable { .. }), "{e}");
    let msg = e.to_string();
    assert!(msg.contains("features.mat, timestamp: missing (the file has: features)"), "{msg}");
}

#[test]
fn gcff_wrong_type_and_shape() {
    let dir = gcff_dir("gcff-wrong-type", &[1.0]);
    let stamps = numeric(vec![1, 1], MatlabType::F64(vec![1.0]));
    save(
        &dir.join("features.mat"),
        vec![("features", feature_rows(&[[1.0, 0.0, 0.0, 0.0]])), ("timestamp", stamps.clone())],
    );
    let e = gcff::read_dir(&dir).unwrap_err();
    assert!(matches!(e, DataError::MatVariable { .. }), "{e}");
    assert!(e.to_string().contains("features.mat, features: is double, expected a cell array"), "{e}");

    let three_columns = numeric(vec![1, 3], MatlabType::F64(vec![1.0, 0.0, 0.0]));
    save(&dir.join("features.mat"), vec![("features", cell_row(vec![three_columns])), ("timestamp", stamps)]);
    save(
        &dir.join("groundtruth.mat"),
        vec![
            ("GTgroups", cell_row(vec![cell_row(vec![numeric(vec![1, 1], MatlabType::F64(vec![1.0]))])])),
            ("GTtimestamp", numeric(vec![1, 1], MatlabType::F64(vec![1.0]))),
        ],
    );
    let e = gcff::read_dir(&dir).unwrap_err();
    assert!(matches!(e, DataError::MatVariable { .. }), "{e}");
    assert!(e.to_string().contains("features.mat, features{1}: is [1, 3], expected N x 4"), "{e}");

    let dir = gcff_dir("gcff-wrong-length", &[1.0]);
    save(
        &dir.join("groundtruth.mat"),
        vec![
            ("GTgroups", cell_row(vec![cell_row(vec![])])),
            ("GTtimestamp", numeric(vec![1, 2], MatlabType::F64(vec![1.0, 2.0]))),
        ],
    );
    let e = gcff::read_dir(&dir).unwrap_err();
    assert!(e.to_string().contains("groundtruth.mat, GTtimestamp: has 2 elements"), "{e}");
}

#[test]
fn gcff_non_finite_coordinate() {
    let dir = gcff_dir("gcff-nan", &[1.0]);
    save(
        &dir.join("features.mat"),
        vec![
            ("features", cell_row(vec![feature_rows(&[[1.0, f64::NAN, 0.0, 0.0]])])),
            ("timestamp", numeric(vec![1, 1], MatlabType::I64(vec![1_275_403_283_357_610]))),
        ],
    );
    let e = gcff::read_dir(&dir).unwrap_err();
    assert!(matches!(e, DataError::NonFinite { .. }), "{e}");
    assert!(e.to_string().contains("features.mat, features{1} row 1"), "{e}");
}

#[test]
fn gcff_garbage_and_missing_files() {
    let dir = gcff_dir("gcff-garbage", &[1.0]);
    fs::write(dir.join("groundtruth.mat"), b"MATLAB 5.0 MAT-file, but not really").unwrap();
    let e = gcff::read_dir(&dir).unwrap_err();
    assert!(matches!(e, DataError::MatRead { .. }), "{e}");
    assert_names_file(&e, &dir.join("groundtruth.mat"));

    fs::remove_file(dir.join("groundtruth.mat")).unwrap();
    let e = gcff::read_dir(&dir).unwrap_err();
    assert!(matches!(e, DataError::MissingFile { .. }), "{e}");
    assert_names_file(&e, &dir.join("groundtruth.mat"));
}

#[test]
fn gcff_without_settings_has_no_stride() {
    let dir = gcff_dir("gcff-no-settings", &[1.0]);
    fs::remove_file(dir.join("settings_gc.mat")).unwrap();
    assert_eq!(gcff::read_dir(&dir).unwrap().dataset.gcff_stride_m, None);
    // And the folder is recognised as GCFF by the dataset argument resolver.
    assert_eq!(data::load(dir.to_str().unwrap()).unwrap().frames.len(), 1);
}
