//! The onboard policy (`sang_planner::policy::PolicyNet`) equals the candle forward pass used in
//! training to 1e-5, over multi-step sequences with the LSTM state carried (and reset mid-way).

use std::collections::BTreeMap;

use candle_core::{Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sang_planner::observation::OBS_LEN;
use sang_planner::policy::init_weights;
use sang_planner::policy::{LstmState, PolicyArch, PolicyNet, LSTM_HIDDEN};
use sang_planner::robot::N_ACTIONS;
use sang_tools::train::policy::forward_sequence;

fn check(arch: PolicyArch, seed: u64) {
    let dev = Device::Cpu;
    let (steps, n) = (12usize, 3usize);
    // The initialiser's weights (realistic magnitudes), except the policy head, which it scales by
    // 0.01 for a near-uniform first policy: undo that so the logits differ.
    let mut weights = init_weights(&arch, seed);
    let policy = arch.tensor_shapes().iter().position(|(n, _)| *n == "policy.weight").unwrap();
    for x in weights[policy].iter_mut() {
        *x *= 100.0;
    }
    // A non-unit scalar gain, as the shipped policies use.
    let gain = 10.0f32;
    let meta = BTreeMap::from([(sang_planner::policy::SCALAR_GAIN_KEY.to_owned(), gain.to_string())]);
    let mut net = PolicyNet::new(arch, weights.clone(), meta).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let obs: Vec<f32> = (0..steps * n * OBS_LEN).map(|_| rng.random::<f32>() * 1.2 - 0.1).collect();
    // Env 1's episode ends after step 4: its state is zeroed before step 5.
    let mut masks = vec![1.0f32; steps * n];
    masks[4 * n + 1] = 0.0;

    let w: Vec<Tensor> = arch
        .tensor_shapes()
        .iter()
        .zip(&weights)
        .map(|((_, s), v)| Tensor::from_slice(v, s.as_slice(), &dev).unwrap())
        .collect();
    let obs_t = Tensor::from_slice(&obs, (steps * n, OBS_LEN), &dev).unwrap();
    let zeros = Tensor::zeros((n, LSTM_HIDDEN), candle_core::DType::F32, &dev).unwrap();
    let masks_t = Tensor::from_slice(&masks, (steps, n), &dev).unwrap();
    let (logits, values, h, c) =
        forward_sequence(&w, &arch, gain, &obs_t, steps, &zeros, &zeros, Some(&masks_t)).unwrap();
    let logits = logits.to_vec2::<f32>().unwrap();
    let values = values.to_vec1::<f32>().unwrap();
    let (h, c) = (h.to_vec2::<f32>().unwrap(), c.to_vec2::<f32>().unwrap());

    let mut states = vec![LstmState::default(); n];
    let mut worst = 0.0f32;
    for t in 0..steps {
        for (e, state) in states.iter_mut().enumerate() {
            let k = t * n + e;
            let out = net.act(&obs[k * OBS_LEN..(k + 1) * OBS_LEN], state).unwrap();
            for (a, b) in out.logits.iter().zip(&logits[k]) {
                worst = worst.max((a - b).abs());
            }
            worst = worst.max((out.value - values[k]).abs());
            if masks[k] == 0.0 {
                state.reset();
            }
        }
    }
    for e in 0..n {
        for j in 0..LSTM_HIDDEN {
            worst = worst.max((states[e].h[j] - h[e][j]).abs()).max((states[e].c[j] - c[e][j]).abs());
        }
    }
    let scale = logits.iter().flatten().fold(0.0f32, |m, x| m.max(x.abs()));
    println!("{arch:?}: max |difference| {worst:e} (logit scale {scale})");
    assert!(scale > 1e-3, "degenerate test: logits are all ~0");
    assert!(worst <= 1e-5, "{arch:?}: onboard and candle differ by {worst}");
}

#[test]
fn onboard_equals_candle() {
    check(PolicyArch::tiny(3), 1);
    check(PolicyArch::tiny(4), 2);
    check(PolicyArch::small(4), 3);
    check(PolicyArch::thesis(4), 4);
}

/// The A2C loss's sign and wiring: with returns 1 for action 3 and 0 otherwise, a few Adam steps
/// raise action 3's probability and lower the others'.
#[test]
fn a2c_update_moves_towards_rewarded_actions() {
    use candle_nn::{AdamW, Optimizer, ParamsAdamW};
    use sang_tools::train::policy::{a2c_loss, vars_of};
    let arch = PolicyArch::tiny(4);
    let dev = Device::Cpu;
    let vars = vars_of(&arch, &init_weights(&arch, 5), &dev).unwrap();
    let mut opt =
        AdamW::new(vars.clone(), ParamsAdamW { lr: 1e-3, weight_decay: 0.0, ..Default::default() }).unwrap();
    let (steps, n) = (20usize, 4usize);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let obs: Vec<f32> = (0..steps * n * OBS_LEN).map(|_| rng.random::<f32>()).collect();
    let obs = Tensor::from_slice(&obs, (steps * n, OBS_LEN), &dev).unwrap();
    let acts: Vec<u32> = (0..steps * n).map(|k| (k % N_ACTIONS) as u32).collect();
    let rets: Vec<f32> = acts.iter().map(|&a| if a == 3 { 1.0 } else { 0.0 }).collect();
    let acts = Tensor::from_slice(&acts, steps * n, &dev).unwrap();
    let rets = Tensor::from_slice(&rets, steps * n, &dev).unwrap();
    let zeros = Tensor::zeros((n, LSTM_HIDDEN), candle_core::DType::F32, &dev).unwrap();
    let masks = Tensor::ones((steps, n), candle_core::DType::F32, &dev).unwrap();
    let p3 = |vars: &[candle_core::Var]| -> f32 {
        let w: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
        let (l, _, _, _) = forward_sequence(&w, &arch, 1.0, &obs, steps, &zeros, &zeros, None).unwrap();
        let p = candle_nn::ops::softmax_last_dim(&l).unwrap().mean(0).unwrap().to_vec1::<f32>().unwrap();
        p[3]
    };
    let before = p3(&vars);
    for _ in 0..30 {
        let w: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
        let loss = a2c_loss(
            &w,
            &arch,
            1.0,
            &obs,
            steps,
            (&zeros, &zeros),
            &masks,
            &acts,
            None,
            (&rets, &rets),
            (0.5, 0.0),
        )
        .unwrap();
        opt.step(&loss.backward().unwrap()).unwrap();
    }
    let after = p3(&vars);
    println!("p(action 3): {before} -> {after}");
    assert!(after > before + 0.05, "p(action 3) {before} -> {after}");
}

/// The shield's mask enters the loss's distribution: with every action but the taken one masked,
/// `log pi(a) = 0` and the entropy is 0, so the policy and entropy terms vanish; unmasked they do not.
#[test]
fn a2c_loss_uses_the_masked_distribution() {
    use sang_tools::train::policy::{a2c_loss, vars_of, MASKED_LOGIT};
    let arch = PolicyArch::tiny(4);
    let dev = Device::Cpu;
    let vars = vars_of(&arch, &init_weights(&arch, 6), &dev).unwrap();
    let w: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
    let (steps, n) = (5usize, 2usize);
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let obs: Vec<f32> = (0..steps * n * OBS_LEN).map(|_| rng.random::<f32>()).collect();
    let obs = Tensor::from_slice(&obs, (steps * n, OBS_LEN), &dev).unwrap();
    let acts = Tensor::from_slice(&vec![5u32; steps * n], steps * n, &dev).unwrap();
    let ones = Tensor::ones(steps * n, candle_core::DType::F32, &dev).unwrap();
    let zeros = Tensor::zeros((n, LSTM_HIDDEN), candle_core::DType::F32, &dev).unwrap();
    let masks = Tensor::ones((steps, n), candle_core::DType::F32, &dev).unwrap();
    let bias: Vec<f32> =
        (0..steps * n * N_ACTIONS).map(|k| if k % N_ACTIONS == 5 { 0.0 } else { MASKED_LOGIT }).collect();
    let bias = Tensor::from_slice(&bias, (steps * n, N_ACTIONS), &dev).unwrap();
    // Value coefficient 0: only the policy and entropy terms.
    let loss = |b: Option<&Tensor>| -> f32 {
        a2c_loss(&w, &arch, 1.0, &obs, steps, (&zeros, &zeros), &masks, &acts, b, (&ones, &ones), (0.0, 0.01))
            .unwrap()
            .to_scalar::<f32>()
            .unwrap()
    };
    let (masked, plain) = (loss(Some(&bias)), loss(None));
    println!("loss masked {masked}, unmasked {plain}");
    assert!(masked.is_finite() && masked.abs() < 1e-5, "masked loss {masked}");
    assert!(plain > 1.0, "unmasked loss {plain} (-log(1/14) is about 2.6)");
}
