//! Recordings that Foxglove accepts by its own rules: every message on a channel whose schema is a
//! `foxglove.*` type, in a default `sang run --record`, validates against the official JSON schema
//! of that type from the `@foxglove/schemas` npm package pinned in `tools/foxglove-schemas/`
//! (package.json, package-lock.json), and each such channel embeds exactly that official schema
//! less its documentation text.
//!
//! The official schemas are fetched, never committed: `tools/foxglove-schemas/fetch.sh` installs the
//! pinned package with npm and writes `tools/foxglove-schemas/jsonschema/<Type>.json`. `.ci/run` calls
//! it; when the schemas are missing this test calls it too, so a fresh checkout checks itself. The
//! test skips, saying so, only when fetch.sh reports the registry unreachable (its exit status 3); any
//! other failure to get the schemas (npm missing, a lockfile that does not install, a script that
//! writes nothing) fails it, in CI and out. `SANG_FOXGLOVE_SCHEMAS` names another folder written by
//! the same script instead (then nothing is fetched, and a folder without schemas fails).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use base64::Engine;
use sang_stack::run::{self, RunArgs};
use serde_json::Value;

/// Where fetch.sh lives and writes the schemas, and the package.json that pins their version.
fn foxglove_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("foxglove-schemas")
}

/// The pinned version of `@foxglove/schemas`.
fn pinned_version() -> String {
    let p = foxglove_dir().join("package.json");
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    v["dependencies"]["@foxglove/schemas"].as_str().unwrap().to_owned()
}

/// Runs fetch.sh: `Err` with its explanation when the registry is unreachable (exit status 3); any
/// other failure panics.
fn fetch() -> Result<(), String> {
    let script = foxglove_dir().join("fetch.sh");
    let o = Command::new("bash")
        .arg(&script)
        .output()
        .unwrap_or_else(|e| panic!("cannot run bash {}: {e}", script.display()));
    let stderr = String::from_utf8_lossy(&o.stderr);
    match o.status.code() {
        Some(0) => Ok(()),
        // fetch.sh's own explanation is its last line, after npm's.
        Some(3) => Err(stderr.trim().lines().last().unwrap_or_default().to_owned()),
        _ => panic!(
            "{} failed ({}); only an unreachable registry (exit status 3) skips this test:\n{}{stderr}",
            script.display(),
            o.status,
            String::from_utf8_lossy(&o.stdout)
        ),
    }
}

/// The schemas in `dir`, by message type (`foxglove.SceneUpdate` -> its JSON schema), of the pinned
/// version.
fn read_schemas(dir: &Path) -> BTreeMap<String, Value> {
    let version = dir.join("VERSION");
    let found = std::fs::read_to_string(&version)
        .unwrap_or_else(|e| panic!("{}: {e}: no schemas written by fetch.sh there", version.display()));
    assert_eq!(found.trim(), pinned_version(), "{} holds another @foxglove/schemas", dir.display());
    let mut out = BTreeMap::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "json") {
            let schema: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
            let title = schema["title"].as_str().unwrap_or_else(|| panic!("{} has no title", path.display()));
            out.insert(title.to_owned(), schema);
        }
    }
    assert!(out.contains_key("foxglove.SceneUpdate"), "{} lacks SceneUpdate.json", dir.display());
    out
}

fn load_schemas() -> Result<BTreeMap<String, Value>, String> {
    if let Some(d) = std::env::var_os("SANG_FOXGLOVE_SCHEMAS") {
        return Ok(read_schemas(Path::new(&d)));
    }
    let dir = foxglove_dir().join("jsonschema");
    if !dir.join("VERSION").exists() {
        fetch()?;
    }
    Ok(read_schemas(&dir))
}

/// The official schemas, or `None` after saying why the check is skipped (registry unreachable).
fn official_schemas() -> Option<&'static BTreeMap<String, Value>> {
    static SCHEMAS: OnceLock<Result<BTreeMap<String, Value>, String>> = OnceLock::new();
    match SCHEMAS.get_or_init(load_schemas) {
        Ok(s) => Some(s),
        Err(why) => {
            eprintln!("skipped: recordings not validated against the official Foxglove schemas: {why}");
            None
        }
    }
}

/// `schema` without its documentation (`description`, `$comment`), which does not constrain anything.
fn without_docs(schema: &Value) -> Value {
    match schema {
        Value::Object(m) => Value::Object(
            m.iter()
                .filter(|(k, _)| k.as_str() != "description" && k.as_str() != "$comment")
                .map(|(k, v)| (k.clone(), without_docs(v)))
                .collect(),
        ),
        Value::Array(a) => Value::Array(a.iter().map(without_docs).collect()),
        v => v.clone(),
    }
}

/// A JSON pointer with its array indices replaced by `*`, so errors group by field.
fn field(pointer: &str) -> String {
    pointer
        .split('/')
        .map(|s| if !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit()) { "*" } else { s })
        .collect::<Vec<_>>()
        .join("/")
}

/// What validation found on one message type.
#[derive(Default)]
struct TypeReport {
    messages: usize,
    failing: usize,
    /// (field, error with the value masked) -> (occurrences, one full example).
    errors: BTreeMap<(String, String), (usize, String)>,
    /// The schema embedded in the recording, when it is not the official one less its documentation.
    embedded_differs: Option<String>,
}

/// Foxglove's rules that a JSON schema does not state: a `foxglove.RawImage`'s `data` is base64
/// (`contentEncoding`, an annotation only) of `step * height` bytes.
fn beyond_schema(name: &str, v: &Value) -> Vec<(String, String)> {
    let mut out = Vec::new();
    if name == "foxglove.RawImage" {
        let data = v["data"].as_str().unwrap_or_default();
        match base64::engine::general_purpose::STANDARD.decode(data) {
            Err(e) => out.push(("/data".to_owned(), format!("not base64: {e}"))),
            Ok(bytes) => {
                let need = v["step"].as_u64().unwrap_or(0) * v["height"].as_u64().unwrap_or(0);
                if bytes.len() as u64 != need {
                    out.push(("/data".to_owned(), format!("{} bytes, step * height = {need}", bytes.len())));
                }
            }
        }
    }
    out
}

/// Validates every message of the recording `file` whose schema is a Foxglove one, by type.
fn validate_recording(file: &Path, official: &BTreeMap<String, Value>) -> BTreeMap<String, TypeReport> {
    let bytes = std::fs::read(file).unwrap();
    let mut validators = BTreeMap::new();
    let mut reports: BTreeMap<String, TypeReport> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let Some(schema) = m.channel.schema.as_ref() else { continue };
        if !schema.name.starts_with("foxglove.") {
            continue;
        }
        let topic = &m.channel.topic;
        assert_eq!(schema.encoding, "jsonschema", "{topic}");
        assert_eq!(m.channel.message_encoding, "json", "{topic}");
        let name = schema.name.clone();
        if !validators.contains_key(&name) {
            let spec = official.get(&name).unwrap_or_else(|| panic!("{topic}: no official schema {name}"));
            let embedded: Value = serde_json::from_slice(&schema.data).unwrap();
            let r = reports.entry(name.clone()).or_default();
            r.embedded_differs = (embedded != without_docs(spec)).then(|| embedded.to_string());
            validators.insert(name.clone(), jsonschema::validator_for(spec).unwrap());
        }
        let v: Value = serde_json::from_slice(&m.data)
            .unwrap_or_else(|e| panic!("{topic} at {} ns is not JSON: {e}", m.log_time));
        let mut errors: Vec<(String, String, String)> = validators[&name]
            .iter_errors(&v)
            .map(|e| (field(e.instance_path().as_str()), e.masked().to_string(), e.to_string()))
            .collect();
        errors.extend(beyond_schema(&name, &v).into_iter().map(|(at, e)| (at, e.clone(), e)));
        let r = reports.get_mut(&name).unwrap();
        r.messages += 1;
        r.failing += usize::from(!errors.is_empty());
        for (at, masked, full) in errors {
            r.errors.entry((at, masked)).or_insert((0, full)).0 += 1;
        }
    }
    reports
}

/// The reports as text, one type a line and one error a line beneath.
fn summary(reports: &BTreeMap<String, TypeReport>) -> String {
    let mut s = String::new();
    for (name, r) in reports {
        s += &format!("{name}: {} of {} messages fail\n", r.failing, r.messages);
        for ((at, msg), (n, example)) in &r.errors {
            let example: String = example.chars().take(160).collect();
            s += &format!("  {at}: {msg} ({n} times; e.g. {example})\n");
        }
        if let Some(embedded) = &r.embedded_differs {
            let embedded: String = embedded.chars().take(300).collect();
            s += &format!(
                "  the embedded schema is not the official one less its documentation: {embedded}...\n"
            );
        }
    }
    s
}

#[test]
fn a_default_recording_validates_against_the_official_foxglove_schemas() {
    let Some(official) = official_schemas() else { return };
    let dir = tempfile::Builder::new().prefix("sang-foxglove-schemas-").tempdir().unwrap();
    let file = dir.path().join("run.mcap");
    // `sang run --record F.mcap` with every other choice its default (camera people, iGROWL, the
    // synthetic scenario), in this process.
    let args = RunArgs::parse(["--record".to_owned(), file.to_str().unwrap().to_owned()]).unwrap();
    let report = run::execute(&args, |_, _, _| {}).unwrap();
    let reports = validate_recording(&file, official);
    let text = summary(&reports);
    eprintln!(
        "{} cycles ({:?}) against @foxglove/schemas {}:\n{text}",
        report.latency.cycles,
        report.done,
        pinned_version()
    );
    for t in ["foxglove.LaserScan", "foxglove.SceneUpdate", "foxglove.FrameTransform", "foxglove.RawImage"] {
        assert!(reports.get(t).is_some_and(|r| r.messages > 0), "no {t} messages in the recording\n{text}");
    }
    assert!(
        reports.values().all(|r| r.failing == 0),
        "Foxglove messages fail their official schemas:\n{text}"
    );
    assert!(reports.values().all(|r| r.embedded_differs.is_none()), "embedded schemas differ:\n{text}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_check_catches_a_line_without_scale_invariant() {
    // The validator and the official schemas catch what the issue found, whatever a recording holds.
    let Some(official) = official_schemas() else { return };
    let v = jsonschema::validator_for(&official["foxglove.LinePrimitive"]).unwrap();
    let line = serde_json::json!({
        "type": 0, "pose": {"position": {"x": 0, "y": 0, "z": 0}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}},
        "thickness": 0.05, "points": [], "color": {"r": 1, "g": 1, "b": 1, "a": 1}, "colors": [], "indices": []
    });
    assert!(!v.is_valid(&line));
    let mut fixed = line.clone();
    fixed["scale_invariant"] = false.into();
    assert!(v.is_valid(&fixed), "{:?}", v.iter_errors(&fixed).map(|e| e.to_string()).collect::<Vec<_>>());
}
