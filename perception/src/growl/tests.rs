use std::collections::BTreeMap;
use std::f32::consts::PI;

use super::*;
use crate::scene::{Frame, Grouping, Person};

/// Deterministic weights in [-scale, scale] from a xorshift generator (no RNG crate needed here).
pub(crate) fn random_member(seed: u64, scale: f32) -> MemberWeights {
    let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        ((state >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * scale
    };
    let mut w = MemberWeights::default();
    for (suffix, shape) in TENSORS {
        let v: Vec<f32> = (0..shape.iter().product::<usize>()).map(|_| next()).collect();
        w.set_tensor(suffix, &v).unwrap();
    }
    w
}

fn model(members: Vec<MemberWeights>, spec: GraphSpec) -> GrowlModel {
    GrowlModel::new(members, spec, BTreeMap::new()).unwrap()
}

fn crowd(n: usize, seed: u32) -> Vec<Person> {
    (0..n)
        .map(|i| {
            let k = (i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed.wrapping_mul(40_503));
            let f = |s: u32| ((k.rotate_left(s) % 10_000) as f32) / 10_000.0;
            Person::new(i as u32 + 1, 8.0 * f(3), 6.0 * f(11), 2.0 * PI * f(19)).with_head(2.0 * PI * f(27))
        })
        .collect()
}

/// The forward pass written straight from the equations on the file's `[out][in]` weights.
fn reference_probability(w: &MemberWeights, g: &GraphInputs, i: usize, j: usize) -> f32 {
    let n = g.len();
    let layer = |h: &[Vec<f32>], wt: &dyn Fn(usize, usize) -> f32, b: &[f32]| -> Vec<Vec<f32>> {
        (0..n)
            .map(|v| {
                let d = h[0].len();
                let mean: Vec<f32> =
                    (0..d).map(|f| (0..n).map(|u| g.aggregation(v, u) * h[u][f]).sum()).collect();
                (0..b.len())
                    .map(|o| {
                        let s: f32 = b[o]
                            + (0..d).map(|f| wt(o, f) * h[v][f]).sum::<f32>()
                            + (0..d).map(|f| wt(o, d + f) * mean[f]).sum::<f32>();
                        s.max(0.0)
                    })
                    .collect()
            })
            .collect()
    };
    let x: Vec<Vec<f32>> = g.nodes().iter().map(|r| r.to_vec()).collect();
    let h1 = layer(&x, &|o, f| w.sage1_w[o][f], &w.sage1_b);
    let h2 = layer(&h1, &|o, f| w.sage2_w[o][f], &w.sage2_b);
    let logit = |a: usize, b: usize| -> f32 {
        let mut input = h2[a].clone();
        input.extend_from_slice(&h2[b]);
        input.extend_from_slice(g.edge(a, b));
        let hidden: Vec<f32> = (0..HIDDEN)
            .map(|o| {
                (w.pred1_b[o] + (0..input.len()).map(|f| w.pred1_w[o][f] * input[f]).sum::<f32>()).max(0.0)
            })
            .collect();
        w.pred2_b + (0..HIDDEN).map(|o| w.pred2_w[o] * hidden[o]).sum::<f32>()
    };
    let z = 0.5 * (logit(i, j) + logit(j, i));
    1.0 / (1.0 + (-z).exp())
}

#[test]
fn node_features_are_translation_and_scale_invariant() {
    let people = crowd(7, 1);
    let spec = GraphSpec::default();
    let mut a = GraphInputs::new_boxed();
    a.build(&people, &spec).unwrap();
    let moved: Vec<Person> = people
        .iter()
        .map(|p| {
            let mut q = *p;
            q.x += 100.0;
            q.y -= 40.0;
            q
        })
        .collect();
    let mut b = GraphInputs::new_boxed();
    b.build(&moved, &spec).unwrap();
    for (ra, rb) in a.nodes().iter().zip(b.nodes()) {
        for (x, y) in ra.iter().zip(rb) {
            assert!((x - y).abs() < 1e-4, "{ra:?} vs {rb:?}");
        }
    }
    // Unit RMS spread after scaling (the spread is well above the floor here).
    let rms = (a.nodes().iter().map(|r| r[0] * r[0] + r[1] * r[1]).sum::<f32>() / 7.0).sqrt();
    assert!((rms - 1.0).abs() < 1e-5, "rms {rms}");
    // One person: RMS 0, floored.
    let mut c = GraphInputs::new_boxed();
    c.build(&people[..1], &spec).unwrap();
    assert_eq!(c.scale(), DEFAULT_SCALE_FLOOR_M);
    assert_eq!(c.nodes()[0][..2], [0.0, 0.0]);
    assert_eq!(c.aggregation(0, 0), 0.0);
}

#[test]
fn edge_features_measure_distance_and_effort() {
    // Two people 1.2 m apart facing each other, and a third facing away from both.
    let people =
        [Person::new(1, 0.0, 0.0, 0.0), Person::new(2, 1.2, 0.0, PI), Person::new(3, 0.6, 3.0, PI / 2.0)];
    let mut g = GraphInputs::new_boxed();
    g.build(&people, &GraphSpec::default()).unwrap();
    let e = g.edge(0, 1);
    assert!((e[1] - 1.2).abs() < 1e-6);
    assert!((e[0] - 1.2 / g.scale()).abs() < 1e-6);
    assert!(e[2].abs() < 1e-5, "facing each other needs no turn: {}", e[2]);
    assert_eq!(g.edge(1, 0), e);
    // Back to back: each must turn by pi.
    let back = [Person::new(1, 0.0, 0.0, PI), Person::new(2, 1.0, 0.0, 0.0)];
    g.build(&back, &GraphSpec::default()).unwrap();
    assert!((g.edge(0, 1)[2] - 2.0 * PI).abs() < 1e-5);
    // Every mean-aggregation row sums to one and skips the node itself.
    g.build(&crowd(9, 4), &GraphSpec::default()).unwrap();
    for v in 0..9 {
        assert_eq!(g.aggregation(v, v), 0.0);
        let s: f32 = (0..9).map(|u| g.aggregation(v, u)).sum();
        assert!((s - 1.0).abs() < 1e-6);
    }
    let gauss = GraphSpec { aggregator: Aggregator::Gaussian { sigma_m: 1.0 }, ..GraphSpec::default() };
    g.build(&crowd(9, 4), &gauss).unwrap();
    for v in 0..9 {
        let s: f32 = (0..9).map(|u| g.aggregation(v, u)).sum();
        assert!((s - 1.0).abs() < 1e-5 || s == 0.0);
    }
}

#[test]
fn spacing_normalised_edges_do_not_grow_with_the_room() {
    let spec = GraphSpec { spacing_normalised: true, ..GraphSpec::default() };
    // A group of four, then the same room with a copy of the group 12 m away: the RMS spread grows
    // sixfold, how far apart people stand does not.
    let group = [
        Person::new(1, 0.0, 0.0, 0.0),
        Person::new(2, 0.8, 0.1, PI),
        Person::new(3, 0.4, 0.7, -PI / 2.0),
        Person::new(4, 0.4, -0.6, PI / 2.0),
    ];
    let mut room: Vec<Person> = group.to_vec();
    room.extend(group.iter().map(|p| Person::new(p.id + 10, p.x + 12.0, p.y, p.theta)));
    let (mut a, mut b) = (GraphInputs::new_boxed(), GraphInputs::new_boxed());
    a.build(&group, &spec).unwrap();
    b.build(&room, &spec).unwrap();
    assert!(b.scale() > 5.0 * a.scale());
    for i in 0..4 {
        for j in 0..4 {
            for (x, y) in a.edge(i, j).iter().zip(b.edge(i, j)) {
                assert!((x - y).abs() < 1e-5, "edge ({i}, {j}): {:?} vs {:?}", a.edge(i, j), b.edge(i, j));
            }
        }
    }
    // The thesis's rule reads the same pair as six times closer in the larger room.
    let (mut c, mut d) = (GraphInputs::new_boxed(), GraphInputs::new_boxed());
    c.build(&group, &GraphSpec::default()).unwrap();
    d.build(&room, &GraphSpec::default()).unwrap();
    assert!(c.edge(0, 1)[0] > 5.0 * d.edge(0, 1)[0]);
    assert_eq!(c.edge(0, 1)[1], a.edge(0, 1)[1], "metres either way");
    // The divisor is the median nearest-neighbour distance: in a row 1, 1, 3 m apart the nearest
    // distances are 1, 1, 1, 3 (median 1).
    let row = [
        Person::new(1, 0.0, 0.0, 0.0),
        Person::new(2, 1.0, 0.0, 0.0),
        Person::new(3, 2.0, 0.0, 0.0),
        Person::new(4, 5.0, 0.0, 0.0),
    ];
    assert!((median_nearest_distance(&row) - 1.0).abs() < 1e-6);
    a.build(&row, &spec).unwrap();
    assert!((a.edge(0, 3)[0] - 5.0).abs() < 1e-5, "{:?}", a.edge(0, 3));
    // Two people reported at one spot: the floor keeps the distances finite.
    let same = [Person::new(1, 0.0, 0.0, 0.0), Person::new(2, 0.0, 0.0, 0.0), Person::new(3, 0.6, 0.0, 0.0)];
    a.build(&same, &spec).unwrap();
    assert!((a.edge(0, 2)[0] - 0.6 / SPACING_FLOOR_M).abs() < 1e-5);
    assert_eq!(median_nearest_distance(&same[..1]), SPACING_FLOOR_M);
    // The rule travels in the model file.
    let m = model(vec![random_member(3, 1.0)], spec);
    let back = GrowlModel::from_safetensors_bytes(&m.to_safetensors_bytes().unwrap()).unwrap();
    assert!(back.spec().spacing_normalised);
    assert_eq!(back.metadata().get("scale_rule").map(String::as_str), Some(SCALE_RULE_SPACING));
}

#[test]
fn head_orientation_is_used_only_when_selected_and_present() {
    let p = [Person::new(1, 0.0, 0.0, 0.0).with_head(PI / 2.0), Person::new(2, 1.0, 0.0, PI)];
    let mut g = GraphInputs::new_boxed();
    g.build(&p, &GraphSpec::default()).unwrap();
    assert!((g.nodes()[0][2] - 1.0).abs() < 1e-6);
    g.build(&p, &GraphSpec { orientation: Orientation::Head, ..GraphSpec::default() }).unwrap();
    assert!(g.nodes()[0][2].abs() < 1e-6 && (g.nodes()[0][3] - 1.0).abs() < 1e-6);
    // Person 2 has no head: body orientation.
    assert!((g.nodes()[1][2] + 1.0).abs() < 1e-6);
}

#[test]
fn detector_matches_the_equations() {
    for (seed, n) in [(1u64, 2usize), (2, 5), (3, 18), (4, 40), (5, 64)] {
        for spec in [
            GraphSpec::default(),
            GraphSpec { aggregator: Aggregator::Gaussian { sigma_m: 1.5 }, ..GraphSpec::default() },
        ] {
            let w = random_member(seed, 0.6);
            let m = model(vec![w.clone()], spec);
            let mut d = GrowlDetector::new(&m, Decoder::Threshold);
            let people = crowd(n, seed as u32);
            d.predict(&people).unwrap();
            for i in 0..n {
                for j in 0..n {
                    if i == j {
                        continue;
                    }
                    let want = reference_probability(&w, d.graph(), i, j);
                    let got = d.probability(i, j).unwrap();
                    assert!((want - got).abs() < 1e-5, "n={n} ({i},{j}): {got} vs {want}");
                    assert_eq!(d.votes(i, j), usize::from(got >= 0.5), "n={n} ({i},{j}) p={got}");
                }
            }
        }
    }
}

#[test]
fn ensemble_tie_is_no_edge() {
    // Member A links everyone (huge positive output bias), member B links no one.
    let yes = MemberWeights { pred2_b: 50.0, ..MemberWeights::default() };
    let no = MemberWeights { pred2_b: -50.0, ..MemberWeights::default() };
    let frame = Frame::from_people(0.0, &crowd(6, 2)).unwrap();
    let mut out = Grouping::default();
    for (members, groups) in [
        (vec![yes.clone()], 1),
        (vec![no.clone()], 6),
        (vec![yes.clone(), no.clone()], 6),
        (vec![yes.clone(), yes.clone(), no.clone()], 1),
    ] {
        for decoder in [Decoder::Threshold, Decoder::AverageLinkage] {
            let m = model(members.clone(), GraphSpec::default());
            let mut d = GrowlDetector::new(&m, decoder);
            d.detect(&frame, &mut out).unwrap();
            // Average linkage with a 2-member tie sees p = 0.5 everywhere, which merges (p >= 0.5).
            let want = if decoder == Decoder::AverageLinkage && members.len() == 2 { 1 } else { groups };
            assert_eq!(out.group_count(), want, "{} members, {decoder:?}", members.len());
        }
    }
}

#[test]
fn average_linkage_does_not_chain_through_one_link() {
    use super::decode::{average_linkage, connected_components, ClusterScratch};
    // Two triangles {0,1,2} and {3,4,5} with one strong wrong link 2-3.
    let p = |i: usize, j: usize| -> f32 {
        let same = (i < 3) == (j < 3);
        if same {
            0.9
        } else if (i, j) == (2, 3) {
            0.8
        } else {
            0.05
        }
    };
    let mut s = ClusterScratch::new();
    let mut out = Grouping::default();
    connected_components(6, |i, j| p(i, j) >= 0.5, &mut s, &mut out).unwrap();
    assert_eq!(out.group_count(), 1, "thresholding chains the groups");
    average_linkage(6, |i, j| 1.0 - p(i, j), &mut s, &mut out).unwrap();
    assert_eq!(out.labels(), &[0, 0, 0, 1, 1, 1]);
    // Nothing to cluster.
    average_linkage(0, |_, _| 0.0, &mut s, &mut out).unwrap();
    assert!(out.is_empty());
    connected_components(1, |_, _| true, &mut s, &mut out).unwrap();
    assert_eq!(out.labels(), &[0]);
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let m = model(vec![random_member(9, 0.5)], GraphSpec::default());
    let mut d = GrowlDetector::new(&m, Decoder::Threshold);
    let mut out = Grouping::singletons(2).unwrap();
    let mut people = crowd(4, 3);
    people[2].x = f32::NAN;
    let frame = Frame::from_people(0.0, &people).unwrap();
    assert!(matches!(d.detect(&frame, &mut out), Err(GrowlError::NonFiniteInput { index: 2 })));
    assert_eq!(out.len(), 2, "output untouched on error");
    people[2].x = 1.0e9;
    let frame = Frame::from_people(0.0, &people).unwrap();
    assert!(matches!(d.detect(&frame, &mut out), Err(GrowlError::OutOfRange { index: 2 })));
    people[2].x = 1.0;
    people[1].theta_head = f32::INFINITY;
    let frame = Frame::from_people(0.0, &people).unwrap();
    assert!(matches!(d.detect(&frame, &mut out), Err(GrowlError::NonFiniteInput { index: 1 })));
    // An empty frame is fine.
    d.detect(&Frame::new(0.0), &mut out).unwrap();
    assert!(out.is_empty());
}

#[test]
fn safetensors_round_trip_and_typed_errors() {
    let spec = GraphSpec {
        orientation: Orientation::Head,
        aggregator: Aggregator::Gaussian { sigma_m: 1.25 },
        scale_floor_m: 0.75,
        use_orientation: true,
        spacing_normalised: false,
    };
    let mut meta = BTreeMap::new();
    meta.insert("dataset".to_owned(), "unit-test".to_owned());
    let m = GrowlModel::new(vec![random_member(1, 1.0), random_member(2, 1.0)], spec, meta).unwrap();
    let bytes = m.to_safetensors_bytes().unwrap();
    let back = GrowlModel::from_safetensors_bytes(&bytes).unwrap();
    assert_eq!(back.members(), m.members());
    assert_eq!(back.spec(), m.spec());
    assert_eq!(back.metadata().get("dataset").map(String::as_str), Some("unit-test"));
    assert_eq!(back.metadata().get("format").map(String::as_str), Some(FORMAT));

    let with_meta = |edit: &dyn Fn(&mut BTreeMap<String, String>)| {
        let mut md = m.metadata();
        edit(&mut md);
        rewrite(&bytes, Some(md), |_, d, s, v| Some((d, s, v)))
    };
    let err = |b: Vec<u8>| GrowlModel::from_safetensors_bytes(&b).unwrap_err();
    assert!(matches!(err(b"not a file".to_vec()), GrowlError::Format(_)));
    assert!(matches!(
        err(with_meta(&|md| {
            md.remove("embed");
        })),
        GrowlError::MissingMetadata("embed")
    ));
    assert!(matches!(
        err(with_meta(&|md| {
            md.insert("embed".into(), "16".into());
        })),
        GrowlError::BadMetadata { key: "embed", .. }
    ));
    assert!(matches!(
        err(with_meta(&|md| {
            md.insert("members".into(), "3".into());
        })),
        GrowlError::MissingTensor(name) if name == "members.2.sage1.weight"
    ));
    assert!(matches!(
        err(with_meta(&|md| {
            md.insert("orientation".into(), "feet".into());
        })),
        GrowlError::BadMetadata { key: "orientation", .. }
    ));
    assert!(matches!(
        err(rewrite(&bytes, None, |_, d, s, v| Some((d, s, v)))),
        GrowlError::MissingMetadata("format")
    ));
    let renamed = rewrite(&bytes, Some(m.metadata()), |name, d, s, v| {
        (name != "members.1.pred2.bias").then_some((d, s, v))
    });
    assert!(matches!(err(renamed), GrowlError::MissingTensor(name) if name == "members.1.pred2.bias"));
    let reshaped = rewrite(&bytes, Some(m.metadata()), |name, d, s, v| {
        Some(if name == "members.0.sage2.bias" { (d, vec![2, 10], v) } else { (d, s, v) })
    });
    assert!(matches!(err(reshaped), GrowlError::WrongShape { got, .. } if got == vec![2, 10]));
    let retyped = rewrite(&bytes, Some(m.metadata()), |name, d, s, v| {
        Some(if name == "members.0.sage1.bias" { (safetensors::Dtype::I32, s, v) } else { (d, s, v) })
    });
    assert!(matches!(err(retyped), GrowlError::WrongDtype { .. }));
    let nan = rewrite(&bytes, Some(m.metadata()), |name, d, s, mut v| {
        if name == "members.1.pred1.weight" {
            v[4..8].copy_from_slice(&f32::NAN.to_le_bytes());
        }
        Some((d, s, v))
    });
    assert!(matches!(err(nan), GrowlError::NonFiniteWeight { name } if name == "members.1.pred1.weight"));
    assert!(matches!(GrowlModel::from_file("/nonexistent/growl.safetensors"), Err(GrowlError::Io { .. })));
}

type Edited = Option<(safetensors::Dtype, Vec<usize>, Vec<u8>)>;

/// Rewrites a safetensors buffer, editing or dropping tensors and replacing the metadata.
fn rewrite(
    bytes: &[u8],
    meta: Option<BTreeMap<String, String>>,
    edit: impl Fn(&str, safetensors::Dtype, Vec<usize>, Vec<u8>) -> Edited,
) -> Vec<u8> {
    let st = safetensors::SafeTensors::deserialize(bytes).unwrap();
    let mut kept = Vec::new();
    for (name, view) in st.tensors() {
        if let Some(t) = edit(&name, view.dtype(), view.shape().to_vec(), view.data().to_vec()) {
            kept.push((name, t));
        }
    }
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = kept
        .iter()
        .map(|(n, (d, s, v))| (n.clone(), safetensors::tensor::TensorView::new(*d, s.clone(), v).unwrap()))
        .collect();
    safetensors::serialize(views, meta.map(|m| m.into_iter().collect())).unwrap()
}

#[test]
fn threshold_detect_skips_probabilities_but_votes_the_same() {
    let m = model(
        vec![random_member(4, 0.8), random_member(5, 0.8), random_member(6, 0.8)],
        GraphSpec::default(),
    );
    let frame = Frame::from_people(0.0, &crowd(12, 8)).unwrap();
    let mut d = GrowlDetector::new(&m, Decoder::Threshold);
    let mut out = Grouping::default();
    d.detect(&frame, &mut out).unwrap();
    assert_eq!(d.probability(0, 1), None);
    let votes: Vec<usize> =
        (0..12).flat_map(|i| (0..12).map(move |j| (i, j))).map(|(i, j)| d.votes(i, j)).collect();
    d.predict(frame.people()).unwrap();
    assert!(d.probability(0, 1).is_some());
    assert_eq!(d.probability(3, 3), Some(1.0));
    assert_eq!(d.probability(0, 12), None);
    let again: Vec<usize> =
        (0..12).flat_map(|i| (0..12).map(move |j| (i, j))).map(|(i, j)| d.votes(i, j)).collect();
    assert_eq!(votes, again);
}

#[test]
fn truth_graph_passes_messages_within_ground_truth_groups_only() {
    let people = crowd(7, 9);
    // Groups {0,1,2}, {3,4}, {5}, {6}.
    let group_of = [0usize, 0, 0, 1, 1, 2, 3];
    let w = random_member(11, 0.6);
    let m = model(vec![w.clone()], GraphSpec::default());
    let mut d = GrowlDetector::new(&m, Decoder::AverageLinkage);
    let frame = Frame::from_people(0.0, &people).unwrap();
    let mut out = Grouping::default();
    d.detect_with_truth_graph(&frame, &group_of, &mut out).unwrap();
    let g = d.graph();
    assert_eq!(g.aggregation(0, 1), 0.5);
    assert_eq!(g.aggregation(0, 2), 0.5);
    assert_eq!(g.aggregation(0, 3), 0.0);
    assert_eq!(g.aggregation(3, 4), 1.0);
    // A person alone hears nobody, as a one-person frame.
    assert!((0..7).all(|u| g.aggregation(5, u) == 0.0));
    // The forward pass uses exactly those weights (the reference reads them from the graph), while
    // the predictor still scores pairs across groups.
    for (i, j) in [(0, 1), (0, 3), (3, 4), (5, 6), (2, 6)] {
        let want = reference_probability(&w, g, i, j);
        let got = d.probability(i, j).unwrap();
        assert!((want - got).abs() < 1e-5, "({i},{j}): {got} vs {want}");
    }
    // The ordinary path afterwards is unaffected: fully connected again.
    d.predict(&people).unwrap();
    assert!((d.graph().aggregation(0, 3) - 1.0 / 6.0).abs() < 1e-7);
    // Too few labels is a typed error.
    assert!(matches!(
        d.detect_with_truth_graph(&frame, &group_of[..3], &mut out),
        Err(GrowlError::TruthLength { people: 7, got: 3 })
    ));
}

#[test]
fn without_orientation_only_positions_remain() {
    let people = crowd(5, 4);
    let spec = GraphSpec { use_orientation: false, ..GraphSpec::default() };
    let (mut with, mut without) = (GraphInputs::new_boxed(), GraphInputs::new_boxed());
    with.build(&people, &GraphSpec::default()).unwrap();
    without.build(&people, &spec).unwrap();
    for (a, b) in with.nodes().iter().zip(without.nodes()) {
        assert_eq!(&a[..2], &b[..2]);
        assert_eq!(&b[2..], &[0.0, 0.0]);
    }
    for i in 0..5 {
        for j in 0..5 {
            let (a, b) = (with.edge(i, j), without.edge(i, j));
            assert_eq!((a[0], a[1], b[2]), (b[0], b[1], 0.0));
        }
    }
    // The choice survives a file round trip; older files (no key) read as "with orientation".
    let m = model(vec![random_member(3, 1.0)], spec);
    let back = GrowlModel::from_safetensors_bytes(&m.to_safetensors_bytes().unwrap()).unwrap();
    assert!(!back.spec().use_orientation);
    let m = model(vec![random_member(3, 1.0)], GraphSpec::default());
    assert!(!m.metadata().contains_key("use_orientation"));
    let back = GrowlModel::from_safetensors_bytes(&m.to_safetensors_bytes().unwrap()).unwrap();
    assert!(back.spec().use_orientation);
}
