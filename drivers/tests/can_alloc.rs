//! Zero allocations per cycle: the base driver, two simulated drives, the in-memory bus and the
//! candump logger over thousands of cycles, including fault paths (corrupted, dropped and foreign
//! frames, a command timeout, over-current and fault reset, heartbeat loss, bus-off).

use std::time::Duration;

use sang_drivers::can::{
    BaseCommand, BaseConfig, BaseDriver, CanBus, CanFrame, CandumpWriter, MemBus, SimDrive, SimDriveConfig,
};
use sang_runtime::alloc_counter::{count_allocations, CountingAllocator};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

#[test]
fn master_and_simulated_drives_allocate_nothing_per_cycle() {
    let cfg = BaseConfig::default();
    let mut bus = MemBus::new(4, 64);
    let mut master = BaseDriver::new(cfg).unwrap();
    let mut drives = [SimDrive::new(SimDriveConfig::new(1)), SimDrive::new(SimDriveConfig::new(2))];
    let mut log = CandumpWriter::new(Vec::with_capacity(16 << 20), "can0");
    let foreign = CanFrame::new(0x123, &[1, 2, 3]).unwrap();
    let tick = Duration::from_millis(10);

    let step = |k: u64,
                bus: &mut MemBus,
                master: &mut BaseDriver,
                drives: &mut [SimDrive; 2],
                log: &mut CandumpWriter<Vec<u8>>| {
        let now = tick * (k * 10) as u32;
        match k % 1000 {
            100 => drives[0].set_corrupt_probability(0.1),
            200 => drives[0].set_corrupt_probability(0.0),
            300 => drives[1].inject_over_current(),
            400 => drives[1].set_heartbeat_loss(true),
            450 => drives[1].set_heartbeat_loss(false),
            500 => bus.set_bus_off(true),
            520 => bus.set_bus_off(false),
            600 => drives[0].set_drop_probability(0.1),
            700 => drives[0].set_drop_probability(0.0),
            _ => {}
        }
        if k % 1000 == 320 || k % 1000 == 470 || k % 1000 == 530 {
            master.request_reset();
        }
        let _ = bus.port(3).send(&foreign);
        let cmd = if k % 1000 >= 800 && k % 1000 < 810 {
            None
        } else {
            Some(BaseCommand { v: 0.5 * ((k as f32) * 0.01).sin(), w: 0.3 * ((k as f32) * 0.007).cos() })
        };
        log.set_time(now);
        let mut port = bus.port(0);
        let s = master.process(now, cmd, &mut log.wrap(&mut port));
        for t in 0..10 {
            for (i, d) in drives.iter_mut().enumerate() {
                d.process(now + tick * t, &mut bus.port(i + 1));
            }
        }
        s
    };

    // Warm-up (nothing here allocates either, but the assertion is about the steady state).
    for k in 0..10 {
        step(k, &mut bus, &mut master, &mut drives, &mut log);
    }
    let cycles = 5000;
    let (moved, allocs) = count_allocations(|| {
        let mut moved = 0u64;
        for k in 10..10 + cycles {
            let s = step(k, &mut bus, &mut master, &mut drives, &mut log);
            moved += u64::from(s.stop_flags == 0);
        }
        moved
    });
    assert_eq!(allocs, 0, "allocations over {cycles} cycles");
    let s = master.state();
    assert!(moved > cycles / 2, "the base drove most of the time: {moved}");
    assert!(s.counters.unknown_frames >= cycles - 200, "{:?}", s.counters);
    assert!(s.counters.emcy_frames > 0 && s.counters.bus_off_events > 0, "{:?}", s.counters);
    assert!(log.writer().len() < log.writer().capacity(), "log buffer never grew");
    assert_eq!(log.write_errors(), 0);
}
