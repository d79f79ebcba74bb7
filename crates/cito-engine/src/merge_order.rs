//! The merge order of independent blocks, fixed by `(paths, block)` alone: the same
//! bits in one process, in any number of threads, and from any split into shards.
//!
//! The `B` blocks of a run fall into **chunks** of [`CHUNK_BLOCKS`] consecutive
//! blocks. Within a chunk the blocks are folded left to right onto an empty
//! accumulator (`((∅ ⊕ b₀) ⊕ b₁) ⊕ …`, the order a run of at most `CHUNK_BLOCKS`
//! blocks always had). The chunks' totals are then merged pairwise along the
//! implicit binary tree over chunk indices: node `(l, i)` covers the chunks
//! `[i·2ˡ, (i+1)·2ˡ)`, its value is `node(l−1, 2i) ⊕ node(l−1, 2i+1)`, and a child
//! that covers no chunk (past the last) is left out, so the root is the whole run.
//!
//! A **shard** — any contiguous range of blocks — reduces its blocks to [`Piece`]s
//! with [`PieceBuilder`]: the tree nodes it covers completely, the left fold of a chunk
//! it starts ([`PieceKind::Prefix`], when it ends inside that chunk), and the single
//! blocks of a chunk it enters in the middle (they must be folded one by one after
//! the previous shard's prefix). [`assemble`] puts any set of pieces that tiles the
//! run back together in the one order above, so one process (one shard of every
//! block) and any split give the same bits.
//!
//! A shard keeps at most `CHUNK_BLOCKS − 1` single blocks, one prefix and two tree
//! nodes per tree level (`2·⌈log₂ chunks⌉ + 2`) per step: its size does not grow
//! with its number of paths beyond that logarithm.

use std::collections::BTreeMap;
use std::ops::Range;

/// Blocks per chunk of the merge order (see the module docs).
pub const CHUNK_BLOCKS: u64 = 64;

/// Where a piece sits in the merge order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum PieceKind {
    /// The tree node `(level, index)` over whole chunks.
    Node {
        /// Level `l`: the node covers `2ˡ` chunks (fewer at the run's end).
        level: u32,
        /// Index `i`: the node's first chunk is `i·2ˡ`.
        index: u64,
    },
    /// The left fold of the first `len` blocks of chunk `chunk` (fewer than the chunk
    /// has: a whole chunk is the node `(0, chunk)`).
    Prefix {
        /// The chunk.
        chunk: u64,
        /// Its first `len` blocks.
        len: u64,
    },
    /// One block that does not start its chunk.
    Block {
        /// The block's index.
        index: u64,
    },
}

impl PieceKind {
    /// The blocks the piece covers, in a run of `n_blocks` blocks.
    pub fn blocks(self, n_blocks: u64) -> Range<u64> {
        match self {
            PieceKind::Node { level, index } => {
                let span = CHUNK_BLOCKS.saturating_mul(1u64.checked_shl(level).unwrap_or(u64::MAX));
                let lo = index.saturating_mul(span);
                // Saturated past u64: an empty range at the end (never canonical).
                lo.min(n_blocks)..lo.saturating_add(span).min(n_blocks)
            }
            PieceKind::Prefix { chunk, len } => {
                let lo = chunk.saturating_mul(CHUNK_BLOCKS);
                lo.min(n_blocks)..lo.saturating_add(len).min(n_blocks)
            }
            PieceKind::Block { index } => {
                index.min(n_blocks)..index.saturating_add(1).min(n_blocks)
            }
        }
    }
}

/// A value with its place in the merge order.
#[derive(Debug, Clone, PartialEq)]
pub struct Piece<A> {
    /// Where it sits.
    pub kind: PieceKind,
    /// The merged accumulators of its blocks.
    pub value: A,
}

/// Why a set of pieces does not make a run.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AssembleError {
    /// Blocks no piece covers (the ranges, in order).
    #[error("no piece covers blocks {}", list_ranges(.0))]
    Missing(Vec<Range<u64>>),
    /// Two pieces cover the same block.
    #[error("blocks {0:?} are covered twice")]
    Overlap(Range<u64>),
    /// A piece that this merge order never makes (it covers nothing, lies past the
    /// run's end, or is a multi-block range that does not start its chunk).
    #[error("a piece {0:?} that is not part of a run of {1} blocks")]
    Foreign(PieceKind, u64),
}

fn list_ranges(r: &[Range<u64>]) -> String {
    r.iter()
        .map(|r| {
            if r.end == r.start + 1 {
                r.start.to_string()
            } else {
                format!("{}..{}", r.start, r.end - 1)
            }
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// Reduces the blocks of one shard, given in block order, to [`Piece`]s.
pub struct PieceBuilder<A, E, M> {
    n_blocks: u64,
    next_block: Option<u64>,
    empty: E,
    merge: M,
    /// The left fold of the current chunk, from its first block (and how many).
    prefix: Option<(u64, u64, A)>,
    /// Single blocks of a chunk entered in the middle.
    singles: Vec<Piece<A>>,
    /// Tree nodes not yet merged with their right sibling, in block order.
    stack: Vec<(u32, u64, A)>,
}

impl<A, E, M> std::fmt::Debug for PieceBuilder<A, E, M> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PieceBuilder")
            .field("n_blocks", &self.n_blocks)
            .field("next_block", &self.next_block)
            .field("singles", &self.singles.len())
            .field("nodes", &self.stack.len())
            .finish_non_exhaustive()
    }
}

impl<A, E: Fn() -> A, M: Fn(&mut A, A)> PieceBuilder<A, E, M> {
    /// A builder for a run of `n_blocks` blocks; `empty` is the empty accumulator
    /// and `merge(a, b)` adds `b`, the blocks that follow `a`'s.
    pub fn new(n_blocks: u64, empty: E, merge: M) -> Self {
        PieceBuilder {
            n_blocks,
            next_block: None,
            empty,
            merge,
            prefix: None,
            singles: Vec::new(),
            stack: Vec::new(),
        }
    }

    /// Adds block `index`, the block after the previous one.
    ///
    /// # Panics
    /// If the blocks are not consecutive or `index` is past the run's end.
    pub fn push(&mut self, index: u64, value: A) {
        assert!(index < self.n_blocks, "block {index} of {}", self.n_blocks);
        if let Some(next) = self.next_block {
            assert_eq!(index, next, "blocks must be pushed in order");
        }
        self.next_block = Some(index + 1);
        let chunk = index / CHUNK_BLOCKS;
        let chunk_end = ((chunk + 1) * CHUNK_BLOCKS).min(self.n_blocks);
        if index.is_multiple_of(CHUNK_BLOCKS) {
            self.prefix = Some((chunk, 0, (self.empty)()));
        }
        match &mut self.prefix {
            Some((c, len, acc)) if *c == chunk => {
                (self.merge)(acc, value);
                *len += 1;
            }
            _ => self.singles.push(Piece {
                kind: PieceKind::Block { index },
                value,
            }),
        }
        if index + 1 == chunk_end
            && let Some((c, _, acc)) = self.prefix.take_if(|(c, _, _)| *c == chunk)
        {
            self.push_node(0, c, acc);
        }
    }

    fn push_node(&mut self, mut level: u32, mut index: u64, mut acc: A) {
        while index % 2 == 1
            && let Some((l, i, _)) = self.stack.last()
            && *l == level
            && *i + 1 == index
        {
            let (_, _, mut left) = self.stack.pop().expect("just looked at it");
            (self.merge)(&mut left, acc);
            acc = left;
            level += 1;
            index /= 2;
        }
        self.stack.push((level, index, acc));
    }

    /// The shard's pieces, in block order.
    pub fn finish(self) -> Vec<Piece<A>> {
        let mut pieces = self.singles;
        pieces.extend(self.stack.into_iter().map(|(level, index, value)| Piece {
            kind: PieceKind::Node { level, index },
            value,
        }));
        if let Some((chunk, len, value)) = self.prefix {
            pieces.push(Piece {
                kind: PieceKind::Prefix { chunk, len },
                value,
            });
        }
        pieces
    }
}

/// The run's total from pieces that tile its `n_blocks` blocks (in any order), merged
/// in the one order of the module docs. `n_blocks = 0` gives `empty()`.
pub fn assemble<A>(
    pieces: Vec<Piece<A>>,
    n_blocks: u64,
    empty: impl Fn() -> A,
    merge: impl Fn(&mut A, A),
) -> Result<A, AssembleError> {
    let mut by_start: BTreeMap<u64, Piece<A>> = BTreeMap::new();
    for p in pieces {
        if !is_canonical(p.kind, n_blocks) {
            return Err(AssembleError::Foreign(p.kind, n_blocks));
        }
        let start = p.kind.blocks(n_blocks).start;
        if let Some(prev) = by_start.insert(start, p) {
            return Err(AssembleError::Overlap(prev.kind.blocks(n_blocks)));
        }
    }
    // Tiling: consecutive ranges, from 0 to n_blocks.
    let mut missing = Vec::new();
    let mut at = 0;
    for p in by_start.values() {
        let r = p.kind.blocks(n_blocks);
        if r.start > at {
            missing.push(at..r.start);
        } else if r.start < at {
            return Err(AssembleError::Overlap(r.start..at.min(r.end)));
        }
        at = r.end;
    }
    if at < n_blocks {
        missing.push(at..n_blocks);
    }
    if !missing.is_empty() {
        return Err(AssembleError::Missing(missing));
    }
    // Chunks split between shards: their prefix, then their single blocks in order.
    let mut nodes: BTreeMap<(u32, u64), A> = BTreeMap::new();
    let mut open: Option<(u64, A)> = None;
    for p in by_start.into_values() {
        match p.kind {
            PieceKind::Node { level, index } => {
                nodes.insert((level, index), p.value);
            }
            PieceKind::Prefix { chunk, .. } => open = Some((chunk, p.value)),
            PieceKind::Block { index } => {
                let chunk = index / CHUNK_BLOCKS;
                let (c, acc) = open
                    .as_mut()
                    .filter(|(c, _)| *c == chunk)
                    .ok_or(AssembleError::Foreign(p.kind, n_blocks))?;
                debug_assert_eq!(*c, chunk);
                merge(acc, p.value);
                let chunk_end = ((chunk + 1) * CHUNK_BLOCKS).min(n_blocks);
                if index + 1 == chunk_end {
                    let (c, acc) = open.take().expect("just merged into it");
                    nodes.insert((0, c), acc);
                }
            }
        }
    }
    let n_chunks = n_blocks.div_ceil(CHUNK_BLOCKS);
    if n_chunks == 0 {
        return Ok(empty());
    }
    let root = u64::BITS - (n_chunks - 1).leading_zeros();
    Ok(evaluate(&mut nodes, root, 0, n_chunks, &merge).expect("the pieces tile the run"))
}

/// The first chunk of tree node `(level, index)` (`None` past `u64`).
fn first_chunk(level: u32, index: u64) -> Option<u64> {
    index.checked_mul(1u64.checked_shl(level)?)
}

/// Whether this merge order makes `kind` in a run of `n_blocks` blocks.
fn is_canonical(kind: PieceKind, n_blocks: u64) -> bool {
    match kind {
        PieceKind::Node { level, index } => first_chunk(level, index)
            .and_then(|c| c.checked_mul(CHUNK_BLOCKS))
            .is_some_and(|b| b < n_blocks),
        PieceKind::Prefix { chunk, len } => {
            let Some(first) = chunk.checked_mul(CHUNK_BLOCKS).filter(|&b| b < n_blocks) else {
                return false;
            };
            len >= 1 && len < CHUNK_BLOCKS.min(n_blocks - first)
        }
        PieceKind::Block { index } => index < n_blocks && index % CHUNK_BLOCKS != 0,
    }
}

/// The value of tree node `(level, index)`, taken from `nodes` or made from its
/// children; `None` when it covers no chunk.
fn evaluate<A>(
    nodes: &mut BTreeMap<(u32, u64), A>,
    level: u32,
    index: u64,
    n_chunks: u64,
    merge: &impl Fn(&mut A, A),
) -> Option<A> {
    if first_chunk(level, index)? >= n_chunks {
        return None;
    }
    if let Some(v) = nodes.remove(&(level, index)) {
        return Some(v);
    }
    assert!(
        level > 0,
        "chunk {index} is covered (checked by the tiling)"
    );
    let left = evaluate(nodes, level - 1, 2 * index, n_chunks, merge);
    let right = evaluate(nodes, level - 1, 2 * index + 1, n_chunks, merge);
    match (left, right) {
        (Some(mut l), Some(r)) => {
            merge(&mut l, r);
            Some(l)
        }
        (l, None) => l,
        (None, Some(_)) => unreachable!("a right child without a left one"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The merge as a formula: `(a+b)`, so that two orders give equal strings only
    /// when they are the same order.
    fn formula(pieces: Vec<Piece<String>>, n_blocks: u64) -> Result<String, AssembleError> {
        assemble(
            pieces,
            n_blocks,
            || "∅".to_string(),
            |a, b| *a = format!("({a}+{b})"),
        )
    }

    fn shard(blocks: Range<u64>, n_blocks: u64) -> Vec<Piece<String>> {
        let mut b = PieceBuilder::new(
            n_blocks,
            || "∅".to_string(),
            |a: &mut String, v| *a = format!("({a}+{v})"),
        );
        for j in blocks {
            b.push(j, format!("b{j}"));
        }
        b.finish()
    }

    /// The split of `n_blocks` at the cuts (sorted, inside the run).
    fn split(n_blocks: u64, cuts: &[u64]) -> Vec<Piece<String>> {
        let mut edges = vec![0];
        edges.extend_from_slice(cuts);
        edges.push(n_blocks);
        edges
            .windows(2)
            .flat_map(|w| shard(w[0]..w[1], n_blocks))
            .collect()
    }

    #[test]
    fn up_to_one_chunk_the_order_is_the_left_fold() {
        for n in 1..=CHUNK_BLOCKS {
            let mut fold = "∅".to_string();
            for j in 0..n {
                fold = format!("({fold}+b{j})");
            }
            assert_eq!(formula(split(n, &[]), n).unwrap(), fold, "{n} blocks");
        }
    }

    #[test]
    fn every_split_gives_the_single_shard_order() {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = |bound: u64| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state % bound
        };
        let sizes = (1..=200).chain([575, 576, 577, 1000, 64 * 33 + 5]);
        for n in sizes {
            let one = formula(split(n, &[]), n).unwrap();
            // Even splits into 2..9 shards, as `--shard I/N` makes them…
            for shards in 2..=9u64 {
                let cuts: Vec<u64> = (1..shards).map(|i| i * n / shards).collect();
                assert_eq!(
                    formula(split(n, &cuts), n).unwrap(),
                    one,
                    "{n} blocks, {shards} shards"
                );
            }
            // …and random cuts, in any order of the pieces.
            for _ in 0..4 {
                let mut cuts: Vec<u64> = (0..next(6)).map(|_| 1 + next(n.max(2) - 1)).collect();
                cuts.retain(|&c| c < n);
                cuts.sort_unstable();
                cuts.dedup();
                let mut pieces = split(n, &cuts);
                pieces.reverse();
                assert_eq!(
                    formula(pieces, n).unwrap(),
                    one,
                    "{n} blocks, cuts {cuts:?}"
                );
            }
        }
    }

    #[test]
    fn the_tree_above_chunks_is_pairwise() {
        // Three chunks: (c0 + c1) + c2, each chunk its own left fold.
        let n = 3 * CHUNK_BLOCKS;
        let f = formula(split(n, &[]), n).unwrap();
        let chunk = |c: u64| {
            let mut fold = "∅".to_string();
            for j in c * CHUNK_BLOCKS..(c + 1) * CHUNK_BLOCKS {
                fold = format!("({fold}+b{j})");
            }
            fold
        };
        assert_eq!(f, format!("(({}+{})+{})", chunk(0), chunk(1), chunk(2)));
    }

    #[test]
    fn a_shard_keeps_few_pieces() {
        let n = 64 * 1000 + 17;
        for (lo, hi) in [(0, n), (5, n - 3), (63, 64 * 513 + 1), (64 * 7, 64 * 900)] {
            let pieces = shard(lo..hi, n).len() as u64;
            let bound = (CHUNK_BLOCKS - 1) + 1 + 2 * 10 + 2;
            assert!(pieces <= bound, "{lo}..{hi}: {pieces} pieces > {bound}");
        }
    }

    #[test]
    fn gaps_overlaps_and_foreign_pieces_are_refused() {
        let n = 200;
        let mut pieces = split(n, &[50, 130]);
        let missing: Vec<_> = shard(50..130, n);
        pieces.retain(|p| !missing.iter().any(|m| m.kind == p.kind));
        assert_eq!(
            formula(pieces, n).unwrap_err(),
            AssembleError::Missing(std::iter::once(50..130).collect())
        );
        let mut twice = split(n, &[70]);
        twice.extend(shard(70..n, n));
        assert!(matches!(
            formula(twice, n).unwrap_err(),
            AssembleError::Overlap(_)
        ));
        let mut foreign = split(n, &[]);
        foreign.push(Piece {
            kind: PieceKind::Block { index: 64 },
            value: "x".into(),
        });
        assert!(matches!(
            formula(foreign, n).unwrap_err(),
            AssembleError::Foreign(..)
        ));
        let past = vec![Piece {
            kind: PieceKind::Node { level: 3, index: 1 },
            value: "x".into(),
        }];
        assert!(matches!(
            formula(past, n).unwrap_err(),
            AssembleError::Foreign(..)
        ));
        assert_eq!(formula(Vec::new(), 0).unwrap(), "∅");
    }
}
