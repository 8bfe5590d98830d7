//! No behaviour change: a recording made with `sang run --record` on main before the onboard stack
//! moved into this crate (and before its stages were renumbered in run order) replays through
//! today's stack bit for bit, with the digest main printed for it.

use std::path::Path;

use sang_stack::replay;

/// `sang run --people ground-truth --duration 2 --record FIXTURE` on main at b4b4dcd (release
/// build), with the shipped policy: 20 cycles, ground-truth people (a camera run records a 600 kB
/// depth image every cycle).
const FIXTURE: &str =
    concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/main-b4b4dcd-ground-truth-2s.mcap");
/// The digest main printed for that run.
const MAIN_DIGEST: u64 = 0x591c_4346_a404_36f5;
/// Messages of that run: 20 cycles of 10 topics.
const MAIN_MESSAGES: u64 = 200;

#[test]
fn a_recording_made_on_main_replays_bit_for_bit_with_mains_digest() {
    let policy = Path::new(sang_stack::DEFAULT_POLICY);
    let r = replay::execute(Path::new(FIXTURE), true, Some(policy)).unwrap();
    assert_eq!(r.verdict(false), Ok("verified: every output message equals the recording bit for bit"));
    assert_eq!(r.recorded_digest, MAIN_DIGEST, "the fixture is not main's recording");
    assert_eq!(r.digest, MAIN_DIGEST);
    assert_eq!((r.cycles, r.equal), (20, MAIN_MESSAGES));
}
