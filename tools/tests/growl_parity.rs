//! The onboard GROWL inference (sang-perception) computes the same link probabilities as the candle
//! forward pass the trainer optimises, to 1e-5, on random graphs and weights.

use std::collections::BTreeMap;
use std::f32::consts::PI;

use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sang_perception::growl::{
    Aggregator, Decoder, GraphInputs, GraphSpec, GrowlDetector, GrowlModel, MemberWeights, Orientation,
    TENSORS,
};
use sang_perception::Person;
use sang_tools::train::growl::{forward_probabilities, init_member};

/// PyTorch-style initial weights scaled up, so probabilities spread over (0, 1) instead of sitting
/// near 0.5 and the comparison exercises every ReLU regime.
fn weights(seed: u64, gain: f32) -> MemberWeights {
    let mut w = init_member(&mut ChaCha8Rng::seed_from_u64(seed));
    for (suffix, _) in TENSORS {
        let v: Vec<f32> = w.tensor(suffix).unwrap().iter().map(|x| x * gain).collect();
        w.set_tensor(suffix, &v).unwrap();
    }
    w
}

fn person() -> impl Strategy<Value = (f32, f32, f32, f32, bool)> {
    (-8.0f32..8.0, -6.0f32..6.0, -PI..PI, -PI..PI, any::<bool>())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn onboard_equals_candle(
        people in prop::collection::vec(person(), 1..=40),
        seed in 0u64..1_000,
        gain in 1.0f32..4.0,
        gaussian in any::<bool>(),
        head in any::<bool>(),
        spread in 0.05f32..1.5,
    ) {
        let people: Vec<Person> = people
            .iter()
            .enumerate()
            .map(|(i, &(x, y, t, th, has))| {
                let p = Person::new(i as u32, x * spread, y * spread, t);
                if has { p.with_head(th) } else { p }
            })
            .collect();
        let spec = GraphSpec {
            orientation: if head { Orientation::Head } else { Orientation::Body },
            aggregator: if gaussian { Aggregator::Gaussian { sigma_m: 1.2 } } else { Aggregator::Mean },
            ..GraphSpec::default()
        };
        let w = weights(seed, gain);
        let model = GrowlModel::new(vec![w.clone()], spec, BTreeMap::new()).unwrap();
        let mut detector = GrowlDetector::new(&model, Decoder::Threshold);
        detector.predict(&people).unwrap();

        let mut graph = GraphInputs::new_boxed();
        graph.build(&people, &spec).unwrap();
        let candle = forward_probabilities(&w, &[&graph]).unwrap().remove(0);
        let n = people.len();
        prop_assert_eq!(candle.len(), n * n);
        for i in 0..n {
            for j in 0..n {
                if i == j {
                    continue;
                }
                let (a, b) = (detector.probability(i, j).unwrap(), candle[i * n + j]);
                prop_assert!((a - b).abs() <= 1e-5, "n={} ({},{}): onboard {} candle {}", n, i, j, a, b);
            }
        }
    }
}

#[test]
fn candle_batches_graphs_of_different_sizes_independently() {
    // Padding must not leak into real nodes: a graph's probabilities are the same alone or batched.
    let spec = GraphSpec::default();
    let w = weights(3, 2.0);
    let mk = |n: usize, k: f32| -> Box<GraphInputs> {
        let people: Vec<Person> = (0..n)
            .map(|i| {
                Person::new(
                    i as u32,
                    (i as f32 * 1.3 + k).sin() * 3.0,
                    (i as f32 * 0.7).cos() * 2.0,
                    i as f32,
                )
            })
            .collect();
        let mut g = GraphInputs::new_boxed();
        g.build(&people, &spec).unwrap();
        g
    };
    let (a, b) = (mk(3, 0.0), mk(11, 1.0));
    let alone = forward_probabilities(&w, &[&a]).unwrap().remove(0);
    let batched = forward_probabilities(&w, &[&a, &b]).unwrap();
    for (x, y) in alone.iter().zip(&batched[0]) {
        assert!((x - y).abs() <= 1e-6);
    }
    assert_eq!(batched[1].len(), 121);
}
