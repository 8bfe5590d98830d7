//! The built-in synthetic crowds of `sang-drivers` as a [`Dataset`]: reception-like scenes with exact
//! ground-truth groups, available on a fresh clone without any downloaded data.

use anyhow::{ensure, Context};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sang_drivers::synthetic::{generate, CrowdConfig, FruinLevel, SyntheticScene};

use super::{AnnotatedFrame, Dataset};

/// `frames` scenes of the default reception crowd drawn with `seed`, named `synthetic:{seed}:{frames}`.
/// Scenes are independent draws 0.1 s apart; every person is in exactly one group (alone = group of
/// one), groups listed in order of their first member.
pub fn load(seed: u64, frames: usize) -> anyhow::Result<Dataset> {
    let config = CrowdConfig::default();
    config.validate().context("default synthetic crowd configuration")?;
    let frames_out = generate(&config, seed, frames)
        .iter()
        .enumerate()
        .map(|(k, s)| annotated(s).with_context(|| format!("synthetic scene {k} of seed {seed}")))
        .collect::<anyhow::Result<Vec<_>>>()?;
    Ok(Dataset { name: format!("synthetic:{seed}:{frames}"), frames: frames_out, gcff_stride_m: None })
}

/// Scenes drawn per generated venue by [`load_venues`].
pub const SCENES_PER_VENUE: usize = 25;

/// `frames` scenes from generated *venues*, named `synthetic-venues:{seed}:{frames}`: every block of
/// [`SCENES_PER_VENUE`] scenes shares one venue, drawn with `seed`: a crowd size range, a share of
/// people alone, a density level, measurement noise, and a geometric scale in [0.6, 1.2] by which
/// the whole scene (group radii, spacing between people and between groups) is stretched about its
/// centroid. Why: real venues differ in exactly these ways (SALSA's groups stand closer than
/// CocktailParty's, Synth's rooms hold 3-12 people), and a detector that learnt one spacing fails at
/// the next venue. The generator's own groups stand closer to their nearest member (median 0.86 m)
/// than SALSA's (0.63-0.74 m), CocktailParty's (0.71 m) or Synth's (0.60 m); the range covers
/// 0.52-1.03 m. Group sizes stay within the generator's 2-6.
pub fn load_venues(seed: u64, frames: usize) -> anyhow::Result<Dataset> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EE_D0F7_E4E5);
    let mut out = Vec::with_capacity(frames);
    let mut venue = 0u64;
    while out.len() < frames {
        let (people_min, people_max) = [(3, 8), (5, 12), (6, 18), (10, 24)][rng.random_range(0..4)];
        let config = CrowdConfig {
            people_min,
            people_max,
            alone_fraction: rng.random_range(0.0..0.35),
            service_levels: vec![FruinLevel::ALL[rng.random_range(0..3)]],
            position_noise_m: rng.random_range(0.0..0.12),
            orientation_noise_rad: rng.random_range(0.0..25f32).to_radians(),
            head_noise_rad: rng.random_range(0.0..15f32).to_radians(),
            ..CrowdConfig::default()
        };
        config.validate().context("generated venue configuration")?;
        let scale: f32 = rng.random_range(0.6..1.2);
        let n = SCENES_PER_VENUE.min(frames - out.len());
        let venue_seed = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(venue);
        for (k, scene) in generate(&config, venue_seed, n).iter().enumerate() {
            let mut f = annotated(scene)
                .with_context(|| format!("generated venue {venue}, scene {k} of seed {seed}"))?;
            f.t = out.len() as f64 * 0.1;
            let n_people = f.people.len().max(1) as f32;
            let cx = f.people.iter().map(|p| p.x).sum::<f32>() / n_people;
            let cy = f.people.iter().map(|p| p.y).sum::<f32>() / n_people;
            for p in &mut f.people {
                p.x = cx + scale * (p.x - cx);
                p.y = cy + scale * (p.y - cy);
            }
            out.push(f);
        }
        venue += 1;
    }
    Ok(Dataset { name: format!("synthetic-venues:{seed}:{frames}"), frames: out, gcff_stride_m: None })
}

fn annotated(scene: &SyntheticScene) -> anyhow::Result<AnnotatedFrame> {
    let people = scene.frame.people();
    let labels = scene.grouping.labels();
    ensure!(labels.len() == people.len(), "grouping covers {} of {} people", labels.len(), people.len());
    let mut groups = vec![Vec::new(); scene.grouping.group_count()];
    for (p, &l) in people.iter().zip(labels) {
        let group =
            groups.get_mut(usize::from(l)).with_context(|| format!("group label {l} out of range"))?;
        group.push(p.id);
    }
    ensure!(groups.iter().all(|g| !g.is_empty()), "grouping has an empty group");
    Ok(AnnotatedFrame { t: scene.t, people: people.to_vec(), groups: Some(groups) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn synthetic_dataset_is_a_partition_of_each_frame() {
        let d = load(3, 20).unwrap();
        assert_eq!(d.name, "synthetic:3:20");
        assert_eq!(d.frames.len(), 20);
        assert_eq!(d.gcff_stride_m, None);
        for (k, f) in d.frames.iter().enumerate() {
            assert!((f.t - k as f64 * 0.1).abs() < 1e-9);
            let groups = f.groups.as_ref().unwrap();
            let mut ids: Vec<u32> = groups.iter().flatten().copied().collect();
            ids.sort_unstable();
            let want: Vec<u32> = (1..=f.people.len() as u32).collect();
            assert_eq!(ids, want, "frame {k}: every person in exactly one group");
            assert!(groups.iter().all(|g| (1..=6).contains(&g.len())));
        }
        assert_eq!(load(3, 20).unwrap(), d);
        assert_ne!(load(4, 20).unwrap().frames, d.frames);
    }

    #[test]
    fn generated_venues_differ_in_spacing_and_are_seeded() {
        let d = load_venues(5, 4 * SCENES_PER_VENUE).unwrap();
        assert_eq!(d.frames.len(), 4 * SCENES_PER_VENUE);
        assert_eq!(load_venues(5, 4 * SCENES_PER_VENUE).unwrap(), d);
        // Median distance to the nearest group-mate, per venue: the venues must not all share one.
        let spacing: Vec<f32> = d
            .frames
            .chunks(SCENES_PER_VENUE)
            .map(|venue| {
                let mut nn: Vec<f32> = Vec::new();
                for f in venue {
                    for g in f.groups.as_ref().unwrap().iter().filter(|g| g.len() > 1) {
                        for &a in g {
                            let pa = f.people.iter().find(|p| p.id == a).unwrap();
                            let best = g
                                .iter()
                                .filter(|&&b| b != a)
                                .map(|&b| f.people.iter().find(|p| p.id == b).unwrap())
                                .map(|pb| (pa.x - pb.x).hypot(pa.y - pb.y))
                                .fold(f32::INFINITY, f32::min);
                            nn.push(best);
                        }
                    }
                }
                nn.sort_by(f32::total_cmp);
                nn[nn.len() / 2]
            })
            .collect();
        let (lo, hi) = spacing.iter().fold((f32::INFINITY, 0f32), |(l, h), &s| (l.min(s), h.max(s)));
        assert!(hi / lo > 1.15, "generated venues all space their groups alike: {spacing:?}");
        for f in &d.frames {
            let mut ids: Vec<u32> = f.groups.as_ref().unwrap().iter().flatten().copied().collect();
            ids.sort_unstable();
            assert_eq!(ids, (1..=f.people.len() as u32).collect::<Vec<_>>());
        }
    }
}
