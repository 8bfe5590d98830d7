//! Seeded train/test splits of a dataset's frames, shared by AHC tuning, GROWL training and every
//! evaluation, so that "the test split" means the same frames everywhere.

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Which frames of a dataset an evaluation uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SplitPart {
    /// The seeded random `fraction` of frames used for tuning or training.
    Train,
    /// The frames left out of the training part.
    Test,
    /// Every annotated frame.
    All,
}

/// A random permutation of frame indices cut at `fraction`: (train, test), each in ascending order.
pub fn train_test(n: usize, fraction: f64, seed: u64) -> (Vec<usize>, Vec<usize>) {
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    let cut = ((n as f64) * fraction.clamp(0.0, 1.0)).round() as usize;
    let (mut train, mut test) = (order[..cut].to_vec(), order[cut..].to_vec());
    train.sort_unstable();
    test.sort_unstable();
    (train, test)
}

/// The indices of `part` among `n` frames.
pub fn select(n: usize, part: SplitPart, fraction: f64, seed: u64) -> Vec<usize> {
    match part {
        SplitPart::All => (0..n).collect(),
        SplitPart::Train => train_test(n, fraction, seed).0,
        SplitPart::Test => train_test(n, fraction, seed).1,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_is_a_seeded_partition() {
        let (a, b) = train_test(645, 0.6, 0);
        assert_eq!(a.len(), 387);
        assert_eq!(a.len() + b.len(), 645);
        assert!(a.iter().all(|i| !b.contains(i)));
        assert_eq!(train_test(645, 0.6, 0), (a.clone(), b));
        assert_ne!(train_test(645, 0.6, 1).0, a);
        assert_eq!(select(10, SplitPart::All, 0.6, 3), (0..10).collect::<Vec<_>>());
    }
}
