//! The built-in synthetic crowds of `sang-drivers` as a [`Dataset`]: reception-like scenes with exact
//! ground-truth groups, available on a fresh clone without any downloaded data.

use anyhow::{ensure, Context};
use sang_drivers::synthetic::{generate, CrowdConfig, SyntheticScene};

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
}
