//! `mpirun -n R cito run …`: how cito knows an MPI launcher started it, and (in the
//! `mpi` build) the ranks of [`cito_engine::Ranks`] over MPI.
//!
//! An MPI launcher is recognised by the variables it sets for its processes:
//! `OMPI_COMM_WORLD_SIZE` (Open MPI's `mpirun`) or `PMI_SIZE` (MPICH's Hydra, Slurm's
//! `srun --mpi=pmi2`). Without the `mpi` feature, a launch of more than one process
//! is refused: every process would run the whole ensemble and write the same file.

/// The number of processes an MPI launcher started, and the variable that says so.
pub(crate) fn launcher_size() -> Option<(usize, &'static str)> {
    ["OMPI_COMM_WORLD_SIZE", "PMI_SIZE"]
        .into_iter()
        .find_map(|var| {
            let n = std::env::var(var).ok()?.trim().parse().ok()?;
            Some((n, var))
        })
}

/// Refuses a launch of more than one process for commands that do not run across
/// ranks (`what` names the command), and for every command of a build without MPI.
pub(crate) fn refuse_multi_process(what: &str) -> anyhow::Result<()> {
    if let Some((n, var)) = launcher_size().filter(|(n, _)| *n > 1) {
        if cfg!(feature = "mpi") {
            anyhow::bail!(
                "{what}: started as one of {n} MPI processes ({var} = {n}), but only `cito run` \
                 runs across ranks; start {what} once (`cito expect` shards with --shard)"
            );
        }
        anyhow::bail!(
            "{what}: started as one of {n} MPI processes ({var} = {n}), but this build of cito \
             has no MPI: every process would run the whole job and write the same file. Build \
             with `cargo build --release --features mpi`, or split free and closed-loop runs \
             with --shard auto/N"
        );
    }
    Ok(())
}

#[cfg(feature = "mpi")]
pub(crate) use with_mpi::MpiRanks;

#[cfg(feature = "mpi")]
mod with_mpi {
    use mpi::Count;
    use mpi::datatype::{Partition, PartitionMut};
    use mpi::topology::SimpleCommunicator;
    use mpi::traits::*;
    use std::cell::Cell;

    /// The world communicator as [`cito_engine::Ranks`], counting the bytes this rank
    /// sends to the others.
    pub(crate) struct MpiRanks {
        world: SimpleCommunicator,
        sent: Cell<u64>,
    }

    /// `v.len()` as an MPI count.
    fn count(n: usize) -> Count {
        Count::try_from(n).unwrap_or_else(|_| {
            // A message of 2³¹ values or more: the MPI interface counts in `int`.
            eprintln!("error: an MPI message of {n} values exceeds MPI's 2^31 - 1");
            std::process::exit(2)
        })
    }

    fn displacements(counts: &[Count]) -> (Vec<Count>, usize) {
        let mut total = 0usize;
        let displs = counts
            .iter()
            .map(|&c| {
                let d = count(total);
                total += c as usize;
                d
            })
            .collect();
        (displs, total)
    }

    fn split(flat: &[f64], counts: &[Count]) -> Vec<Vec<f64>> {
        let mut at = 0;
        counts
            .iter()
            .map(|&c| {
                let v = flat[at..at + c as usize].to_vec();
                at += c as usize;
                v
            })
            .collect()
    }

    impl MpiRanks {
        pub(crate) fn new(world: SimpleCommunicator) -> Self {
            MpiRanks {
                world,
                sent: Cell::new(0),
            }
        }

        /// Bytes this rank has sent to the other ranks so far.
        pub(crate) fn bytes_sent(&self) -> u64 {
            self.sent.get()
        }

        /// The sum over all ranks of `value` (not counted in [`Self::bytes_sent`]).
        pub(crate) fn sum(&self, value: u64) -> u64 {
            let mut all = vec![0u64; self.world.size() as usize];
            self.world.all_gather_into(&value, &mut all[..]);
            all.iter().sum()
        }

        fn add_sent(&self, bytes: usize) {
            self.sent.set(self.sent.get() + bytes as u64);
        }
    }

    impl cito_engine::Ranks for MpiRanks {
        fn rank(&self) -> usize {
            self.world.rank() as usize
        }
        fn size(&self) -> usize {
            self.world.size() as usize
        }
        fn all_gather(&self, local: &[f64]) -> Vec<Vec<f64>> {
            let size = self.size();
            let mut counts = vec![0 as Count; size];
            self.world
                .all_gather_into(&count(local.len()), &mut counts[..]);
            let (displs, total) = displacements(&counts);
            let mut flat = vec![0.0; total];
            let mut parts = PartitionMut::new(&mut flat[..], &counts[..], &displs[..]);
            self.world.all_gather_varcount_into(local, &mut parts);
            let per_peer = std::mem::size_of::<Count>() + std::mem::size_of_val(local);
            self.add_sent(per_peer * (size - 1));
            split(&flat, &counts)
        }
        fn all_to_all(&self, send: Vec<Vec<f64>>) -> Vec<Vec<f64>> {
            let (size, me) = (self.size(), self.rank());
            let send_counts: Vec<Count> = send.iter().map(|v| count(v.len())).collect();
            let mut recv_counts = vec![0 as Count; size];
            self.world
                .all_to_all_into(&send_counts[..], &mut recv_counts[..]);
            let (send_displs, _) = displacements(&send_counts);
            let (recv_displs, total) = displacements(&recv_counts);
            let flat: Vec<f64> = send.concat();
            let mut recv = vec![0.0; total];
            self.world.all_to_all_varcount_into(
                &Partition::new(&flat[..], &send_counts[..], &send_displs[..]),
                &mut PartitionMut::new(&mut recv[..], &recv_counts[..], &recv_displs[..]),
            );
            let off_rank: usize = send
                .iter()
                .enumerate()
                .filter(|(q, _)| *q != me)
                .map(|(_, v)| std::mem::size_of::<Count>() + std::mem::size_of_val(&v[..]))
                .sum();
            self.add_sent(off_rank);
            split(&recv, &recv_counts)
        }
    }
}
