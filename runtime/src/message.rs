//! Inter-stage messages: a fixed [`Header`] (cycle, time of validity, source timestamp, status flags)
//! in front of a fixed-size payload, all `#[repr(C)]`, `Copy`, without padding and without pointers.
//!
//! Every payload implements [`Payload`]: [`bytemuck::Pod`] (so its bytes can be hashed, recorded and
//! read back without `unsafe` at the call site; the derive proves at compile time that there is no
//! padding) and iceoryx2's [`ZeroCopySend`] (so it can travel over shared memory unchanged). A message
//! on a topic is a [`Stamped<T>`]. Payload sizes are multiples of 8 so that `Stamped<T>` has no
//! padding either; [`Stamped::as_bytes`] checks that at compile time.
//!
//! Capacities are constants ([`MAX_BEAMS`], [`MAX_PEOPLE`], ...). Exceeding one is reported, never a
//! panic and never silent: the producer sets [`status::OVERFLOW`] and counts what it dropped in
//! [`Header::dropped`].

use bytemuck::{Pod, Zeroable};
use core::fmt::Debug;
use core::mem::{align_of, size_of};
use iceoryx2::prelude::ZeroCopySend;

/// Nanoseconds per cycle at the nominal 10 Hz.
pub const CYCLE_NS: u64 = 100_000_000;
/// Most LiDAR beams in one scan (270 degrees at 0.25 degrees, plus one).
pub const MAX_BEAMS: usize = 1081;
/// Most people in one [`People`] message (and labels in one [`Groups`] message).
pub const MAX_PEOPLE: usize = 64;
/// Most columns of a [`DepthImage`] (the simulated head camera's 640x480; DESIGN.md's sensor).
pub const DEPTH_WIDTH: usize = 640;
/// Most rows of a [`DepthImage`].
pub const DEPTH_HEIGHT: usize = 480;
/// Most stages the watchdog reports on.
pub const MAX_STAGES: usize = 16;
/// Floats an [`Observation`] holds: the policy's 965-float observation plus one spare, so that the
/// payload size is a multiple of 8.
pub const MAX_OBSERVATION: usize = 966;

/// Status flags of a [`Header`].
pub mod status {
    /// The payload holds data for this cycle.
    pub const VALID: u32 = 1 << 0;
    /// The payload is older than its consumer accepts (carried over from an earlier cycle).
    pub const STALE: u32 = 1 << 1;
    /// A capacity was exceeded; [`super::Header::dropped`] says how many items did not fit.
    pub const OVERFLOW: u32 = 1 << 2;
    /// The producer failed this cycle; the payload must not be used.
    pub const FAULT: u32 = 1 << 3;
    /// The producer produced nothing this cycle (e.g. no new sensor frame).
    pub const NO_DATA: u32 = 1 << 4;
    /// The data comes from a recording.
    pub const REPLAYED: u32 = 1 << 5;
    /// The data is simulator ground truth, not a measurement (e.g. people before perception lands).
    pub const GROUND_TRUTH: u32 = 1 << 6;
    /// Every flag defined so far.
    pub const ALL: u32 = VALID | STALE | OVERFLOW | FAULT | NO_DATA | REPLAYED | GROUND_TRUTH;
}

/// The envelope of every message. 32 bytes, no padding.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Pod, Zeroable, ZeroCopySend)]
pub struct Header {
    /// Cycle number k of the producing cycle.
    pub cycle: u64,
    /// Time of validity: the (executor) time the content describes, ns since the run started.
    pub t_valid_ns: u64,
    /// Timestamp of the source measurement this message derives from, ns (for end-to-end latency).
    pub t_source_ns: u64,
    /// [`status`] flags.
    pub flags: u32,
    /// Items dropped for capacity this cycle (non-zero exactly when [`status::OVERFLOW`] is set).
    pub dropped: u32,
}

impl Header {
    /// A valid header for `cycle` at `t_ns`, with the source timestamp equal to the time of validity.
    pub const fn valid(cycle: u64, t_ns: u64) -> Self {
        Self { cycle, t_valid_ns: t_ns, t_source_ns: t_ns, flags: status::VALID, dropped: 0 }
    }
    /// Is every flag of `mask` set?
    pub const fn has(&self, mask: u32) -> bool {
        self.flags & mask == mask
    }
    /// Valid and neither faulted nor stale.
    pub const fn usable(&self) -> bool {
        self.has(status::VALID) && self.flags & (status::FAULT | status::STALE) == 0
    }
    /// Usable and produced in cycle `k`: what a stage may act on this cycle (an older message
    /// is a lapse, whatever it holds).
    pub const fn current(&self, k: u64) -> bool {
        self.usable() && self.cycle == k
    }
    /// Records `n` more items dropped for capacity and sets [`status::OVERFLOW`].
    pub fn add_dropped(&mut self, n: u32) {
        if n > 0 {
            self.flags |= status::OVERFLOW;
            self.dropped = self.dropped.saturating_add(n);
        }
    }
}

/// A fixed-size payload of a topic.
pub trait Payload: Pod + ZeroCopySend + Debug + Send + 'static {
    /// Schema name written into recordings (raw little-endian bytes of this `#[repr(C)]` layout).
    /// Bump the version suffix whenever the layout changes.
    const SCHEMA: &'static str;
}

/// A payload with its [`Header`]: what one topic carries in one cycle.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
pub struct Stamped<T: Payload> {
    /// Envelope.
    pub header: Header,
    /// Content.
    pub payload: T,
}

// SAFETY: `Header` and `T` are `Zeroable`, so the all-zero pattern is valid for both fields.
unsafe impl<T: Payload> Zeroable for Stamped<T> {}

impl<T: Payload> Default for Stamped<T> {
    fn default() -> Self {
        Self::zeroed()
    }
}

impl<T: Payload> Stamped<T> {
    /// Compile-time proof (evaluated per `T` where used) that `Stamped<T>` has no padding.
    const NO_PADDING: () = assert!(
        size_of::<Self>() == size_of::<Header>() + size_of::<T>() && align_of::<T>() <= 8,
        "payload size must be a multiple of 8 so that Stamped<T> has no padding"
    );

    /// Size in bytes of one message on the wire / in a recording.
    pub const SIZE: usize = size_of::<Self>();

    /// A message with `header` and `payload`.
    pub const fn new(header: Header, payload: T) -> Self {
        let () = Self::NO_PADDING;
        Self { header, payload }
    }

    /// The message's bytes exactly as in memory (little-endian on every supported target).
    pub fn as_bytes(&self) -> &[u8] {
        let () = Self::NO_PADDING;
        // SAFETY: `Stamped<T>` is `repr(C)` of two `Pod` fields with no padding between or after them
        // (asserted above), so all `size_of::<Self>()` bytes are initialised.
        unsafe { core::slice::from_raw_parts((self as *const Self).cast::<u8>(), size_of::<Self>()) }
    }

    /// Overwrites this message with `bytes`, which must be exactly [`Self::SIZE`] long.
    pub fn copy_from_bytes(&mut self, bytes: &[u8]) -> Result<(), SizeMismatch> {
        let () = Self::NO_PADDING;
        if bytes.len() != size_of::<Self>() {
            return Err(SizeMismatch { expected: size_of::<Self>(), got: bytes.len() });
        }
        let (h, p) = bytes.split_at(size_of::<Header>());
        bytemuck::bytes_of_mut(&mut self.header).copy_from_slice(h);
        bytemuck::bytes_of_mut(&mut self.payload).copy_from_slice(p);
        Ok(())
    }

    /// Reads a message from `bytes` (exactly [`Self::SIZE`] long, any alignment).
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, SizeMismatch> {
        let mut m = Self::zeroed();
        m.copy_from_bytes(bytes)?;
        Ok(m)
    }
}

/// A byte buffer had the wrong length for the message type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("message of {got} bytes where {expected} were expected")]
pub struct SizeMismatch {
    /// Size of the message type.
    pub expected: usize,
    /// Length of the buffer.
    pub got: usize,
}

macro_rules! zeroed_default {
    ($($t:ty),*) => {$(
        impl Default for $t {
            fn default() -> Self {
                <$t as Zeroable>::zeroed()
            }
        }
    )*};
}

/// One planar LiDAR scan, counter-clockwise from `angle_min`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
pub struct LidarScan {
    /// Ranges in m; entries at and after `count` are zero. Non-finite or out-of-range beams are kept
    /// as measured (consumers validate).
    pub ranges: [f32; MAX_BEAMS],
    /// Beams used.
    pub count: u32,
    /// Angle of beam 0, rad, counter-clockwise from the sensor's +x.
    pub angle_min: f32,
    /// Angle between beams, rad.
    pub angle_increment: f32,
    /// Closest valid range, m.
    pub range_min: f32,
    /// Farthest valid range, m.
    pub range_max: f32,
}

impl LidarScan {
    /// The used beams.
    pub fn ranges(&self) -> &[f32] {
        &self.ranges[..(self.count as usize).min(MAX_BEAMS)]
    }
    /// Copies `ranges` in; returns how many beams did not fit (to go into [`Header::add_dropped`]).
    pub fn set_ranges(&mut self, ranges: &[f32]) -> u32 {
        let n = ranges.len().min(MAX_BEAMS);
        self.ranges[..n].copy_from_slice(&ranges[..n]);
        self.ranges[n..].fill(0.0);
        self.count = n as u32;
        (ranges.len() - n) as u32
    }
}

/// A depth image, row-major, millimetres (0 = no return). Over half a megabyte: allocate it on the
/// heap (`bytemuck::zeroed_box`), not on the stack.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
pub struct DepthImage {
    /// Depth per pixel in mm: the first `width * height` entries, row-major (row stride `width`);
    /// the rest are zero.
    pub depth_mm: [u16; DEPTH_WIDTH * DEPTH_HEIGHT],
    /// Used width, at most [`DEPTH_WIDTH`].
    pub width: u32,
    /// Used height, at most [`DEPTH_HEIGHT`].
    pub height: u32,
    /// Focal length x, pixels.
    pub fx: f32,
    /// Focal length y, pixels.
    pub fy: f32,
    /// Principal point x, pixels.
    pub cx: f32,
    /// Principal point y, pixels.
    pub cy: f32,
}

/// One person seen from above, in the robot's frame (metres, radians counter-clockwise from +x).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable, ZeroCopySend)]
pub struct PersonMsg {
    /// Track id.
    pub id: u32,
    /// [`PersonMsg::HAS_HEAD`] and future per-person flags.
    pub flags: u32,
    /// Position x, m.
    pub x: f32,
    /// Position y, m.
    pub y: f32,
    /// Body orientation, rad.
    pub theta: f32,
    /// Head orientation, rad (meaningful when [`PersonMsg::HAS_HEAD`] is set).
    pub theta_head: f32,
}

impl PersonMsg {
    /// `theta_head` is known.
    pub const HAS_HEAD: u32 = 1;
    /// `theta` was not measured (a person found by the LiDAR alone): it is a placeholder.
    pub const ORIENTATION_GUESSED: u32 = 2;
}

/// The people of one cycle.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
pub struct People {
    /// People used.
    pub count: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// The people; entries at and after `count` are zero.
    pub people: [PersonMsg; MAX_PEOPLE],
}

impl People {
    /// The used entries.
    pub fn as_slice(&self) -> &[PersonMsg] {
        &self.people[..(self.count as usize).min(MAX_PEOPLE)]
    }
    /// Empties the list (and zeroes the unused entries so bytes stay deterministic).
    pub fn clear(&mut self) {
        self.people = [PersonMsg::default(); MAX_PEOPLE];
        self.count = 0;
    }
    /// Appends `p`; `false` (and nothing stored) when full, for the caller to count as dropped.
    pub fn push(&mut self, p: PersonMsg) -> bool {
        let n = self.count as usize;
        if n >= MAX_PEOPLE {
            return false;
        }
        self.people[n] = p;
        self.count += 1;
        true
    }
}

/// Group labels of one cycle, parallel to the [`People`] of the same cycle: person `i` is in group
/// `labels[i]`, labels run `0..n_groups`, a person alone is a group of one.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
pub struct Groups {
    /// Labels used (equals the people count of the matching [`People`]).
    pub count: u32,
    /// Number of groups.
    pub n_groups: u32,
    /// Group label per person; entries at and after `count` are zero.
    pub labels: [u32; MAX_PEOPLE],
}

impl Groups {
    /// The used labels.
    pub fn labels(&self) -> &[u32] {
        &self.labels[..(self.count as usize).min(MAX_PEOPLE)]
    }
}

/// The policy's input vector of one cycle (ray features, robot and goal scalars), as built by the
/// observation stage from people, groups and odometry.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
pub struct Observation {
    /// Values; entries at and after `count` are zero.
    pub values: [f32; MAX_OBSERVATION],
    /// Values used.
    pub count: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

impl Observation {
    /// The used values.
    pub fn as_slice(&self) -> &[f32] {
        &self.values[..(self.count as usize).min(MAX_OBSERVATION)]
    }
}

/// The policy's command.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable, ZeroCopySend)]
pub struct VelocityCommand {
    /// Forward velocity, m/s.
    pub v: f32,
    /// Yaw rate, rad/s, counter-clockwise positive.
    pub w: f32,
    /// Producer-specific flags.
    pub flags: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

/// The safety governor's output, what the base is allowed to do.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable, ZeroCopySend)]
pub struct SafeCommand {
    /// Forward velocity, m/s.
    pub v: f32,
    /// Yaw rate, rad/s.
    pub w: f32,
    /// The governor's `FLAG_*` bits (why the command was changed).
    pub flags: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

/// Odometry and stop state reported by the base driver.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable, ZeroCopySend)]
pub struct BaseState {
    /// x in the odometry frame, m.
    pub x: f32,
    /// y in the odometry frame, m.
    pub y: f32,
    /// Heading, rad in (-pi, pi].
    pub heading: f32,
    /// Measured forward velocity, m/s.
    pub v: f32,
    /// Measured yaw rate, rad/s.
    pub w: f32,
    /// Left wheel velocity, rad/s.
    pub wheel_left: f32,
    /// Right wheel velocity, rad/s.
    pub wheel_right: f32,
    /// The driver's `STOP_*` flags in force (0 = following the command).
    pub stop_flags: u32,
    /// The driver's `INFO_*` flags.
    pub info_flags: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

/// What the watchdog sees: the last cycle each stage completed and its misses.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
pub struct WatchdogStatus {
    /// Stages reported.
    pub stage_count: u32,
    /// Non-zero when the watchdog has commanded a stop.
    pub tripped: u32,
    /// Index of the stage that caused the trip (`u32::MAX` when none or not stage-specific).
    pub trip_stage: u32,
    /// Why it tripped: a [`crate::watchdog::TripCause`] code (0 = none).
    pub cause: u32,
    /// Last cycle each stage completed.
    pub last_cycle: [u64; MAX_STAGES],
    /// Deadline overruns per stage since start.
    pub overruns: [u32; MAX_STAGES],
    /// Errors per stage since start.
    pub errors: [u32; MAX_STAGES],
}

/// What the simulated base's drives did over the period after a cycle (the plant's truth, for the
/// simulator to move the robot by; not a measurement a real robot has).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable, ZeroCopySend)]
pub struct PlantMotion {
    /// Mean forward velocity over the period, m/s.
    pub v: f32,
    /// Mean yaw rate over the period, rad/s.
    pub w: f32,
}

/// The simulator's view of its episode (ground truth, for runners and analysis).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable, ZeroCopySend)]
pub struct EpisodeStatus {
    /// Steps taken this episode.
    pub step: u32,
    /// How it ended: one of the `EPISODE_*` constants ([`EpisodeStatus::RUNNING`] while it runs).
    pub done: u32,
    /// Robot to goal, m.
    pub goal_distance: f32,
    /// Robot centre to the closest human centre, m (infinite with nobody around).
    pub min_human_distance: f32,
}

impl EpisodeStatus {
    /// The episode runs.
    pub const RUNNING: u32 = 0;
    /// The robot reached the goal.
    pub const GOAL: u32 = 1;
    /// The robot hit a human.
    pub const HUMAN_COLLISION: u32 = 2;
    /// The robot hit a wall.
    pub const WALL_COLLISION: u32 = 3;
    /// The time limit passed.
    pub const TIMEOUT: u32 = 4;
}

/// The simulated clock of lockstep execution: one per cycle, drives the other stages. A tick with
/// `period_ns == 0` ends the run.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Pod, Zeroable, ZeroCopySend)]
pub struct ClockTick {
    /// Cycle period, ns.
    pub period_ns: u64,
}

zeroed_default!(LidarScan, DepthImage, People, Groups, Observation, WatchdogStatus);

impl Payload for LidarScan {
    const SCHEMA: &'static str = "sang.LidarScan.v1";
}
impl Payload for DepthImage {
    const SCHEMA: &'static str = "sang.DepthImage.v2";
}
impl Payload for People {
    const SCHEMA: &'static str = "sang.People.v1";
}
impl Payload for Groups {
    const SCHEMA: &'static str = "sang.Groups.v1";
}
impl Payload for Observation {
    const SCHEMA: &'static str = "sang.Observation.v1";
}
impl Payload for VelocityCommand {
    const SCHEMA: &'static str = "sang.VelocityCommand.v1";
}
impl Payload for SafeCommand {
    const SCHEMA: &'static str = "sang.SafeCommand.v1";
}
impl Payload for BaseState {
    const SCHEMA: &'static str = "sang.BaseState.v1";
}
impl Payload for WatchdogStatus {
    const SCHEMA: &'static str = "sang.WatchdogStatus.v1";
}
impl Payload for PlantMotion {
    const SCHEMA: &'static str = "sang.PlantMotion.v1";
}
impl Payload for EpisodeStatus {
    const SCHEMA: &'static str = "sang.EpisodeStatus.v1";
}
impl Payload for ClockTick {
    const SCHEMA: &'static str = "sang.ClockTick.v1";
}

#[cfg(test)]
mod tests {
    use super::*;

    fn roundtrip<T: Payload + PartialEq>(p: T) {
        let m = Stamped::new(Header::valid(7, 700_000_000), p);
        let bytes = m.as_bytes();
        assert_eq!(bytes.len(), Stamped::<T>::SIZE);
        assert_eq!(Stamped::<T>::from_bytes(bytes), Ok(m));
        assert!(Stamped::<T>::from_bytes(&bytes[1..]).is_err());
    }

    #[test]
    fn every_payload_round_trips_through_bytes() {
        let mut scan = LidarScan::default();
        assert_eq!(scan.set_ranges(&[1.0, 2.0, 3.0]), 0);
        roundtrip(scan);
        // Boxed: the image is too large for a test thread's stack.
        let depth: Box<Stamped<DepthImage>> = bytemuck::zeroed_box();
        let bytes = depth.as_bytes();
        assert_eq!(bytes.len(), Stamped::<DepthImage>::SIZE);
        let mut back: Box<Stamped<DepthImage>> = bytemuck::zeroed_box();
        back.copy_from_bytes(bytes).unwrap();
        assert!(*back == *depth);
        let mut people = People::default();
        assert!(people.push(PersonMsg { id: 4, x: 1.2, y: 0.5, theta: 1.57, ..Default::default() }));
        roundtrip(people);
        roundtrip(Groups::default());
        roundtrip(Observation::default());
        roundtrip(VelocityCommand { v: 0.5, w: -0.1, ..Default::default() });
        roundtrip(SafeCommand::default());
        roundtrip(BaseState::default());
        roundtrip(WatchdogStatus::default());
        roundtrip(ClockTick { period_ns: CYCLE_NS });
        roundtrip(PlantMotion { v: 0.5, w: 0.1 });
        roundtrip(EpisodeStatus {
            step: 3,
            done: EpisodeStatus::GOAL,
            goal_distance: 0.2,
            min_human_distance: 1.0,
        });
    }

    #[test]
    fn capacities_are_reported_not_truncated_silently() {
        let mut scan = LidarScan::default();
        let beams = [1.0_f32; MAX_BEAMS + 5];
        let mut h = Header::valid(0, 0);
        h.add_dropped(scan.set_ranges(&beams));
        assert_eq!(scan.ranges().len(), MAX_BEAMS);
        assert!(h.has(status::OVERFLOW));
        assert_eq!(h.dropped, 5);
        assert!(h.usable());

        let mut people = People::default();
        for i in 0..MAX_PEOPLE {
            assert!(people.push(PersonMsg { id: i as u32, ..Default::default() }));
        }
        assert!(!people.push(PersonMsg::default()));
        assert_eq!(people.as_slice().len(), MAX_PEOPLE);
    }

    #[test]
    fn header_layout_is_fixed() {
        assert_eq!(size_of::<Header>(), 32);
        assert_eq!(Stamped::<VelocityCommand>::SIZE, 48);
        assert_eq!(Stamped::<LidarScan>::SIZE, 32 + 4 * MAX_BEAMS + 20);
        let mut h = Header::valid(1, 2);
        h.flags |= status::STALE;
        assert!(!h.usable());
    }

    #[test]
    fn a_header_is_current_only_when_usable_and_of_this_cycle() {
        let h = Header::valid(7, 700);
        assert!(h.current(7));
        assert!(!h.current(8) && !h.current(6), "another cycle's message is a lapse");
        for flag in [status::FAULT, status::STALE] {
            assert!(!Header { flags: h.flags | flag, ..h }.current(7), "{flag:#x}");
        }
        assert!(!Header { flags: 0, ..h }.current(7), "not valid");
    }
}
