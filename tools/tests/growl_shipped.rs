//! The shipped GROWL / iGROWL models (models/*.safetensors, built into the binary) load, carry the
//! metadata that says how they were made, and keep their measured quality on SALSA-CPP, which they
//! never saw (floor = measured minus a margin; docs/groups.md, "Group detection: GROWL and iGROWL").

use sang_perception::growl::Decoder;
use sang_tools::data::{self, AnnotatedFrame};
use sang_tools::detect::{run_growl_with, shipped_growl};
use sang_tools::eval::groups::{evaluate, FramePair};

#[test]
fn shipped_models_load_with_their_provenance() {
    for (ensemble, members) in [(false, 1), (true, 5)] {
        let model = shipped_growl(ensemble).expect("shipped model loads");
        assert_eq!(model.members().len(), members);
        let meta = model.metadata();
        for key in ["layers", "training_dataset", "seed", "git_commit"] {
            assert!(meta.keys().any(|k| k.contains(key)), "metadata lacks {key}: {meta:?}");
        }
        assert!(
            meta.values().any(|v| v.contains("CC BY-NC-SA")),
            "metadata lacks the SALSA licence: {meta:?}"
        );
    }
}

#[test]
fn shipped_igrowl_on_salsa_cpp_keeps_its_measured_f1() {
    if !data::shared_data_available() {
        eprintln!(
            "skipping: ../shared/datasets is absent (set SANG_DATA to check the shipped model on SALSA-CPP)"
        );
        return;
    }
    let cpp = data::load("salsa-cpp").expect("SALSA-CPP loads");
    let frames: Vec<&AnnotatedFrame> = cpp.frames.iter().filter(|f| f.groups.is_some()).collect();
    let truth: Vec<&Vec<Vec<u32>>> = frames.iter().filter_map(|f| f.groups.as_ref()).collect();
    let model = shipped_growl(true).expect("shipped iGROWL loads");
    // Measured on all 499 annotated frames: 0.769 (average-linkage), 0.612 (threshold).
    for (decoder, measured) in [(Decoder::AverageLinkage, 0.769), (Decoder::Threshold, 0.612)] {
        let run = run_growl_with(&model, decoder, &frames).expect("iGROWL runs");
        let pairs: Vec<FramePair> =
            run.groups.iter().zip(&truth).map(|(d, t)| FramePair::new(d, t)).collect();
        let f1 = evaluate(&pairs).f1_t23;
        assert!(f1 >= measured - 0.03, "{}: F1@2/3 {f1}, measured {measured}", decoder.name());
    }
}
