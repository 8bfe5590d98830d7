//! Replay: a recording's inputs (scan and depth image, or scan and ground-truth people) as a source
//! stage, and a sink that checks every message the stack publishes against the recording, bit for
//! bit.

use std::path::Path;

use anyhow::{bail, Context};
use sang_drivers::stage::SimOutput;
use sang_runtime::clock::MonotonicClock;
use sang_runtime::executor::LockstepExecutor;
use sang_runtime::executor::{Digest, MessageSink, SinkError};
use sang_runtime::message::{DepthImage, EpisodeStatus, LidarScan, People, Stamped};
use sang_runtime::record::{self, Replayer};
use sang_runtime::stage::{Cycle, Lifecycle, Stage, StageError};
use sang_runtime::topics::{self, idx, TopicInfo};

use crate::graph::PeopleSource;
use crate::report::LatencyReport;
use crate::robot::{load_policy, LoadedPolicy};
use crate::run_info::{RunInfo, RUN_METADATA};
use crate::stack::{executor_config, Stack};

const N_TOPICS: usize = topics::ALL.len();

/// One recorded cycle: the raw bytes per topic index.
#[derive(Debug, Clone, Default)]
pub struct RecordedCycle {
    /// Message bytes per topic of [`topics::ALL`].
    pub msgs: [Option<Vec<u8>>; N_TOPICS],
}

/// A recording read into memory.
#[derive(Debug)]
pub struct RecordedRun {
    /// The run's configuration.
    pub info: RunInfo,
    /// Complete cycles, from cycle 0.
    pub cycles: Vec<RecordedCycle>,
    /// Digest of the raw messages of the complete cycles, in file (= publish) order.
    pub digest: Digest,
    /// Why reading stopped early at a file that ends early (no summary: a crash or a cut), if it
    /// did: the reader's error.
    pub truncated: Option<String>,
    /// Why reading stopped at a chunk whose bytes fail their CRC (corruption), if it did: which
    /// chunk and which topics it holds.
    pub corrupt: Option<String>,
    /// Messages of an incomplete last cycle that were left out.
    pub partial_messages: usize,
}

fn cycle_of(bytes: &[u8]) -> Option<u64> {
    Some(u64::from_le_bytes(bytes.get(..8)?.try_into().ok()?))
}

/// Reads `path`: run metadata and every raw message, grouped by cycle.
pub fn load(path: &Path) -> anyhow::Result<RecordedRun> {
    let buf = record::read_file(path).with_context(|| format!("reading {}", path.display()))?;
    let meta =
        record::read_metadata(&buf).with_context(|| format!("{} is not an MCAP file", path.display()))?;
    let (_, m) = meta.iter().find(|(name, _)| name == RUN_METADATA).with_context(|| {
        format!("{} has no `{RUN_METADATA}` metadata: not a `sang run` recording", path.display())
    })?;
    let info = RunInfo::from_metadata(m)?;
    let mut cycles: Vec<RecordedCycle> = Vec::new();
    let mut order: Vec<(usize, u64, Vec<u8>)> = Vec::new();
    // The reader checks a chunk's CRC after yielding its messages: read only the intact chunks.
    let corrupt_chunk = record::find_corrupt_chunk(&buf);
    let trusted = corrupt_chunk.as_ref().map_or(usize::MAX, |c| c.messages_before);
    let mut rp = Replayer::new(&buf).with_context(|| format!("{} is not an MCAP file", path.display()))?;
    for msg in rp.by_ref().take(trusted).filter(|m| m.is_raw()) {
        let t = topics::ALL
            .iter()
            .position(|t| t.name == msg.topic())
            .with_context(|| format!("recorded topic {} is not one of the stack's", msg.topic()))?;
        if msg.schema() != topics::ALL[t].schema || msg.data.len() != topics::ALL[t].size {
            bail!(
                "topic {}: schema {} / {} bytes do not match this build's layout",
                msg.topic(),
                msg.schema(),
                msg.data.len()
            );
        }
        let k = cycle_of(&msg.data).context("message shorter than its header")?;
        if k as usize > cycles.len() {
            bail!("topic {} jumps to cycle {k} after cycle {}", msg.topic(), cycles.len().saturating_sub(1));
        }
        if k as usize == cycles.len() {
            cycles.push(RecordedCycle::default());
        }
        let slot = &mut cycles[k as usize].msgs[t];
        if slot.is_some() {
            bail!("topic {} recorded twice in cycle {k}", msg.topic());
        }
        *slot = Some(msg.data.to_vec());
        order.push((t, k, msg.data.to_vec()));
    }
    let (truncated, corrupt) = match (&corrupt_chunk, rp.error()) {
        (Some(c), _) => (None, Some(c.to_string())),
        // A CRC failure the scan did not place (it cannot happen with this writer's chunks).
        (None, Some(e)) if rp.corruption() => (None, Some(e.to_string())),
        (None, Some(e)) => (Some(e.to_string()), None),
        (None, None) => (None, None),
    };
    let published = info.people.publish_order();
    let complete = cycles.iter().take_while(|c| published.iter().all(|&t| c.msgs[t].is_some())).count();
    cycles.truncate(complete);
    let mut digest = Digest::default();
    let mut partial_messages = 0;
    for (t, k, bytes) in &order {
        if (*k as usize) < complete {
            digest.add(*t as u16, bytes);
        } else {
            partial_messages += 1;
        }
    }
    Ok(RecordedRun { info, cycles, digest, truncated, corrupt, partial_messages })
}

/// A recording's inputs as the source stage (decoded up front: a cycle only copies): scan and
/// episode status, and the depth image (camera people) or the people (ground truth).
#[derive(Debug)]
pub struct ReplaySource {
    inputs: Vec<(Stamped<LidarScan>, Stamped<People>, Stamped<EpisodeStatus>)>,
    depth: Vec<Box<Stamped<DepthImage>>>,
    next: usize,
}

impl ReplaySource {
    /// The inputs of `run`'s complete cycles.
    pub fn new(run: &RecordedRun) -> anyhow::Result<Self> {
        let mut inputs = Vec::with_capacity(run.cycles.len());
        let mut depth = Vec::new();
        for (k, c) in run.cycles.iter().enumerate() {
            let get = |t: usize| {
                c.msgs[t].as_deref().with_context(|| format!("cycle {k} lacks {}", topics::ALL[t].name))
            };
            let scan = Stamped::<LidarScan>::from_bytes(get(idx::SCAN)?)?;
            let episode = Stamped::<EpisodeStatus>::from_bytes(get(idx::EPISODE)?)?;
            let people = match run.info.people {
                PeopleSource::GroundTruth => Stamped::<People>::from_bytes(get(idx::PEOPLE)?)?,
                PeopleSource::Camera => {
                    let mut d: Box<Stamped<DepthImage>> = bytemuck::zeroed_box();
                    d.copy_from_bytes(get(idx::DEPTH)?)?;
                    depth.push(d);
                    Stamped::default()
                }
            };
            inputs.push((scan, people, episode));
        }
        Ok(Self { inputs, depth, next: 0 })
    }
    /// Cycles available.
    pub fn len(&self) -> usize {
        self.inputs.len()
    }
    /// No cycles at all.
    pub fn is_empty(&self) -> bool {
        self.inputs.is_empty()
    }
    /// The depth image of the last cycle replayed (recordings with camera people).
    pub fn depth(&self) -> Option<&Stamped<DepthImage>> {
        self.depth.get(self.next.checked_sub(1)?).map(|d| &**d)
    }
}

impl Lifecycle for ReplaySource {
    /// Nothing: the recording goes on from where it is.
    fn reset(&mut self) {}
}

impl Stage for ReplaySource {
    type Input = ();
    type Output = SimOutput;

    fn name(&self) -> &'static str {
        "replay"
    }

    fn process(&mut self, cycle: Cycle, _: &(), out: &mut SimOutput) -> Result<(), StageError> {
        let Some((scan, people, episode)) = self.inputs.get(self.next) else {
            return Err(StageError::Unavailable("end of the recording"));
        };
        self.next += 1;
        let people_ok = match self.depth.get(self.next - 1) {
            Some(d) => d.header.cycle == cycle.k,
            None => people.header.cycle == cycle.k,
        };
        if scan.header.cycle != cycle.k || !people_ok {
            return Err(StageError::BadInput("recording out of step with the executor"));
        }
        out.scan = *scan;
        out.people = *people;
        out.episode = *episode;
        Ok(())
    }
}

/// The first difference between a replay and its recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mismatch {
    /// Topic name.
    pub topic: &'static str,
    /// Cycle.
    pub cycle: u64,
    /// First differing byte offset (`None`: the recording has no such message).
    pub byte: Option<usize>,
}

impl std::fmt::Display for Mismatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.byte {
            Some(b) => {
                write!(f, "topic {} cycle {}: differs from the recording at byte {b}", self.topic, self.cycle)
            }
            None => write!(f, "topic {} cycle {}: not in the recording", self.topic, self.cycle),
        }
    }
}

/// Compares every published message with the recording.
#[derive(Debug)]
pub struct VerifySink<'a> {
    cycles: &'a [RecordedCycle],
    /// The first mismatch, if any.
    pub first: Option<Mismatch>,
    /// Messages compared equal.
    pub equal: u64,
}

impl<'a> VerifySink<'a> {
    /// A sink checking against `run`.
    pub fn new(run: &'a RecordedRun) -> Self {
        Self { cycles: &run.cycles, first: None, equal: 0 }
    }
}

impl MessageSink for VerifySink<'_> {
    fn on_message(&mut self, topic: &TopicInfo, cycle: Cycle, bytes: &[u8]) -> Result<(), SinkError> {
        let t = topics::ALL.iter().position(|x| x.name == topic.name);
        let rec = t.and_then(|t| self.cycles.get(cycle.k as usize)?.msgs[t].as_deref());
        let byte = match rec {
            Some(r) if r == bytes => {
                self.equal += 1;
                return Ok(());
            }
            Some(r) => {
                Some(r.iter().zip(bytes).position(|(a, b)| a != b).unwrap_or(r.len().min(bytes.len())))
            }
            None => None,
        };
        if self.first.is_none() {
            self.first = Some(Mismatch { topic: topic.name, cycle: cycle.k, byte });
        }
        Ok(())
    }
}

/// What a replay did.
#[derive(Debug, Clone)]
pub struct ReplayReport {
    /// Cycles replayed.
    pub cycles: u64,
    /// Digest of everything the replay published.
    pub digest: u64,
    /// Digest of the recording's complete cycles.
    pub recorded_digest: u64,
    /// Messages compared equal (with `verify`).
    pub equal: u64,
    /// The first difference (with `verify`).
    pub mismatch: Option<Mismatch>,
    /// Why the recording ended early, if it did.
    pub truncated: Option<String>,
    /// Which chunk of the recording is corrupt (fails its CRC), if one is.
    pub corrupt: Option<String>,
    /// Complete cycles the recording holds.
    pub recorded_cycles: u64,
    /// Latency figures of the replay.
    pub latency: LatencyReport,
}

/// Reads the recording `file` (at least one complete cycle) and its policy: the recorded path, or
/// `policy` instead, which must hold the same bytes.
pub fn load_with_policy(file: &Path, policy: Option<&Path>) -> anyhow::Result<(RecordedRun, LoadedPolicy)> {
    let run = load(file)?;
    if run.cycles.is_empty() {
        match &run.corrupt {
            Some(c) => bail!("{} is corrupt: {c}; no complete cycle comes before it", file.display()),
            None => bail!("{} holds no complete cycle", file.display()),
        }
    }
    let path = policy.map(Path::to_path_buf).unwrap_or_else(|| run.info.policy_path.clone());
    let loaded = load_policy(&path)?;
    if loaded.fnv != run.info.policy_fnv {
        bail!(
            "policy {} (fnv {:016x}) is not the one recorded (fnv {:016x}); pass the recorded file with --policy",
            path.display(),
            loaded.fnv,
            run.info.policy_fnv
        );
    }
    Ok((run, loaded))
}

/// Replays `file` in-process, lockstep (`sang replay F.mcap [--verify]`); `policy` overrides the
/// recorded policy path.
pub fn execute(file: &Path, verify: bool, policy: Option<&Path>) -> anyhow::Result<ReplayReport> {
    let (run, loaded) = load_with_policy(file, policy)?;
    let source = ReplaySource::new(&run)?;
    let n = source.len() as u64;
    let mut stack = Stack::replayed(source, &run.info, loaded.net)?;
    let specs = stack.stage_specs();
    let mut exec = LockstepExecutor::new(executor_config(&specs), MonotonicClock::default())
        .context("building the executor")?;
    let mut sink = VerifySink::new(&run);
    for _ in 0..n {
        if verify {
            exec.step(&mut *stack, Some(&mut sink));
            if sink.first.is_some() {
                break;
            }
        } else {
            exec.step(&mut *stack, None);
        }
    }
    Ok(ReplayReport {
        cycles: exec.counters().cycles,
        digest: exec.digest().value(),
        recorded_digest: run.digest.value(),
        equal: sink.equal,
        mismatch: sink.first.clone(),
        truncated: run.truncated.clone(),
        corrupt: run.corrupt.clone(),
        recorded_cycles: n,
        latency: LatencyReport::of(&exec),
    })
}

impl ReplayReport {
    /// What `--verify` concludes: `Ok` with the line to print, or why it fails. A corrupt
    /// recording fails; a truncated one fails unless `allow_truncated`.
    pub fn verdict(&self, allow_truncated: bool) -> Result<&'static str, String> {
        if let Some(m) = &self.mismatch {
            return Err(format!("replay differs from the recording: {m}"));
        }
        if self.digest != self.recorded_digest {
            return Err(format!(
                "replay digest {:016x} differs from the recording's {:016x}",
                self.digest, self.recorded_digest
            ));
        }
        if let Some(c) = &self.corrupt {
            return Err(format!(
                "the recording is corrupt ({c}): only the {} cycles before it verified",
                self.cycles
            ));
        }
        match &self.truncated {
            Some(_) if !allow_truncated => Err(format!(
                "the recording is truncated at cycle {}: its {} complete cycles verified; \
                 --allow-truncated accepts that",
                self.recorded_cycles, self.cycles
            )),
            Some(_) => {
                Ok("verified: every output message of the complete cycles equals the recording bit for bit")
            }
            None => Ok("verified: every output message equals the recording bit for bit"),
        }
    }
}
