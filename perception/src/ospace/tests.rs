//! The o-space detector against hand-built scenes, against an exhaustive minimiser of the same cost
//! written independently here (every partition of a small scene, centres at the mean vote), and
//! properties on random input.

use core::f32::consts::{FRAC_PI_2, PI};

use proptest::prelude::*;

use super::*;

fn frame(people: &[Person]) -> Frame {
    Frame::from_people(0.0, people).unwrap()
}

fn groups_of(frame: &Frame, config: OspaceConfig) -> Vec<Vec<u32>> {
    let mut d = OspaceDetector::new(config).unwrap();
    let mut g = Grouping::default();
    let report = d.detect(frame, &mut g).unwrap();
    assert!(report.converged, "{report:?}");
    let mut out: Vec<Vec<u32>> =
        (0..g.group_count()).map(|k| g.members(k).map(|i| frame.people()[i].id).collect()).collect();
    out.iter_mut().for_each(|m| m.sort_unstable());
    out.sort();
    out
}

/// A person at `centre + r (cos a, sin a)` facing the centre.
fn facing(id: u32, centre: (f32, f32), r: f32, a: f32) -> Person {
    Person::new(id, centre.0 + r * a.cos(), centre.1 + r * a.sin(), a + PI)
}

fn metric() -> OspaceConfig {
    OspaceConfig {
        stride: 0.6,
        scale: StrideScale::Metric,
        label_cost: 0.3,
        visibility: 0.2,
        orientation: Orientation::Body,
    }
}

/// Two facing pairs, a circle of four, a person alone, and a person standing between two others.
fn hand_built() -> (Frame, Vec<Vec<u32>>) {
    let mut people = vec![
        facing(1, (0.0, 0.0), 0.6, 0.0),
        facing(2, (0.0, 0.0), 0.6, PI),
        facing(3, (0.0, 5.0), 0.55, FRAC_PI_2),
        facing(4, (0.0, 5.0), 0.55, -FRAC_PI_2),
    ];
    for (k, id) in (5..9).enumerate() {
        people.push(facing(id, (6.0, 0.0), 0.65, 0.3 + k as f32 * FRAC_PI_2));
    }
    // Alone, facing away from everybody.
    people.push(Person::new(9, -5.0, -5.0, -2.4));
    // 10 and 11 face each other 1.2 m apart, but 12 stands between them with its back to 11,
    // facing 10: 11 cannot talk through 12, so 10 and 12 are the pair.
    people.push(Person::new(10, 6.0, 6.0, 0.0));
    people.push(Person::new(11, 7.2, 6.0, PI));
    people.push(Person::new(12, 6.5, 6.02, PI));
    let truth = vec![vec![1, 2], vec![3, 4], vec![5, 6, 7, 8], vec![9], vec![10, 12], vec![11]];
    (frame(&people), truth)
}

#[test]
fn hand_built_scenes_give_the_expected_groups() {
    let (f, mut truth) = hand_built();
    truth.sort();
    assert_eq!(groups_of(&f, metric()), truth);
    // Per-frame spacing: with stride and costs in spacings of this frame, the same scene 1.5 times
    // larger gives the same groups (its spacing grows with it, inside the clamp).
    let unit = median_nearest_distance(f.people());
    assert!(1.5 * unit < SPACING_RANGE_M.1, "scene spacing {unit}");
    let spacing = OspaceConfig {
        stride: 0.6 / unit,
        scale: StrideScale::Spacing,
        label_cost: 0.3 / (unit * unit),
        visibility: 0.2 / unit,
        ..metric()
    };
    assert_eq!(groups_of(&f, spacing), truth);
    let big: Vec<Person> =
        f.people().iter().map(|p| Person::new(p.id, 1.5 * p.x, 1.5 * p.y, p.theta)).collect();
    assert_eq!(groups_of(&frame(&big), spacing), truth);
}

#[test]
fn without_visibility_the_person_in_between_joins_the_pair() {
    let (f, _) = hand_built();
    let g = groups_of(&f, OspaceConfig { visibility: 0.0, ..metric() });
    assert!(g.contains(&vec![10, 11, 12]) || g.contains(&vec![10, 11]), "{g:?}");
}

#[test]
fn head_orientation_is_used_where_measured_and_body_elsewhere() {
    // Bodies face away from each other; heads face each other.
    let people = [Person::new(1, 0.0, 0.0, PI).with_head(0.0), Person::new(2, 1.2, 0.0, 0.0).with_head(PI)];
    assert_eq!(groups_of(&frame(&people), metric()), vec![vec![1], vec![2]]);
    let head = OspaceConfig { orientation: Orientation::Head, ..metric() };
    assert_eq!(groups_of(&frame(&people), head), vec![vec![1, 2]]);
    // A non-finite head reading falls back to the body.
    let bad_head = [people[0], Person { theta_head: f32::NAN, ..people[1] }];
    assert_eq!(groups_of(&frame(&bad_head), head), vec![vec![1], vec![2]]);
}

#[test]
fn people_who_cannot_vote_stand_alone_and_are_reported() {
    let people = [
        facing(1, (0.0, 0.0), 0.6, 0.0),
        facing(2, (0.0, 0.0), 0.6, PI),
        Person::new(3, 0.0, 0.0, f32::NAN),
        Person::new(4, f32::INFINITY, 0.0, 0.0),
    ];
    let f = frame(&people);
    let mut d = OspaceDetector::new(metric()).unwrap();
    let mut g = Grouping::default();
    let r = d.detect(&f, &mut g).unwrap();
    assert_eq!((r.people, r.non_finite), (4, 2));
    assert_eq!(g.labels(), &[0, 0, 1, 2]);
    // Nobody at all: an empty grouping.
    d.detect(&Frame::new(0.0), &mut g).unwrap();
    assert!(g.is_empty());
}

#[test]
fn bad_parameters_are_typed_errors() {
    for (c, want) in [
        (OspaceConfig { stride: 0.0, ..metric() }, "stride"),
        (OspaceConfig { stride: f32::NAN, ..metric() }, "stride"),
        (OspaceConfig { stride: 11.0, ..metric() }, "stride"),
        (OspaceConfig { label_cost: -1.0, ..metric() }, "label cost"),
        (OspaceConfig { visibility: f32::INFINITY, ..metric() }, "visibility"),
    ] {
        let e = OspaceDetector::new(c).unwrap_err().to_string();
        assert!(e.contains(want), "{e}");
    }
    assert!("spacing".parse::<StrideScale>() == Ok(StrideScale::Spacing));
    assert!("cubits".parse::<StrideScale>().is_err());
}

/// The cost of a partition computed from scratch: centres at the mean vote; a member blocked from
/// its centre (someone within `visibility` of the segment ahead of it, up to the centre) makes it
/// infinite unless it is alone.
fn energy(people: &[Person], labels: &[usize], c: &OspaceConfig) -> f64 {
    let votes: Vec<(f64, f64)> = people
        .iter()
        .map(|p| {
            let t = f64::from(p.theta);
            (f64::from(p.x) + f64::from(c.stride) * t.cos(), f64::from(p.y) + f64::from(c.stride) * t.sin())
        })
        .collect();
    let mut e = 0.0;
    let mut names: Vec<usize> = labels.to_vec();
    names.sort_unstable();
    names.dedup();
    for &l in &names {
        let m: Vec<usize> = (0..people.len()).filter(|&i| labels[i] == l).collect();
        e += f64::from(c.label_cost);
        let cx = m.iter().map(|&i| votes[i].0).sum::<f64>() / m.len() as f64;
        let cy = m.iter().map(|&i| votes[i].1).sum::<f64>() / m.len() as f64;
        for &i in &m {
            e += (votes[i].0 - cx).powi(2) + (votes[i].1 - cy).powi(2);
            if m.len() == 1 || c.visibility == 0.0 {
                continue;
            }
            let (px, py) = (f64::from(people[i].x), f64::from(people[i].y));
            let (sx, sy) = (cx - px, cy - py);
            let len2 = sx * sx + sy * sy;
            for (j, q) in people.iter().enumerate() {
                let (qx, qy) = (f64::from(q.x) - px, f64::from(q.y) - py);
                let t = (qx * sx + qy * sy) / len2;
                let d2 = (qx - t * sx).powi(2) + (qy - t * sy).powi(2);
                if j != i && len2 > 0.0 && t > 0.0 && t <= 1.0 && d2 < f64::from(c.visibility).powi(2) {
                    return f64::INFINITY;
                }
            }
        }
    }
    e
}

/// Every set partition of 0..n as labels (restricted growth strings).
fn partitions(n: usize) -> Vec<Vec<usize>> {
    let mut out = Vec::new();
    let mut a = vec![0usize; n];
    fn rec(i: usize, max: usize, a: &mut Vec<usize>, out: &mut Vec<Vec<usize>>) {
        if i == a.len() {
            out.push(a.clone());
            return;
        }
        for l in 0..=max + 1 {
            a[i] = l;
            rec(i + 1, max.max(l), a, out);
        }
    }
    if n > 0 {
        a[0] = 0;
        rec(1, 0, &mut a, &mut out);
    }
    out
}

/// The exhaustive minimum of `energy` over every partition, as canonical labels.
fn exhaustive(people: &[Person], c: &OspaceConfig) -> (Grouping, f64) {
    let mut best = (Grouping::default(), f64::INFINITY);
    for p in partitions(people.len()) {
        let e = energy(people, &p, c);
        if e < best.1 - 1e-9 {
            best = (Grouping::from_labels(&p).unwrap(), e);
        }
    }
    best
}

#[test]
fn the_descent_finds_the_exhaustive_minimum_on_small_scenes() {
    let (f, _) = hand_built();
    // Sub-scenes of up to 8 people: the two pairs, the circle, the person between, together.
    let scenes: [&[usize]; 4] =
        [&[0, 1, 2, 3], &[4, 5, 6, 7, 8], &[0, 1, 9, 10, 11], &[0, 1, 2, 3, 8, 9, 10, 11]];
    for idx in scenes {
        let people: Vec<Person> = idx.iter().map(|&i| f.people()[i]).collect();
        let c = metric();
        let (want, e) = exhaustive(&people, &c);
        let mut d = OspaceDetector::new(c).unwrap();
        let mut g = Grouping::default();
        d.detect(&frame(&people), &mut g).unwrap();
        let got = energy(&people, &g.labels().iter().map(|&l| usize::from(l)).collect::<Vec<_>>(), &c);
        assert_eq!(g, want, "scene {idx:?}: energy {got} against the minimum {e}");
    }
}

fn arb_person(id: u32) -> impl Strategy<Value = Person> {
    let coord = prop_oneof![8 => -6.0f32..6.0, 1 => Just(0.0f32), 1 => Just(f32::NAN), 1 => Just(1e30f32)];
    let angle = prop_oneof![8 => -7.0f32..7.0, 1 => Just(f32::NAN), 1 => Just(f32::INFINITY)];
    (coord.clone(), coord, angle.clone(), proptest::option::of(angle)).prop_map(move |(x, y, t, h)| {
        let p = Person { id, flags: 0, x, y, theta: t, theta_head: 0.0 };
        match h {
            Some(h) => Person { theta_head: h, flags: Person::HAS_HEAD, ..p },
            None => p,
        }
    })
}

fn arb_frame(max: usize) -> impl Strategy<Value = Vec<Person>> {
    (0..=max).prop_flat_map(|n| (0..n as u32).map(arb_person).collect::<Vec<_>>())
}

fn arb_config() -> impl Strategy<Value = OspaceConfig> {
    (0.05f32..2.0, prop::bool::ANY, 0.0f32..4.0, prop_oneof![Just(0.0f32), 0.0f32..0.5], prop::bool::ANY)
        .prop_map(|(stride, spacing, label_cost, visibility, head)| OspaceConfig {
            stride,
            scale: if spacing { StrideScale::Spacing } else { StrideScale::Metric },
            label_cost,
            visibility,
            orientation: if head { Orientation::Head } else { Orientation::Body },
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// Any input, any valid parameters: no panic, and every person in exactly one group, the same
    /// partition every time.
    #[test]
    fn any_frame_gives_a_deterministic_partition(people in arb_frame(MAX_PEOPLE), c in arb_config()) {
        let f = frame(&people);
        let mut d = OspaceDetector::new(c).unwrap();
        let (mut a, mut b) = (Grouping::default(), Grouping::default());
        let r = d.detect(&f, &mut a).unwrap();
        prop_assert_eq!(a.len(), people.len());
        let sizes: usize = (0..a.group_count()).map(|g| a.group_size(g)).sum();
        prop_assert_eq!(sizes, people.len());
        prop_assert!(a.labels().iter().all(|&l| usize::from(l) < a.group_count()));
        let bad = people.iter().filter(|p| {
            let t = if c.orientation == Orientation::Head && p.has_head() && p.theta_head.is_finite() {
                p.theta_head
            } else {
                p.theta
            };
            !(p.x.is_finite() && p.y.is_finite() && t.is_finite())
        }).count();
        prop_assert_eq!(r.non_finite, bad);
        d.detect(&f, &mut b).unwrap();
        prop_assert_eq!(a, b);
    }

    /// Without visibility every step of the descent lowers the cost, so where it settles costs no
    /// more than everyone alone; and on small scenes it is never below the exhaustive minimum
    /// (the independent energy agrees with what the detector optimises).
    #[test]
    fn the_result_is_no_worse_than_everyone_alone(
        people in (1usize..7).prop_flat_map(|n| (0..n as u32).map(|id| (-3.0f32..3.0, -3.0f32..3.0, -4.0f32..4.0)
            .prop_map(move |(x, y, t)| Person::new(id, x, y, t))).collect::<Vec<_>>()),
        stride in 0.2f32..1.2,
        label_cost in 0.05f32..2.0,
    ) {
        let c = OspaceConfig { stride, scale: StrideScale::Metric, label_cost, visibility: 0.0, orientation: Orientation::Body };
        let mut d = OspaceDetector::new(c).unwrap();
        let mut g = Grouping::default();
        let r = d.detect(&frame(&people), &mut g).unwrap();
        let labels: Vec<usize> = g.labels().iter().map(|&l| usize::from(l)).collect();
        let e = energy(&people, &labels, &c);
        if r.converged {
            prop_assert!(e <= people.len() as f64 * f64::from(label_cost) + 1e-6, "{e}");
        }
        let (_, min) = exhaustive(&people, &c);
        prop_assert!(e >= min - 1e-6);
    }
}
