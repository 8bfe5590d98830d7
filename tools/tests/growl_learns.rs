//! GROWL learns F-formations: trained briefly on seeded synthetic crowds, it beats position-only
//! baselines on the held-out frames by a wide margin. Also: training is reproducible, and the weights
//! file it writes round-trips through the onboard reader with its metadata.

use std::time::Instant;

use sang_perception::ahc::AhcConfig;
use sang_perception::features::TopDownFeatures;
use sang_perception::growl::{Decoder, GrowlModel, FORMAT};
use sang_tools::data::{self, AnnotatedFrame};
use sang_tools::detect::run_ahc;
use sang_tools::detect::run_growl_with;
use sang_tools::eval::groups::{evaluate, FramePair};
use sang_tools::eval::split::train_test;
use sang_tools::train::growl::{train_growl, GrowlTrainOptions, TrainingData};

fn f1(groups: &[Vec<Vec<u32>>], frames: &[&AnnotatedFrame]) -> f64 {
    let pairs: Vec<FramePair> =
        groups.iter().zip(frames).map(|(d, f)| FramePair::new(d, f.groups.as_ref().unwrap())).collect();
    evaluate(&pairs).f1_t23
}

/// Connected components of pairs closer than `d` metres: what position alone can do.
fn distance_threshold(frames: &[&AnnotatedFrame], d: f32) -> Vec<Vec<Vec<u32>>> {
    frames
        .iter()
        .map(|f| {
            let n = f.people.len();
            let mut label: Vec<usize> = (0..n).collect();
            // Naive union by relabelling: tiny frames.
            for i in 0..n {
                for j in (i + 1)..n {
                    let (a, b) = (&f.people[i], &f.people[j]);
                    if ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt() < d && label[i] != label[j] {
                        let (from, to) = (label[j], label[i]);
                        label.iter_mut().filter(|l| **l == from).for_each(|l| *l = to);
                    }
                }
            }
            let mut groups: Vec<Vec<u32>> = Vec::new();
            let mut seen: Vec<usize> = Vec::new();
            for (&l, p) in label.iter().zip(&f.people) {
                match seen.iter().position(|&s| s == l) {
                    Some(g) => groups[g].push(p.id),
                    None => {
                        seen.push(l);
                        groups.push(vec![p.id]);
                    }
                }
            }
            groups
        })
        .collect()
}

fn options() -> GrowlTrainOptions {
    GrowlTrainOptions {
        epochs: 15,
        data: TrainingData {
            dataset: "synthetic:7:300".into(),
            split_fraction: Some(0.6),
            split_seed: Some(7),
        },
        seed: 7,
        ..GrowlTrainOptions::default()
    }
}

#[test]
fn growl_beats_position_only_baselines_on_synthetic_crowds() {
    let d = data::load("synthetic:7:300").unwrap();
    let frames: Vec<&AnnotatedFrame> = d.frames.iter().collect();
    let (train_idx, test_idx) = train_test(frames.len(), 0.6, 7);
    let train: Vec<&AnnotatedFrame> = train_idx.iter().map(|&i| frames[i]).collect();
    let test: Vec<&AnnotatedFrame> = test_idx.iter().map(|&i| frames[i]).collect();

    let start = Instant::now();
    let trained = train_growl(&train, &options(), false).unwrap();
    let seconds = start.elapsed().as_secs_f64();
    let model = trained.model().unwrap();
    let growl = f1(&run_growl_with(&model, Decoder::Threshold, &test).unwrap().groups, &test);
    let growl_al = f1(&run_growl_with(&model, Decoder::AverageLinkage, &test).unwrap().groups, &test);
    let ahc_pos = AhcConfig { features: TopDownFeatures::Position, ..AhcConfig::thesis() };
    let ahc = f1(&run_ahc(&ahc_pos, &test).unwrap().groups, &test);
    let best_threshold = [0.8f32, 1.0, 1.2, 1.4, 1.6, 1.8, 2.0]
        .iter()
        .map(|&t| f1(&distance_threshold(&test, t), &test))
        .fold(0.0, f64::max);
    eprintln!(
        "synthetic:7:300 ({} train / {} test frames, {:.1} s training, loss {:.4}): GROWL F1@2/3 {growl:.3} \
         (average-linkage {growl_al:.3}); AHC positions {ahc:.3}; best distance threshold {best_threshold:.3}",
        train.len(),
        test.len(),
        seconds,
        trained.final_loss()
    );
    assert!(growl > 0.8, "GROWL F1@2/3 {growl:.3}");
    assert!(growl_al > 0.8, "GROWL (average linkage) F1@2/3 {growl_al:.3}");
    assert!(growl > ahc + 0.1, "GROWL {growl:.3} vs AHC on positions {ahc:.3}");
    assert!(growl > best_threshold + 0.1, "GROWL {growl:.3} vs distance threshold {best_threshold:.3}");
}

#[test]
fn training_is_reproducible_and_the_file_round_trips() {
    let d = data::load("synthetic:3:40").unwrap();
    let frames: Vec<&AnnotatedFrame> = d.frames.iter().collect();
    let opts = GrowlTrainOptions { epochs: 3, ensemble: 2, downsample: Some(50), ..options() };
    let a = train_growl(&frames, &opts, false).unwrap();
    let b = train_growl(&frames, &opts, false).unwrap();
    assert_eq!(a.members, b.members, "same seed, same weights, bit for bit");
    assert_eq!(a.loss_history, b.loss_history);
    let c = train_growl(&frames, &GrowlTrainOptions { seed: 8, ..opts.clone() }, false).unwrap();
    assert_ne!(a.members, c.members);
    // Downsampling to S_n - S_p < 50 (directed counts).
    for s in &a.samples {
        assert!(s.dropped > 0);
        assert!((s.negative - s.dropped) as i64 - (s.positive as i64) < 50, "{s:?}");
        assert_eq!(s.positive % 2, 0);
    }

    let dir = std::env::temp_dir().join(format!("sang-growl-roundtrip-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("tiny.safetensors");
    a.write(&path).unwrap();
    let m = GrowlModel::from_file(&path).unwrap();
    assert_eq!(m.members(), &a.members[..]);
    let meta = m.metadata();
    for key in [
        "format",
        "members",
        "embed",
        "aggregator",
        "orientation",
        "scale_rule",
        "training_dataset",
        "training_frames",
        "training_split_fraction",
        "epochs",
        "lr",
        "downsample_x",
        "ensemble_k",
        "final_loss",
        "loss_history",
        "git_commit",
        "tool",
    ] {
        assert!(meta.contains_key(key), "metadata lacks {key}: {meta:?}");
    }
    assert_eq!(meta["format"], FORMAT);
    assert_eq!(meta["members"], "2");
    assert_eq!(meta["downsample_x"], "50");
    assert!(!meta.contains_key("licence"), "synthetic data carries no licence note");
    let history: Vec<Vec<f64>> = serde_json::from_str(&meta["loss_history"]).unwrap();
    assert_eq!(history.len(), 2);
    assert_eq!(history[0].len(), 3);
    python_reads(&path);
    std::fs::remove_dir_all(&dir).ok();
}

/// DESIGN.md: Python's `safetensors` must read the weights. Skipped (with a message) where Python or
/// the package is missing (`pip install -r tools/python/requirements.txt`).
fn python_reads(path: &std::path::Path) {
    let script = "import sys\nfrom safetensors.numpy import load_file\nfrom safetensors import safe_open\n\
                  t = load_file(sys.argv[1])\nassert t['members.1.pred1.weight'].shape == (20, 43)\n\
                  m = safe_open(sys.argv[1], 'np').metadata()\nassert m['format'] == 'sang-growl-v1'\n\
                  print(len(t))";
    match std::process::Command::new("python3").arg("-c").arg(script).arg(path).output() {
        Ok(o) if o.status.success() => assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), "16"),
        Ok(o) if String::from_utf8_lossy(&o.stderr).contains("No module named") => {
            eprintln!("skipping the Python check: safetensors is not installed")
        }
        Ok(o) => panic!("python could not read the weights: {}", String::from_utf8_lossy(&o.stderr)),
        Err(_) => eprintln!("skipping the Python check: no python3"),
    }
}

#[test]
fn salsa_models_carry_the_licence_note() {
    use sang_tools::train::growl::licence_note;
    assert!(licence_note("salsa-ps (../shared/datasets/salsa/ps)").unwrap().contains("CC BY-NC-SA 3.0"));
    assert_eq!(licence_note("synthetic:7:300"), None);
}

#[test]
fn a_model_of_several_venues_names_every_licence() {
    use sang_tools::train::growl::licence_notes;
    let notes = licence_notes("salsa-cpp + cocktail-party + synth + synthetic:1000:400").unwrap();
    assert!(
        notes.contains("SALSA") && notes.contains("CocktailParty") && notes.contains("Cristani"),
        "{notes}"
    );
    assert_eq!(licence_notes("synthetic:1000:400"), None);
    assert_eq!(licence_notes("salsa-ps + salsa-cpp").unwrap().matches("SALSA").count(), 1);
}
