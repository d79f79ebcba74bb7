//! The processes of a run across ranks, and the two collective operations it needs.
//!
//! [`Ranks`] is implemented by the `mpi` build of the command line (MPI ranks), by
//! [`OneRank`] (one process: the collectives are copies) and by [`ThreadRanks`]
//! (ranks as threads of one process, exchanging through shared memory): the
//! distributed loops are tested against the one-process run without MPI.

use crate::EngineError;
use std::sync::{Barrier, Mutex};

/// The ranks of a run and their collectives. Every rank calls each collective the
/// same number of times in the same order (as MPI requires), from one thread.
pub trait Ranks {
    /// This process's rank, `0 ≤ rank < size`.
    fn rank(&self) -> usize;
    /// How many ranks take part.
    fn size(&self) -> usize;
    /// Every rank's `local`, in rank order: each rank gives its own and gets all.
    fn all_gather(&self, local: &[f64]) -> Vec<Vec<f64>>;
    /// `send[r]` goes to rank `r` (`send.len() == size`); returns what every rank sent
    /// to this one, in rank order.
    fn all_to_all(&self, send: Vec<Vec<f64>>) -> Vec<Vec<f64>>;
}

/// One process.
#[derive(Debug, Clone, Copy, Default)]
pub struct OneRank;

impl Ranks for OneRank {
    fn rank(&self) -> usize {
        0
    }
    fn size(&self) -> usize {
        1
    }
    fn all_gather(&self, local: &[f64]) -> Vec<Vec<f64>> {
        vec![local.to_vec()]
    }
    fn all_to_all(&self, send: Vec<Vec<f64>>) -> Vec<Vec<f64>> {
        send
    }
}

/// `size` ranks as threads of this process ([`ThreadRanks::run`]): what the `mpi`
/// build does across processes, here through shared memory.
#[derive(Debug)]
pub struct ThreadRanks<'a> {
    rank: usize,
    shared: &'a Exchange,
}

#[derive(Debug)]
struct Exchange {
    size: usize,
    barrier: Barrier,
    /// `slots[from][to]`: what rank `from` gives rank `to` in the current collective.
    slots: Mutex<Vec<Vec<Vec<f64>>>>,
}

impl ThreadRanks<'_> {
    /// Runs `f` on `size ≥ 1` ranks, one thread each, and returns their results in rank
    /// order.
    pub fn run<R: Send>(size: usize, f: impl Fn(&ThreadRanks<'_>) -> R + Sync) -> Vec<R> {
        assert!(size >= 1, "at least one rank");
        let shared = Exchange {
            size,
            barrier: Barrier::new(size),
            slots: Mutex::new(vec![vec![Vec::new(); size]; size]),
        };
        std::thread::scope(|scope| {
            let handles: Vec<_> = (0..size)
                .map(|rank| {
                    let (shared, f) = (&shared, &f);
                    scope.spawn(move || f(&ThreadRanks { rank, shared }))
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
                .collect()
        })
    }

    fn slots(&self) -> std::sync::MutexGuard<'_, Vec<Vec<Vec<f64>>>> {
        self.shared
            .slots
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// Gives `send[to]` to every rank `to`, then takes what every rank gave this one.
    fn exchange(&self, send: Vec<Vec<f64>>) -> Vec<Vec<f64>> {
        self.slots()[self.rank] = send;
        self.shared.barrier.wait();
        let got = {
            let mut slots = self.slots();
            (0..self.shared.size)
                .map(|from| std::mem::take(&mut slots[from][self.rank]))
                .collect()
        };
        // Nobody writes the next collective's slots before everyone has read these.
        self.shared.barrier.wait();
        got
    }
}

impl Ranks for ThreadRanks<'_> {
    fn rank(&self) -> usize {
        self.rank
    }
    fn size(&self) -> usize {
        self.shared.size
    }
    fn all_gather(&self, local: &[f64]) -> Vec<Vec<f64>> {
        self.exchange(vec![local.to_vec(); self.shared.size])
    }
    fn all_to_all(&self, send: Vec<Vec<f64>>) -> Vec<Vec<f64>> {
        assert_eq!(send.len(), self.shared.size, "one message per rank");
        self.exchange(send)
    }
}

/// One `all_gather` in which every rank also learns whether another failed: each rank
/// sends a status flag (0 ok, 1 failed) and, if ok, the record `encode` writes. After
/// the collective a failed rank returns its own error and every other rank
/// [`EngineError::Rank`] of the first failed rank, so all stop at the same
/// collective. Otherwise: this rank's value and every rank's record, flag first.
pub(crate) fn gather_or_stop<T, E: Into<EngineError>>(
    ranks: &dyn Ranks,
    local: Result<T, E>,
    encode: impl FnOnce(&T, &mut Vec<f64>),
) -> Result<(T, Vec<Vec<f64>>), EngineError> {
    let mut mine = Vec::new();
    match &local {
        Err(_) => mine.push(1.0),
        Ok(v) => {
            mine.push(0.0);
            encode(v, &mut mine);
        }
    }
    let all = ranks.all_gather(&mine);
    let local = local.map_err(Into::into)?;
    if let Some(rank) = all.iter().position(|v| v.first() != Some(&0.0)) {
        return Err(EngineError::Rank { rank });
    }
    Ok((local, all))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each rank gets every rank's values, in rank order, and exactly what was sent to
    /// it: a mix-up of `from` and `to` fails.
    #[test]
    fn thread_ranks_gather_and_exchange() {
        for size in 1..=4 {
            let out = ThreadRanks::run(size, |r| {
                let me = r.rank() as f64;
                let all = r.all_gather(&vec![me; r.rank() + 1]);
                let send = (0..r.size())
                    .map(|to| vec![me * 10.0 + to as f64])
                    .collect();
                (all, r.all_to_all(send))
            });
            for (rank, (all, got)) in out.iter().enumerate() {
                let want: Vec<Vec<f64>> = (0..size).map(|q| vec![q as f64; q + 1]).collect();
                assert_eq!(all, &want);
                let want: Vec<Vec<f64>> = (0..size)
                    .map(|from| vec![from as f64 * 10.0 + rank as f64])
                    .collect();
                assert_eq!(got, &want);
            }
        }
    }
}
