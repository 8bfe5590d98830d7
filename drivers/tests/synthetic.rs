//! The synthetic crowd generator: determinism, F-formation geometry, densities, capacity, errors.

use std::collections::BTreeMap;

use proptest::prelude::*;
use sang_drivers::synthetic::{
    generate, Arrangement, ConfigError, CrowdConfig, CrowdGenerator, FruinLevel, SyntheticScene,
    FRAME_PERIOD_S, MAX_GROUPS,
};
use sang_perception::MAX_PEOPLE;

/// Every number of a scene as raw bits, so comparisons are bitwise (not `==` on floats).
fn bits(s: &SyntheticScene) -> Vec<u64> {
    let mut v = vec![s.t.to_bits(), s.frame.t.to_bits(), s.frame.flags as u64, s.frame.len() as u64];
    for p in s.frame.people() {
        v.extend([
            p.id as u64,
            p.flags as u64,
            p.x.to_bits() as u64,
            p.y.to_bits() as u64,
            p.theta.to_bits() as u64,
            p.theta_head.to_bits() as u64,
        ]);
    }
    v.extend(s.grouping.labels().iter().map(|&l| l as u64));
    v.extend([s.level as u64, s.hall.0.to_bits() as u64, s.hall.1.to_bits() as u64, s.relaxed as u64]);
    for (&(l, a), o) in s.arrangements.iter().zip(s.arrangements.ospaces()) {
        v.extend([l as u64, a as u64, o.x.to_bits() as u64, o.y.to_bits() as u64, o.radius.to_bits() as u64]);
    }
    v
}

fn angle_diff(a: f32, b: f32) -> f32 {
    let d = (a - b).rem_euclid(std::f32::consts::TAU);
    d.min(std::f32::consts::TAU - d)
}

/// Checks the invariants every scene of `config` must satisfy; returns a description of the first
/// violation.
fn check_scene(s: &SyntheticScene, config: &CrowdConfig, index: usize) -> Result<(), String> {
    let n = s.frame.len();
    if !(config.people_min..=config.people_max).contains(&n) {
        return Err(format!("{n} people outside {}..={}", config.people_min, config.people_max));
    }
    if s.frame.overflowed() {
        return Err("frame overflowed".into());
    }
    if (s.t - index as f64 * FRAME_PERIOD_S).abs() > 1e-9 || s.frame.t != s.t {
        return Err(format!("t {} for scene {index}", s.t));
    }
    for (i, p) in s.frame.people().iter().enumerate() {
        if p.id != i as u32 + 1 {
            return Err(format!("id {} at index {i}", p.id));
        }
        if !p.is_finite() || !p.has_head() {
            return Err(format!("person {i} not finite or without head: {p:?}"));
        }
    }
    let g = &s.grouping;
    if g.len() != n {
        return Err(format!("grouping covers {} of {n}", g.len()));
    }
    if g.labels().iter().any(|&l| usize::from(l) >= g.group_count()) {
        return Err("label out of range".into());
    }
    let mut groups_of_two_plus = 0;
    for label in 0..g.group_count() {
        let size = g.group_size(label);
        let arr = s.arrangements.get(label);
        match size {
            0 => return Err(format!("empty group {label}")),
            1 => {
                if arr.is_some() {
                    return Err(format!("person alone {label} has an arrangement"));
                }
            }
            _ => {
                groups_of_two_plus += 1;
                if !(config.group_size_min..=config.group_size_max).contains(&size) {
                    return Err(format!("group size {size} outside config"));
                }
                let Some(a) = arr else { return Err(format!("group {label} has no arrangement")) };
                let (lo, hi) = a.sizes();
                if !(lo..=hi).contains(&size) {
                    return Err(format!("{a} with {size} people"));
                }
                if s.arrangements.ospace(label).is_none() {
                    return Err(format!("group {label} has no o-space"));
                }
            }
        }
    }
    if s.arrangements.len() != groups_of_two_plus || s.arrangements.len() > MAX_GROUPS {
        return Err("arrangement list does not match the groups".into());
    }
    if !s.arrangements.windows(2).all(|w| w[0].0 < w[1].0) {
        return Err("arrangements not in label order".into());
    }
    if !s.relaxed {
        let (lo, hi) = s.level.area_per_person_m2();
        let a = s.area_per_person();
        if !(lo * 0.9999..hi).contains(&a) {
            return Err(format!("{a} m²/person outside level {} ({lo}..{hi})", s.level));
        }
    }
    if !config.service_levels.contains(&s.level) {
        return Err(format!("level {} not configured", s.level));
    }
    Ok(())
}

#[test]
fn same_seed_same_bits_different_seed_different_scenes() {
    let cfg = CrowdConfig::default();
    let a = generate(&cfg, 7, 40);
    let b = generate(&cfg, 7, 40);
    assert_eq!(a.len(), 40);
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(bits(x), bits(y));
    }
    let c = generate(&cfg, 8, 40);
    assert!(a.iter().zip(&c).all(|(x, y)| bits(x) != bits(y)), "seed 8 repeated a scene of seed 7");
    // Consecutive scenes are independent draws, not copies.
    assert!(a.windows(2).all(|w| bits(&w[0]) != bits(&w[1])));
}

#[test]
fn generator_sequence_random_access_and_generate_agree() {
    let cfg = CrowdConfig::default();
    let all = generate(&cfg, 99, 12);
    let mut g = CrowdGenerator::new(cfg.clone(), 99).unwrap();
    for (k, s) in all.iter().enumerate() {
        assert_eq!(bits(&g.next_scene()), bits(s));
        assert_eq!(bits(&g.scene(k as u64)), bits(s));
        check_scene(s, &cfg, k).unwrap();
    }
    // A shorter run is a prefix of a longer one.
    assert_eq!(bits(&generate(&cfg, 99, 3)[2]), bits(&all[2]));
}

#[test]
fn every_arrangement_and_level_occurs_with_valid_sizes_and_densities() {
    let cfg = CrowdConfig::default();
    let scenes = generate(&cfg, 2024, 300);
    let mut arrangements = BTreeMap::new();
    let mut levels = BTreeMap::new();
    let (mut people, mut alone, mut relaxed) = (0usize, 0usize, 0usize);
    for (k, s) in scenes.iter().enumerate() {
        check_scene(s, &cfg, k).unwrap_or_else(|e| panic!("scene {k}: {e}"));
        for &(_, a) in s.arrangements.iter() {
            *arrangements.entry(a).or_insert(0) += 1;
        }
        *levels.entry(s.level).or_insert(0) += 1;
        people += s.frame.len();
        alone += (0..s.grouping.group_count()).filter(|&g| s.grouping.group_size(g) == 1).count();
        relaxed += usize::from(s.relaxed);
    }
    for a in Arrangement::ALL {
        assert!(arrangements.get(&a).copied().unwrap_or(0) >= 10, "{a} rare: {arrangements:?}");
    }
    for l in FruinLevel::ALL {
        assert!(levels.get(&l).copied().unwrap_or(0) >= 50, "level {l} rare: {levels:?}");
    }
    // A fifth alone by configuration, plus the few leftovers that could not make a group.
    let frac = alone as f32 / people as f32;
    assert!((0.15..0.3).contains(&frac), "alone fraction {frac}");
    // The default config always fits within its level.
    assert_eq!(relaxed, 0);
}

#[test]
fn densest_level_fits_without_leaving_the_level() {
    let cfg = CrowdConfig {
        people_min: 20,
        people_max: 40,
        alone_fraction: 0.1,
        service_levels: vec![FruinLevel::D],
        ..CrowdConfig::default()
    };
    let scenes = generate(&cfg, 5, 200);
    for (k, s) in scenes.iter().enumerate() {
        check_scene(s, &cfg, k).unwrap_or_else(|e| panic!("scene {k}: {e}"));
    }
    let relaxed = scenes.iter().filter(|s| s.relaxed).count();
    assert_eq!(relaxed, 0, "{relaxed} of 200 dense scenes left level D");
}

#[test]
fn without_noise_members_face_their_ospace_centre_and_nobody_overlaps() {
    let cfg = CrowdConfig::default().noiseless();
    for (k, s) in generate(&cfg, 11, 300).iter().enumerate() {
        let people = s.frame.people();
        for (&(label, a), o) in s.arrangements.iter().zip(s.arrangements.ospaces()) {
            assert_eq!(o.label, label);
            let mut members = 0;
            for i in s.grouping.members(label) {
                let p = people[i];
                let to_centre = (o.y - p.y).atan2(o.x - p.x);
                assert!(
                    angle_diff(p.theta, to_centre) < 1e-3,
                    "scene {k} {a}: member {i} faces {} not {to_centre}",
                    p.theta
                );
                assert_eq!(p.theta_head, p.theta);
                let r = (o.x - p.x).hypot(o.y - p.y);
                assert!(r <= o.radius + 1e-4 && r > 0.3, "scene {k} {a}: member at {r} of ring {}", o.radius);
                members += 1;
            }
            assert!(members >= 2);
            // Nobody else stands inside the group's ring.
            for (i, p) in people.iter().enumerate() {
                if usize::from(s.grouping.labels()[i]) != label {
                    let r = (o.x - p.x).hypot(o.y - p.y);
                    assert!(r > o.radius + 0.2, "scene {k}: person {i} inside the ring of {a} ({r})");
                }
            }
        }
        for i in 0..people.len() {
            let p = people[i];
            assert!((0.0..=s.hall.0).contains(&p.x) && (0.0..=s.hall.1).contains(&p.y), "scene {k}: outside");
            for q in &people[i + 1..] {
                let d = (p.x - q.x).hypot(p.y - q.y);
                assert!(d >= 0.54, "scene {k}: people {} and {} are {d} m apart", p.id, q.id);
            }
        }
    }
}

#[test]
fn neighbours_stand_at_conversational_distance() {
    let cfg = CrowdConfig::default().noiseless();
    for s in generate(&cfg, 3, 200) {
        let people = s.frame.people();
        for &(label, a) in s.arrangements.iter() {
            let m: Vec<_> = s.grouping.members(label).map(|i| people[i]).collect();
            for (i, p) in m.iter().enumerate() {
                // Each member's nearest fellow member is within ~0.55-1.3 m (1.2 m plus slot jitter).
                let nearest =
                    m.iter().enumerate().filter(|&(j, _)| j != i).map(|(_, q)| (p.x - q.x).hypot(p.y - q.y));
                let nearest = nearest.fold(f32::INFINITY, f32::min);
                assert!((0.54..1.3).contains(&nearest), "{a}: nearest neighbour {nearest}");
            }
        }
    }
}

#[test]
fn noise_is_added_after_placement() {
    let noisy_cfg = CrowdConfig::default();
    let exact = generate(&noisy_cfg.clone().noiseless(), 21, 50);
    let noisy = generate(&noisy_cfg, 21, 50);
    let (mut sum_d2, mut sum_t2, mut sum_h2, mut n) = (0f64, 0f64, 0f64, 0f64);
    for (e, s) in exact.iter().zip(&noisy) {
        // Same layout, grouping and hall: the noise draws do not depend on the noise levels.
        assert_eq!(e.grouping, s.grouping);
        assert_eq!(e.hall, s.hall);
        for (p, q) in e.frame.people().iter().zip(s.frame.people()) {
            sum_d2 += f64::from((p.x - q.x).powi(2) + (p.y - q.y).powi(2)) / 2.0;
            sum_t2 += f64::from(angle_diff(p.theta, q.theta).powi(2));
            sum_h2 += f64::from(angle_diff(q.theta_head, q.theta).powi(2));
            n += 1.0;
        }
    }
    let sd = |s: f64| (s / n).sqrt() as f32;
    let close = |got: f32, want: f32| (got - want).abs() < 0.15 * want;
    assert!(close(sd(sum_d2), noisy_cfg.position_noise_m), "position sd {}", sd(sum_d2));
    assert!(close(sd(sum_t2), noisy_cfg.orientation_noise_rad), "orientation sd {}", sd(sum_t2));
    assert!(close(sd(sum_h2), noisy_cfg.head_noise_rad), "head sd {}", sd(sum_h2));
}

#[test]
fn full_frames_respect_capacity() {
    let cfg = CrowdConfig { people_min: MAX_PEOPLE, people_max: MAX_PEOPLE, ..CrowdConfig::default() };
    for (k, s) in generate(&cfg, 1, 30).iter().enumerate() {
        assert_eq!(s.frame.len(), MAX_PEOPLE);
        check_scene(s, &cfg, k).unwrap_or_else(|e| panic!("scene {k}: {e}"));
    }
    // Only pairs and nobody alone: the most groups a frame can hold.
    let pairs = CrowdConfig {
        people_min: MAX_PEOPLE,
        people_max: MAX_PEOPLE,
        group_size_min: 2,
        group_size_max: 2,
        alone_fraction: 0.0,
        ..CrowdConfig::default()
    };
    for (k, s) in generate(&pairs, 2, 10).iter().enumerate() {
        assert_eq!(s.arrangements.len(), MAX_GROUPS);
        check_scene(s, &pairs, k).unwrap_or_else(|e| panic!("scene {k}: {e}"));
    }
}

#[test]
fn invalid_configs_are_rejected() {
    let d = CrowdConfig::default;
    let cases = [
        (CrowdConfig { people_min: 0, ..d() }, ConfigError::NoPeople),
        (CrowdConfig { people_min: 10, people_max: 9, ..d() }, ConfigError::PeopleRange { min: 10, max: 9 }),
        (
            CrowdConfig { people_max: MAX_PEOPLE + 1, ..d() },
            ConfigError::TooManyPeople { max: MAX_PEOPLE + 1, capacity: MAX_PEOPLE },
        ),
        (CrowdConfig { group_size_min: 1, ..d() }, ConfigError::GroupSizes { min: 1, max: 6 }),
        (CrowdConfig { group_size_max: 7, ..d() }, ConfigError::GroupSizes { min: 2, max: 7 }),
        (
            CrowdConfig { group_size_min: 4, group_size_max: 3, ..d() },
            ConfigError::GroupSizes { min: 4, max: 3 },
        ),
        (CrowdConfig { alone_fraction: 1.5, ..d() }, ConfigError::AloneFraction(1.5)),
        (CrowdConfig { service_levels: vec![], ..d() }, ConfigError::NoServiceLevel),
        (
            CrowdConfig { position_noise_m: -0.1, ..d() },
            ConfigError::Noise { name: "position_noise_m", value: -0.1 },
        ),
    ];
    for (cfg, want) in cases {
        assert_eq!(cfg.validate(), Err(want.clone()));
        assert_eq!(CrowdGenerator::new(cfg.clone(), 0).err(), Some(want));
        assert!(generate(&cfg, 0, 5).is_empty());
    }
    let nan = CrowdConfig { alone_fraction: f32::NAN, ..d() };
    assert!(matches!(nan.validate(), Err(ConfigError::AloneFraction(_))));
    let inf = CrowdConfig { orientation_noise_rad: f32::INFINITY, ..d() };
    assert!(matches!(inf.validate(), Err(ConfigError::Noise { name: "orientation_noise_rad", .. })));
    assert_eq!(d().validate(), Ok(()));
}

#[test]
fn fruin_levels_are_contiguous_and_ordered() {
    let (b_lo, b_hi) = FruinLevel::B.area_per_person_m2();
    let (c_lo, c_hi) = FruinLevel::C.area_per_person_m2();
    let (d_lo, d_hi) = FruinLevel::D.area_per_person_m2();
    assert!((b_lo - 2.32).abs() < 0.01 && (b_hi - 3.25).abs() < 0.01);
    assert_eq!((c_hi, d_hi), (b_lo, c_lo));
    assert!((d_lo - 0.93).abs() < 0.01);
    assert_eq!(FruinLevel::of_area_per_person(2.05), Some(FruinLevel::C)); // RICA, 22.1 ft²
    assert_eq!(FruinLevel::of_area_per_person(0.5), None);
}

fn config_strategy() -> impl Strategy<Value = CrowdConfig> {
    (
        1usize..=MAX_PEOPLE,
        0usize..=MAX_PEOPLE,
        2usize..=6,
        0usize..=4,
        0f32..=1.0,
        proptest::sample::subsequence(FruinLevel::ALL.to_vec(), 1..=3),
        0f32..0.3,
        0f32..0.5,
    )
        .prop_map(|(min, extra, gmin, gextra, alone, levels, pos, ori)| CrowdConfig {
            people_min: min,
            people_max: (min + extra).min(MAX_PEOPLE),
            group_size_min: gmin,
            group_size_max: (gmin + gextra).min(6),
            alone_fraction: alone,
            service_levels: levels,
            position_noise_m: pos,
            orientation_noise_rad: ori,
            head_noise_rad: ori / 2.0,
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn any_seed_and_valid_config_gives_valid_partitions(seed in any::<u64>(), cfg in config_strategy()) {
        prop_assert_eq!(cfg.validate(), Ok(()));
        let g = CrowdGenerator::new(cfg.clone(), seed).unwrap();
        for k in [0u64, 1, 1000] {
            let s = g.scene(k);
            if let Err(e) = check_scene(&s, &cfg, k as usize) {
                return Err(TestCaseError::fail(format!("scene {k}: {e}")));
            }
        }
    }
}
