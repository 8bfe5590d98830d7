//! The watchdog over arbitrary input sequences: never panics, allocates nothing, and once tripped
//! commands a stop every cycle until a reset is requested.

use proptest::prelude::*;
use sang_runtime::alloc_counter::{count_allocations, CountingAllocator};
use sang_runtime::message::{status, Header, Stamped, WatchdogStatus, MAX_STAGES};
use sang_runtime::stage::{Cycle, Stage};
use sang_runtime::watchdog::{StageHealth, TripCause, Watchdog, WatchdogConfig, WatchdogInput};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

fn input_strategy() -> impl Strategy<Value = (u8, u8, u8, bool, bool, bool, u32)> {
    // (sensor lag, people lag, stage lag, overran, heartbeat lost, fault, flags)
    (
        0u8..5,
        0u8..5,
        0u8..5,
        any::<bool>(),
        prop::bool::weighted(0.05),
        prop::bool::weighted(0.05),
        any::<u32>(),
    )
}

proptest! {
    #[test]
    fn once_tripped_it_stops_until_reset(steps in prop::collection::vec(input_strategy(), 1..200)) {
        let mut w = Watchdog::new(WatchdogConfig::default());
        let mut out = Stamped::<WatchdogStatus>::default();
        let mut tripped_before = false;
        for (k, (sl, pl, stl, overran, hb, fault, flags)) in steps.into_iter().enumerate() {
            let k = k as u64 + 5;
            let mut input = WatchdogInput {
                sensor: Header::valid(k - u64::from(sl), 0),
                people: Header::valid(k - u64::from(pl), 0),
                stage_count: 3,
                drive_heartbeat_lost: hb,
                drive_fault: fault,
                ..WatchdogInput::default()
            };
            if flags.is_multiple_of(7) {
                input.people.flags = flags & status::ALL;
            }
            for s in &mut input.stages[..3] {
                *s = StageHealth { last_cycle: Some(k - u64::from(stl)), overran, errored: false };
            }
            let cycle = Cycle { k, t_ns: k * 100_000_000 };
            let r = w.process(cycle, &input, &mut out);
            prop_assert!(r.is_ok());
            let stop = out.payload.tripped != 0;
            if tripped_before {
                prop_assert!(stop, "a latched stop never clears without a reset (cycle {k})");
            }
            if stop {
                prop_assert!(TripCause::from_code(out.payload.cause).is_some());
            }
            tripped_before = stop;
        }
    }
}

#[test]
fn a_cycle_allocates_nothing() {
    let mut w = Watchdog::new(WatchdogConfig::default());
    let mut out = Stamped::<WatchdogStatus>::default();
    let mut input = WatchdogInput { stage_count: MAX_STAGES, ..WatchdogInput::default() };
    let (trips, allocs) = count_allocations(|| {
        for k in 0..10_000u64 {
            input.sensor = Header::valid(k - k % 5, 0);
            input.people = Header::valid(k, 0);
            for (i, s) in input.stages.iter_mut().enumerate() {
                *s = StageHealth {
                    last_cycle: Some(k),
                    overran: (k + i as u64).is_multiple_of(4),
                    errored: false,
                };
            }
            if k.is_multiple_of(100) {
                w.request_reset();
            }
            let _ = w.process(Cycle { k, t_ns: 0 }, &input, &mut out);
        }
        w.trips()
    });
    assert_eq!(allocs, 0);
    assert!(trips > 10, "the sensor lags 4 cycles every 5, so it trips after every reset: {trips}");
}
