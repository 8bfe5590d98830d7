//! AHC's group-detection quality on held-out frames, against floors set from measured results
//! (docs/groups.md, "Group detection: AHC") minus a margin, so a regression in features, clustering
//! or scoring shows up here. Real-data cases skip when `../shared/datasets` is absent.

use sang_perception::AhcConfig;
use sang_tools::data::{self, AnnotatedFrame};
use sang_tools::eval::split::{select, SplitPart};
use sang_tools::tune::score_config;

fn test_split_f1(spec: &str, config: AhcConfig) -> f64 {
    let dataset = data::load(spec).expect("dataset loads");
    let annotated: Vec<&AnnotatedFrame> = dataset.frames.iter().filter(|f| f.groups.is_some()).collect();
    let frames: Vec<&AnnotatedFrame> =
        select(annotated.len(), SplitPart::Test, 0.6, 0).into_iter().map(|i| annotated[i]).collect();
    score_config(&config, &frames).expect("AHC runs").f1_t23
}

#[test]
fn tuned_default_groups_synthetic_crowds() {
    // Measured 0.932 on synthetic:0:200's test split.
    let f1 = test_split_f1("synthetic:0:200", AhcConfig::default());
    assert!(f1 >= 0.88, "F1@2/3 {f1}");
    // The thesis's CH rule picks K = N-1 on crowd-like frames (measured 0.330): far below.
    let thesis = test_split_f1("synthetic:0:200", AhcConfig::thesis());
    assert!(thesis < f1 - 0.3, "thesis {thesis} vs tuned {f1}");
}

#[test]
fn tuned_default_on_real_test_splits() {
    if !data::shared_data_available() {
        eprintln!("skipping: ../shared/datasets is absent (set SANG_DATA to run the real-data floors)");
        return;
    }
    // (dataset, measured F1@2/3 on the seed-0 test split); floors are 0.03 below.
    for (spec, measured) in
        [("salsa-ps", 0.898), ("salsa-cpp", 0.725), ("cocktail-party", 0.774), ("synth", 0.922)]
    {
        let f1 = test_split_f1(spec, AhcConfig::default());
        assert!(f1 >= measured - 0.03, "{spec}: F1@2/3 {f1}, measured {measured}");
    }
}
