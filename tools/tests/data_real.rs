//! The readers on the real datasets in `../shared/datasets` (see its README). Skipped, with a message,
//! when that folder is absent (a fresh clone outside this workspace).

use std::collections::BTreeMap;
use std::f32::consts::PI;

use sang_tools::data::{self, jsonl, AnnotatedFrame, Dataset};

fn available() -> bool {
    let ok = data::shared_data_available();
    if !ok {
        eprintln!(
            "skipping: the shared datasets are not at {} (set $SANG_DATA)",
            data::data_root().display()
        );
    }
    ok
}

/// Checks what every dataset must satisfy and returns (frames, annotated frames).
fn check_common(d: &Dataset, x_range: (f32, f32), y_range: (f32, f32)) -> (usize, usize) {
    for f in &d.frames {
        for p in &f.people {
            assert!(p.is_finite(), "{}: t={} {p:?}", d.name, f.t);
            assert!(p.theta > -PI && p.theta <= PI, "{}: t={} {p:?}", d.name, f.t);
            assert!(p.theta_head > -PI && p.theta_head <= PI, "{}: t={} {p:?}", d.name, f.t);
            assert!((x_range.0..=x_range.1).contains(&p.x), "{}: t={} x {p:?}", d.name, f.t);
            assert!((y_range.0..=y_range.1).contains(&p.y), "{}: t={} y {p:?}", d.name, f.t);
        }
        if let Some(groups) = &f.groups {
            // Every person in exactly one group, and no one else.
            let mut listed: Vec<u32> = groups.iter().flatten().copied().collect();
            listed.sort_unstable();
            let mut ids: Vec<u32> = f.people.iter().map(|p| p.id).collect();
            ids.sort_unstable();
            assert_eq!(listed, ids, "{}: t={} groups {groups:?}", d.name, f.t);
            assert!(groups.iter().all(|g| !g.is_empty()));
        }
    }
    (d.frames.len(), d.frames.iter().filter(|f| f.groups.is_some()).count())
}

/// Writes the frames as JSON lines, reads them back and checks they are equal, naming the first
/// difference (a whole-dataset `assert_eq!` would print megabytes).
fn assert_round_trip(name: &str, frames: &[AnnotatedFrame]) {
    let path = std::env::temp_dir().join(format!("sang-data-real-{}-{name}.jsonl", std::process::id()));
    jsonl::write_frames_to_path(&path, frames).unwrap();
    let back = jsonl::read_frames(&path).unwrap();
    let _ = std::fs::remove_file(&path);
    assert_eq!(back.len(), frames.len(), "{name}");
    for (a, b) in frames.iter().zip(&back) {
        assert_eq!((a.t, &a.groups), (b.t, &b.groups), "{name}");
        assert_eq!(a.people.len(), b.people.len(), "{name}: t={}", a.t);
        for (p, q) in a.people.iter().zip(&b.people) {
            assert_eq!(p, q, "{name}: t={}", a.t);
        }
    }
}

#[test]
fn data_root_is_found_from_the_crate_folder() {
    if !available() {
        return;
    }
    assert!(data::data_root().join("README.md").is_file());
}

#[test]
fn salsa_poster_session() {
    if !available() {
        return;
    }
    let loaded = data::load_with_notes("salsa-ps").unwrap();
    let d = &loaded.dataset;
    assert_eq!(check_common(d, (8.0, 15.5), (0.5, 7.0)), (645, 644));
    assert!(d.frames.iter().all(|f| f.people.len() == 18 && f.people.iter().all(|p| p.has_head())));
    assert_eq!(d.gcff_stride_m, None);
    // Three frames list a person both alone and in a group; the reader keeps the group and says so.
    let redundant = loaded.notes.iter().filter(|n| n.contains("both alone and in group")).count();
    assert_eq!(redundant, 3, "{:#?}", loaded.notes);
    // SALSA's first frame, by hand: ID_009 has theta -4.76 (head and body), wrapped to 1.5232.
    let p9 = d.frames[0].people.iter().find(|p| p.id == 9).unwrap();
    assert!((p9.theta - 1.523_185).abs() < 1e-5 && (p9.x - 10.979).abs() < 1e-6, "{p9:?}");
    assert_round_trip("salsa-ps", &d.frames);
}

#[test]
fn salsa_cocktail_party() {
    if !available() {
        return;
    }
    let d = data::load("salsa-cpp").unwrap();
    assert_eq!(check_common(&d, (3.5, 15.5), (0.0, 7.0)), (500, 499));
    assert!(d.frames.iter().all(|f| f.people.len() == 18));
    assert_round_trip("salsa-cpp", &d.frames);
}

#[test]
fn salsa_whole_is_ps_then_cpp() {
    if !available() {
        return;
    }
    let (ps, cpp, all) =
        (data::load("salsa-ps").unwrap(), data::load("salsa-cpp").unwrap(), data::load("salsa").unwrap());
    assert_eq!(all.frames.len(), 1145);
    assert_eq!(all.frames[..645], ps.frames[..]);
    assert_eq!(all.frames[645..], cpp.frames[..]);
}

#[test]
fn cocktail_party_gcff() {
    if !available() {
        return;
    }
    let loaded = data::load_with_notes("cocktail-party").unwrap();
    let d = &loaded.dataset;
    assert_eq!(check_common(d, (0.2, 5.0), (0.3, 5.8)), (320, 320));
    assert_eq!(d.gcff_stride_m, Some(0.7));
    let sizes: Vec<usize> = d.frames.iter().map(|f| f.people.len()).collect();
    assert_eq!(sizes.iter().filter(|&&n| n == 6).count(), 311);
    assert_eq!(sizes.iter().filter(|&&n| n == 5).count(), 9);
    // In those 9 frames the tracker lost id 202, which the ground truth still lists.
    let dropped = loaded.notes.iter().filter(|n| n.contains("group member 202")).count();
    assert_eq!(dropped, 9, "{:#?}", loaded.notes);
    // Microsecond timestamps became seconds (2010-06-01), in order, at least 4.9 s apart.
    assert!(d.frames.windows(2).all(|w| w[1].t - w[0].t > 4.9));
    assert!((d.frames[0].t - 1_275_403_283.290_866).abs() < 1e-6, "{}", d.frames[0].t);
    assert_round_trip("cocktail-party", &d.frames);
}

#[test]
fn cocktail_party_text_agrees_with_gcff() {
    if !available() {
        return;
    }
    let gcff = data::load("cocktail-party").unwrap();
    let text = data::resolve::read_folder(&data::data_root().join("cocktail_party/text")).unwrap().dataset;
    assert_eq!(check_common(&text, (0.2, 5.0), (0.3, 5.8)), (320, 320));
    assert_eq!(text.frames.len(), gcff.frames.len());

    // The text version numbers the GCFF ids 198, 199, 200, 201, 202, 205 as 1..6.
    let to_text: BTreeMap<u32, u32> = [(198, 1), (199, 2), (200, 3), (201, 4), (202, 5), (205, 6)].into();
    let mut gaps = Vec::new();
    let mut same_people = 0;
    for (g, t) in gcff.frames.iter().zip(&text.frames) {
        // Same instants, to within the 33 ms of one video frame.
        assert!((g.t - t.t).abs() < 0.034, "gcff t={} text t={}", g.t, t.t);
        for p in &g.people {
            let q = t.people.iter().find(|q| q.id == to_text[&p.id]).unwrap();
            gaps.push(((p.x - q.x).powi(2) + (p.y - q.y).powi(2)).sqrt());
        }
        if g.people.len() == t.people.len() {
            same_people += 1;
            let mut a: Vec<Vec<u32>> = g.groups.clone().unwrap();
            for group in &mut a {
                group.iter_mut().for_each(|id| *id = to_text[id]);
                group.sort_unstable();
            }
            a.sort();
            let mut b = t.groups.clone().unwrap();
            b.iter_mut().for_each(|group| group.sort_unstable());
            b.sort();
            assert_eq!(a, b, "groups at t={}", t.t);
        }
    }
    assert_eq!(same_people, 311);
    gaps.sort_by(f32::total_cmp);
    let median = gaps[gaps.len() / 2];
    assert!(median < 0.05, "median position gap {median} m");
    assert!(gaps[gaps.len() - 1] < 0.5, "largest position gap {} m", gaps[gaps.len() - 1]);
}

#[test]
fn synth() {
    if !available() {
        return;
    }
    let d = data::load("synth").unwrap();
    assert_eq!(check_common(&d, (0.1, 4.5), (0.1, 4.0)), (100, 100));
    assert!(d.frames.iter().all(|f| (3..=12).contains(&f.people.len())));
    assert_eq!(d.gcff_stride_m, Some(0.3));
    assert_round_trip("synth", &d.frames);
}

#[test]
fn convert_writes_every_frame() {
    if !available() {
        return;
    }
    let path = std::env::temp_dir().join(format!("sang-data-real-{}-convert.jsonl", std::process::id()));
    assert_eq!(data::convert("synth", &path).unwrap(), 100);
    let back = data::load(path.to_str().unwrap()).unwrap();
    let _ = std::fs::remove_file(&path);
    assert_eq!(back.frames, data::load("synth").unwrap().frames);
}
