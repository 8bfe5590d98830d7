//! `PolicyNet::act` allocates nothing per call, over many cycles with the LSTM state carried.

use std::collections::BTreeMap;

use sang_planner::observation::OBS_LEN;
use sang_planner::policy::{LstmState, PolicyArch, PolicyNet};
use sang_runtime::alloc_counter::{count_allocations, CountingAllocator};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

fn net(arch: PolicyArch) -> PolicyNet {
    let mut s = 7u32;
    let weights = arch
        .tensor_shapes()
        .iter()
        .map(|(_, sh)| {
            (0..sh.iter().product::<usize>())
                .map(|_| {
                    s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                    (s >> 8) as f32 / (1u32 << 24) as f32 * 0.1 - 0.05
                })
                .collect()
        })
        .collect();
    PolicyNet::new(arch, weights, BTreeMap::new()).unwrap()
}

#[test]
fn act_allocates_nothing() {
    for arch in [PolicyArch::small(4), PolicyArch::tiny(3)] {
        let mut n = net(arch);
        let mut state = LstmState::default();
        let mut obs = [0.0f32; OBS_LEN];
        let mut total = 0;
        for k in 0..2000usize {
            for (i, o) in obs.iter_mut().enumerate() {
                *o = ((i * 31 + k * 17) % 101) as f32 / 101.0;
            }
            if k % 500 == 0 {
                state.reset();
            }
            let (out, allocs) = count_allocations(|| n.act(&obs, &mut state));
            let out = out.unwrap();
            assert!(out.action < 14 && out.value.is_finite());
            total += allocs;
        }
        assert_eq!(total, 0, "{arch:?}: {total} allocations over 2000 calls");
    }
}
