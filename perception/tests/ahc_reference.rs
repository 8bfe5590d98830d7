//! AHC against scipy / scikit-learn (fixture from tools/python/ahc_reference.py), plus properties.

use std::collections::BTreeMap;

use proptest::prelude::*;
use sang_perception::{
    calinski_harabasz, davies_bouldin, AhcConfig, AhcDetector, Decision, Dendrogram, FeatureMatrix, Frame,
    Grouping, Linkage, Person, Selection, TopDownFeatures,
};
use serde::Deserialize;

const FIXTURE: &str = include_str!("fixtures/ahc_reference.json");

#[derive(Deserialize)]
struct Fixture {
    seed: u64,
    versions: BTreeMap<String, String>,
    cases: Vec<Case>,
}

#[derive(Deserialize)]
struct Case {
    name: String,
    points: Vec<Vec<f64>>,
    ties: bool,
    linkage: BTreeMap<String, Vec<(usize, usize, f64, usize)>>,
    fcluster: Vec<DistanceCut>,
    sklearn: Vec<KCut>,
    scores: Vec<Scores>,
    best_k_ch: Option<usize>,
    best_k_db: Option<usize>,
    gap_ch: Option<f64>,
    gap_db: Option<f64>,
}

#[derive(Deserialize)]
struct DistanceCut {
    method: String,
    t: f64,
    labels: Vec<usize>,
}

#[derive(Deserialize)]
struct KCut {
    linkage: String,
    k: usize,
    labels: Vec<usize>,
    same_as_scipy: bool,
}

#[derive(Deserialize)]
struct Scores {
    k: usize,
    labels: Vec<usize>,
    ch: f64,
    db: f64,
}

fn fixture() -> Fixture {
    serde_json::from_str(FIXTURE).expect("fixture parses")
}

fn matrix(points: &[Vec<f64>]) -> FeatureMatrix {
    let mut m = FeatureMatrix::new();
    m.clear(points.first().map_or(2, Vec::len)).unwrap();
    for p in points {
        m.push_row(p).unwrap();
    }
    m
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    a == b || (a - b).abs() <= rel * a.abs().max(b.abs()) || (a - b).abs() <= 1e-12
}

/// Canonical labels: equal exactly when the partitions are equal. (Compared as slices because
/// `Grouping`'s derived `PartialEq` also compares the unused tail of its label array.)
fn partition(labels: &[usize]) -> Vec<u8> {
    Grouping::from_labels(labels).unwrap().labels().to_vec()
}

/// Member bit sets of the two clusters each merge joins.
fn member_sets(n: usize, rows: impl Iterator<Item = (usize, usize)>) -> Vec<(u64, u64)> {
    let mut sets: Vec<u64> = (0..n).map(|i| 1u64 << i).collect();
    let mut out = Vec::new();
    for (a, b) in rows {
        let (sa, sb) = (sets[a], sets[b]);
        out.push(if sa < sb { (sa, sb) } else { (sb, sa) });
        sets.push(sa | sb);
    }
    out
}

#[test]
fn fixture_is_what_the_generator_writes() {
    let f = fixture();
    assert_eq!(f.versions["scipy"], "1.14.1");
    assert_eq!(f.versions["sklearn"], "1.5.2");
    assert_eq!(f.seed, 20240917);
    assert!(f.cases.len() >= 20);
    for n in [1, 2, 3, 6, 18, 64] {
        assert!(f.cases.iter().any(|c| c.points.len() == n), "no case with {n} points");
    }
    for d in [2, 4, 7] {
        assert!(f.cases.iter().any(|c| c.points.first().map(Vec::len) == Some(d)), "no {d}-D case");
    }
}

#[test]
fn dendrograms_match_scipy_row_by_row() {
    let mut tree = Dendrogram::new();
    let mut rows_checked = 0;
    for case in fixture().cases {
        let feats = matrix(&case.points);
        let n = case.points.len();
        for (method, z) in &case.linkage {
            let linkage: Linkage = method.parse().unwrap();
            tree.build(&feats, linkage);
            let ours = tree.merges();
            assert_eq!(ours.len(), z.len(), "{} {method}: merge count", case.name);
            let theirs_sets = member_sets(n, z.iter().map(|r| (r.0, r.1)));
            let our_sets = member_sets(n, ours.iter().map(|m| (m.left, m.right)));
            for (i, (m, r)) in ours.iter().zip(z).enumerate() {
                assert_eq!(our_sets[i], theirs_sets[i], "{} {method} row {i}: merged sets", case.name);
                assert!(
                    close(m.height, r.2, 1e-9),
                    "{} {method} row {i}: height {} vs {}",
                    case.name,
                    m.height,
                    r.2
                );
                assert_eq!(m.size, r.3, "{} {method} row {i}: size", case.name);
                // Same convention too: ids, smaller first.
                assert_eq!((m.left, m.right), (r.0, r.1), "{} {method} row {i}: ids", case.name);
                rows_checked += 1;
            }
            if linkage.is_monotone() {
                assert!(ours.windows(2).all(|w| w[0].height <= w[1].height), "{} {method}", case.name);
            }
        }
    }
    assert!(rows_checked > 2000, "{rows_checked}");
}

#[test]
fn distance_cuts_match_fcluster() {
    let mut tree = Dendrogram::new();
    let mut g = Grouping::default();
    let mut checked = 0;
    for case in fixture().cases {
        let feats = matrix(&case.points);
        for cut in &case.fcluster {
            tree.build(&feats, cut.method.parse().unwrap());
            tree.cut_distance(cut.t, &mut g).unwrap();
            assert_eq!(g.labels(), partition(&cut.labels), "{} {} t={}", case.name, cut.method, cut.t);
            checked += 1;
        }
    }
    assert!(checked > 200, "{checked}");
}

#[test]
fn k_cuts_match_sklearn_agglomerative_clustering() {
    let mut tree = Dendrogram::new();
    let mut g = Grouping::default();
    let mut checked = 0;
    for case in fixture().cases {
        let feats = matrix(&case.points);
        for cut in &case.sklearn {
            assert!(
                cut.same_as_scipy || case.ties,
                "{}: generator accepted a disagreeing sklearn cut",
                case.name
            );
            tree.build(&feats, cut.linkage.parse().unwrap());
            tree.cut_k(cut.k, &mut g).unwrap();
            assert_eq!(g.group_count(), cut.k);
            if cut.same_as_scipy {
                assert_eq!(g.labels(), partition(&cut.labels), "{} {} K={}", case.name, cut.linkage, cut.k);
                checked += 1;
            }
        }
    }
    assert!(checked > 300, "{checked}");
}

#[test]
fn scores_match_sklearn_directly_and_incrementally() {
    let mut tree = Dendrogram::new();
    let mut g = Grouping::default();
    let mut ch_det = AhcDetector::new(AhcConfig::thesis()).unwrap();
    let mut db_det =
        AhcDetector::new(AhcConfig { selection: Selection::DaviesBouldin, ..AhcConfig::thesis() }).unwrap();
    let mut checked = 0;
    for case in fixture().cases {
        let feats = matrix(&case.points);
        let n = case.points.len();
        tree.build(&feats, Linkage::Average);
        for s in &case.scores {
            tree.cut_k(s.k, &mut g).unwrap();
            assert_eq!(g.labels(), partition(&s.labels), "{} K={}: average-linkage cut", case.name, s.k);
            let ch = calinski_harabasz(&feats, &s.labels).unwrap();
            let db = davies_bouldin(&feats, &s.labels).unwrap();
            assert!(close(ch, s.ch, 1e-9), "{} K={}: CH {ch} vs sklearn {}", case.name, s.k, s.ch);
            assert!(close(db, s.db, 1e-9), "{} K={}: DB {db} vs sklearn {}", case.name, s.k, s.db);
            checked += 1;
        }
        ch_det.cluster_features(&feats, &mut g).unwrap();
        db_det.cluster_features(&feats, &mut g).unwrap();
        for s in &case.scores {
            let (ch, db) = (ch_det.score(s.k).unwrap(), db_det.score(s.k).unwrap());
            assert!(close(ch, s.ch, 1e-9), "{} K={}: incremental CH {ch} vs {}", case.name, s.k, s.ch);
            assert!(close(db, s.db, 1e-9), "{} K={}: incremental DB {db} vs {}", case.name, s.k, s.db);
        }
        // The selected K is sklearn's argmax / argmin unless the runner-up is within rounding.
        for (det, best, gap) in
            [(&ch_det, case.best_k_ch, case.gap_ch), (&db_det, case.best_k_db, case.gap_db)]
        {
            match (det.decision(), best) {
                (Decision::Scored { k, .. }, Some(want)) => {
                    if gap.is_none_or(|g| g > 1e-9) {
                        assert_eq!(k, want, "{}: selected K", case.name);
                    }
                }
                (Decision::Trivial | Decision::Fallback { .. }, None) => assert!(n <= 2),
                (d, b) => panic!("{}: decision {d:?} but reference best K {b:?}", case.name),
            }
        }
    }
    assert!(checked > 300, "{checked}");
}

// ---------------------------------------------------------------------------------------------------------
// Properties.

fn points_strategy(max_n: usize) -> impl Strategy<Value = Vec<Vec<f64>>> {
    (1usize..=8, 1usize..=max_n)
        .prop_flat_map(|(d, n)| prop::collection::vec(prop::collection::vec(-50.0f64..50.0, d), n))
}

fn canonical(labels: &[u8]) -> bool {
    let mut next = 0u8;
    labels.iter().all(|&l| {
        if l == next {
            next += 1;
            true
        } else {
            l < next
        }
    })
}

fn selections() -> [Selection; 3] {
    [Selection::CalinskiHarabasz, Selection::DaviesBouldin, Selection::Cut(20.0)]
}

/// Relative gap between the best and the runner-up score, `None` when fewer than two K were scored.
fn score_gap(det: &AhcDetector, n: usize, highest: bool) -> Option<f64> {
    let mut s: Vec<f64> = (2..n).filter_map(|k| det.score(k)).collect();
    s.sort_by(|a, b| if highest { b.total_cmp(a) } else { a.total_cmp(b) });
    (s.len() >= 2).then(|| (s[0] - s[1]).abs() / s[0].abs().max(s[1].abs()).max(1e-300))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    #[test]
    fn labels_are_a_valid_partition(points in points_strategy(64)) {
        let feats = matrix(&points);
        let n = points.len();
        let mut g = Grouping::default();
        for linkage in Linkage::ALL {
            for selection in selections() {
                let mut det = AhcDetector::new(AhcConfig { linkage, selection, ..AhcConfig::thesis() }).unwrap();
                det.cluster_features(&feats, &mut g).unwrap();
                prop_assert_eq!(g.len(), n);
                prop_assert!(canonical(g.labels()));
                prop_assert_eq!(g.group_count(), g.labels().iter().map(|&l| usize::from(l) + 1).max().unwrap_or(0));
                if let Decision::Scored { k, .. } = det.decision() {
                    prop_assert!(n >= 3 && (2..n).contains(&k) && g.group_count() == k);
                }
            }
        }
    }

    #[test]
    fn k_cut_gives_exactly_k_clusters(points in points_strategy(40)) {
        let feats = matrix(&points);
        let n = points.len();
        let mut tree = Dendrogram::new();
        let mut g = Grouping::default();
        for linkage in Linkage::ALL {
            tree.build(&feats, linkage);
            for k in 1..=n {
                tree.cut_k(k, &mut g).unwrap();
                prop_assert_eq!(g.group_count(), k);
            }
            prop_assert!(tree.cut_k(n + 1, &mut g).is_err());
            if linkage.is_monotone() {
                // A distance cut applies exactly the merges at or below it.
                for m in tree.merges() {
                    tree.cut_distance(m.height, &mut g).unwrap();
                    let applied = tree.merges().iter().filter(|x| x.height <= m.height).count();
                    prop_assert_eq!(g.group_count(), n - applied);
                }
            }
        }
    }

    #[test]
    fn incremental_scores_equal_direct_scores(points in points_strategy(64)) {
        let feats = matrix(&points);
        let n = points.len();
        prop_assume!(n >= 3);
        let mut g = Grouping::default();
        for (selection, direct) in [
            (Selection::CalinskiHarabasz, calinski_harabasz::<u8> as fn(&FeatureMatrix, &[u8]) -> _),
            (Selection::DaviesBouldin, davies_bouldin::<u8>),
        ] {
            let mut det = AhcDetector::new(AhcConfig { linkage: Linkage::Ward, selection, ..AhcConfig::thesis() }).unwrap();
            det.cluster_features(&feats, &mut g).unwrap();
            for k in 2..n {
                det.dendrogram().cut_k(k, &mut g).unwrap();
                let want = direct(&feats, g.labels()).unwrap();
                let got = det.score(k).unwrap();
                prop_assert!(close(got, want, 1e-9), "K={} incremental {} direct {}", k, got, want);
            }
        }
    }

    #[test]
    fn permuting_the_input_permutes_the_output(
        (points, perm) in points_strategy(48).prop_flat_map(|p| {
            let n = p.len();
            (Just(p), Just((0..n).collect::<Vec<_>>()).prop_shuffle())
        })
    ) {
        let n = points.len();
        let feats = matrix(&points);
        let permuted: Vec<Vec<f64>> = perm.iter().map(|&i| points[i].clone()).collect();
        let pfeats = matrix(&permuted);
        let (mut a, mut b) = (Dendrogram::new(), Dendrogram::new());
        let (mut ga, mut gb) = (Grouping::default(), Grouping::default());
        for linkage in Linkage::ALL.into_iter().filter(|l| l.is_monotone()) {
            a.build(&feats, linkage);
            b.build(&pfeats, linkage);
            // Distinct heights make the sorted merge list unique.
            prop_assume!(a.merges().windows(2).all(|w| w[0].height < w[1].height));
            let sa = member_sets(n, a.merges().iter().map(|m| (m.left, m.right)));
            let sb = member_sets(n, b.merges().iter().map(|m| (m.left, m.right)));
            let unpermute = |s: u64| (0..n).filter(|&j| s >> j & 1 == 1).fold(0u64, |acc, j| acc | 1 << perm[j]);
            for i in 0..n.saturating_sub(1) {
                let (x, y) = (unpermute(sb[i].0), unpermute(sb[i].1));
                prop_assert_eq!(sa[i], if x < y { (x, y) } else { (y, x) }, "{} row {}", linkage, i);
                // Merge order inside the algorithms differs, so updates round differently.
                prop_assert!(close(a.merges()[i].height, b.merges()[i].height, 1e-9));
            }
            for k in 1..=n {
                a.cut_k(k, &mut ga).unwrap();
                b.cut_k(k, &mut gb).unwrap();
                let mut back = vec![0usize; n];
                for (j, &l) in gb.labels().iter().enumerate() {
                    back[perm[j]] = usize::from(l);
                }
                prop_assert_eq!(ga.labels(), &partition(&back)[..]);
            }
        }
    }

    #[test]
    fn translation_does_not_change_the_grouping(
        grid in prop::collection::vec((-400i32..400, -400i32..400, -31i32..32), 1..=64),
        (tx, ty) in (-800i32..800, -800i32..800),
        normalise in any::<bool>(),
    ) {
        // Eighths of a metre and whole-metre shifts: every coordinate and difference is exact in f32.
        let frame_at = |dx: f32, dy: f32| {
            let people: Vec<Person> = grid.iter().enumerate().map(|(i, &(x, y, t))| {
                Person::new(i as u32, x as f32 / 8.0 + dx, y as f32 / 8.0 + dy, t as f32 / 10.0)
            }).collect();
            Frame::from_people(0.0, &people).unwrap()
        };
        let (f0, f1) = (frame_at(0.0, 0.0), frame_at(tx as f32, ty as f32));
        let n = grid.len();
        let (mut g0, mut g1) = (Grouping::default(), Grouping::default());
        for linkage in Linkage::ALL {
            for selection in selections() {
                let config = AhcConfig { linkage, selection, normalise, features: TopDownFeatures::Position, ..AhcConfig::thesis() };
                let (mut d0, mut d1) = (AhcDetector::new(config).unwrap(), AhcDetector::new(config).unwrap());
                d0.detect(&f0, &mut g0).unwrap();
                d1.detect(&f1, &mut g1).unwrap();
                // Scores use means of shifted coordinates, equal only up to rounding: skip near-ties.
                let highest = selection == Selection::CalinskiHarabasz;
                if selection.is_scored() && score_gap(&d0, n, highest).is_some_and(|g| g < 1e-6) {
                    continue;
                }
                prop_assert_eq!(g0.labels(), g1.labels(), "{} {}", linkage, selection);
            }
        }
    }
}
