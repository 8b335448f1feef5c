//! `SeenBuffer`: points in representation (ψ) space with exact KD-tree queries.
//!
//! RSD needs, for a batch of diagonal Gaussians N(m, diag(s²)), the buffer point of highest density
//! (docs/reference.md §7.3 "confidence", §7.4 mixture weights). Maximising log N(x; m, s) over x is a nearest-neighbour
//! search under the per-query metric Σ_a ((x_a − m_a)/s_a)², which shared-metric trees (scipy, pykdtree)
//! cannot answer, so we keep our own KD-tree that prunes with each query's own scaling.
//!
//! Exactness is the contract: every query returns exactly what a brute-force scan returns, with exact
//! ties going to the lowest insertion index (numpy's first-occurrence argmin/argmax). Two details make
//! that hold in floating point, not just in exact arithmetic:
//! * a subtree's lower bound is recomputed from per-axis offsets with the same term function and the
//!   same axis order as a point's distance, so rounding is monotone and the bound never exceeds the
//!   distance of any point inside (an incrementally updated bound could);
//! * a subtree is pruned only when its bound is strictly worse, or equal with only larger indices inside.

use rayon::prelude::*;

use crate::core_err;
use crate::error::CoreResult;

/// Points per leaf bucket. 16 measured best overall for 16 queries at d = 2 and 4 over 1e4-1e5 points
/// (8 is ~10% slower; 32 is equal at d = 4 and up to 30% slower at d = 2, N = 1e4).
const LEAF_SIZE: usize = 16;

/// Below this many queries a rayon fan-out costs more than it saves. Measured on 2 (shared) cores over
/// 1e5 points: 16 queries take 4 µs (d = 2) / 10 µs (d = 4) sequentially and 10-17 µs with rayon;
/// 1024 queries at d = 4 take 1.2-1.4 ms sequentially and 0.8 ms with rayon (d = 2: no gain).
const PARALLEL_MIN_QUERIES: usize = 256;

/// Chunks of at most this many points are scanned directly instead of getting cached trees.
/// Measured (16 Gaussians x 16 chunks, d = 4): scanning and cached trees tie at 64 points per chunk,
/// trees win from 128 on (77 vs 94 µs; 111 vs 596 µs at 1024) and building them costs ~1.5 µs per point.
const BRUTE_FORCE_MAX_CHUNK: usize = 64;

/// Query dimensions up to this keep the search's per-axis offsets on the stack.
const STACK_DIMS: usize = 16;

/// How a coordinate difference on one axis contributes to the (squared) distance.
trait Metric: Sync {
    fn term(&self, axis: usize, diff: f64) -> f64;
}

/// Squared Euclidean distance.
struct Euclidean;

impl Metric for Euclidean {
    #[inline(always)]
    fn term(&self, _axis: usize, diff: f64) -> f64 {
        diff * diff
    }
}

/// Σ_a ((x_a − m_a)/s_a)²: the Mahalanobis distance of a diagonal Gaussian with standard deviations `s`,
/// computed as ((x_a − m_a)·(1/s_a))² because a multiply is several times cheaper than a divide
/// (within an ulp per term of the divided form).
struct Standardized {
    inv_stds: Vec<f64>,
}

impl Standardized {
    fn new(stds: &[f64]) -> Standardized {
        Standardized {
            inv_stds: stds.iter().map(|s| 1.0 / s).collect(),
        }
    }
}

impl Metric for Standardized {
    #[inline(always)]
    fn term(&self, axis: usize, diff: f64) -> f64 {
        let t = diff * self.inv_stds[axis];
        t * t
    }
}

/// Summed in axis order from 0: the tree's lower bounds rely on this exact order.
#[inline(always)]
fn distance<M: Metric>(metric: &M, point: &[f64], query: &[f64]) -> f64 {
    point
        .iter()
        .zip(query)
        .enumerate()
        .fold(0.0, |acc, (axis, (&x, &q))| acc + metric.term(axis, q - x))
}

/// The best point found so far, ordered by (distance, index).
#[derive(Clone, Copy, Debug)]
struct Best {
    dist: f64,
    index: usize,
}

impl Best {
    const NONE: Best = Best {
        dist: f64::INFINITY,
        index: usize::MAX,
    };

    #[inline(always)]
    fn is_beaten_by(&self, dist: f64, index: usize) -> bool {
        dist < self.dist || (dist == self.dist && index < self.index)
    }
}

/// Scan `points` (row-major, `dim` columns) whose first row has buffer index `first_index`.
fn scan<M: Metric>(
    metric: &M,
    points: &[f64],
    dim: usize,
    first_index: usize,
    query: &[f64],
) -> Best {
    let mut best = Best::NONE;
    for (i, point) in points.chunks_exact(dim).enumerate() {
        let dist = distance(metric, point, query);
        if best.is_beaten_by(dist, first_index + i) {
            best = Best {
                dist,
                index: first_index + i,
            };
        }
    }
    best
}

#[derive(Clone, Copy, Debug)]
enum NodeKind {
    /// Rows `start..end` of the tree-ordered points.
    Leaf { start: usize, end: usize },
    /// Left holds coordinates ≤ `split` on `axis`, right ≥ `split` (duplicates of the median may sit on both sides).
    Split {
        axis: usize,
        split: f64,
        left: usize,
        right: usize,
    },
}

#[derive(Clone, Copy, Debug)]
struct Node {
    kind: NodeKind,
    /// Smallest buffer index in the subtree: lets exact ties prune subtrees that cannot win.
    min_index: usize,
}

/// A KD-tree over a contiguous run of buffer points, stored in tree order for cache-friendly leaves.
#[derive(Clone, Debug)]
struct KdTree {
    dim: usize,
    points: Vec<f64>,
    index: Vec<usize>,
    nodes: Vec<Node>,
}

impl KdTree {
    /// `points` is row-major with `dim` columns, non-empty; its first row has buffer index `first_index`.
    fn build(points: &[f64], dim: usize, first_index: usize) -> KdTree {
        let n = points.len() / dim;
        let mut builder = Builder::new(points, dim, first_index);
        builder.node(0, n);
        KdTree {
            dim,
            points: builder.rows,
            index: builder.index,
            nodes: builder.nodes,
        }
    }

    fn nearest<M: Metric>(&self, metric: &M, query: &[f64]) -> Best {
        // Typical dims fit on the stack; searches over many tiny chunk trees would otherwise be
        // dominated by this allocation.
        let mut on_stack = [0.0; STACK_DIMS];
        let mut on_heap = Vec::new();
        let offsets = if self.dim <= STACK_DIMS {
            &mut on_stack[..self.dim]
        } else {
            on_heap.resize(self.dim, 0.0);
            &mut on_heap[..]
        };
        let mut search = Search {
            tree: self,
            metric,
            query,
            offsets,
            best: Best::NONE,
        };
        search.visit(0, 0.0);
        search.best
    }
}

/// Builds a tree by partitioning the rows themselves in place around a sampled median, so each
/// level is a few sequential passes without index indirection (2-3x faster at N = 3e5 than an exact
/// median selected through an index array). Any split value works for exactness; balance only
/// matters for speed, and an exact median is the fallback when the sample misleads (duplicates).
struct Builder {
    dim: usize,
    /// The points, ending up in tree order.
    rows: Vec<f64>,
    /// Buffer index of each row of `rows`.
    index: Vec<usize>,
    nodes: Vec<Node>,
    sample: Vec<f64>,
    keys: Vec<(f64, usize)>,
    scratch_rows: Vec<f64>,
    scratch_index: Vec<usize>,
}

/// Rows sampled (evenly spaced) to estimate a node's median split value.
const MEDIAN_SAMPLE: usize = 31;

/// Rows sampled (evenly spaced) to choose a node's split axis.
const SPREAD_SAMPLE: usize = 64;

impl Builder {
    fn new(points: &[f64], dim: usize, first_index: usize) -> Builder {
        let n = points.len() / dim;
        Builder {
            dim,
            rows: points.to_vec(),
            index: (first_index..first_index + n).collect(),
            nodes: Vec::with_capacity(4 * n / LEAF_SIZE + 1),
            sample: Vec::with_capacity(MEDIAN_SAMPLE),
            keys: Vec::new(),
            scratch_rows: Vec::new(),
            scratch_index: Vec::new(),
        }
    }

    /// Builds the subtree over rows `start..end`, returns its node id.
    fn node(&mut self, start: usize, end: usize) -> usize {
        let id = self.nodes.len();
        let count = end - start;
        if count <= LEAF_SIZE {
            let min_index = self.index[start..end].iter().copied().min();
            self.nodes.push(Node {
                kind: NodeKind::Leaf { start, end },
                min_index: min_index.unwrap_or(usize::MAX),
            });
            return id;
        }
        let axis = self.widest_axis(start, end);
        let (mid, split) = self.split(start, end, axis);
        self.nodes.push(Node {
            kind: NodeKind::Leaf { start: 0, end: 0 },
            min_index: usize::MAX,
        });
        let left = self.node(start, mid);
        let right = self.node(mid, end);
        self.nodes[id] = Node {
            kind: NodeKind::Split {
                axis,
                split,
                left,
                right,
            },
            min_index: self.nodes[left].min_index.min(self.nodes[right].min_index),
        };
        id
    }

    fn value(&self, row: usize, axis: usize) -> f64 {
        self.rows[row * self.dim + axis]
    }

    /// The axis along which a sample of rows `start..end` spreads most (first one on ties). A sample
    /// is enough to pick a good axis and avoids a full pass per node.
    fn widest_axis(&mut self, start: usize, end: usize) -> usize {
        let dim = self.dim;
        let count = end - start;
        let taken = SPREAD_SAMPLE.min(count);
        let mut best_axis = 0;
        let mut best_spread = f64::NEG_INFINITY;
        for axis in 0..dim {
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for k in 0..taken {
                let v = self.value(start + k * count / taken, axis);
                lo = lo.min(v);
                hi = hi.max(v);
            }
            if hi - lo > best_spread {
                best_axis = axis;
                best_spread = hi - lo;
            }
        }
        best_axis
    }

    /// Reorders rows `start..end` into left (≤ split on `axis`) then right (≥ split); returns
    /// (first right row, split), both sides non-empty and neither smaller than 1/16 of the rows.
    fn split(&mut self, start: usize, end: usize, axis: usize) -> (usize, f64) {
        let count = end - start;
        let balanced = |mid: usize| (mid - start).min(end - mid) >= (count / 16).max(1);
        let pivot = self.sampled_median(start, end, axis);
        let mid = self.partition(start, end, |v| v < pivot, axis);
        if balanced(mid) {
            return (mid, pivot);
        }
        let mid = self.partition(start, end, |v| v <= pivot, axis);
        if balanced(mid) {
            return (mid, pivot);
        }
        let mid = start + count / 2;
        (mid, self.select_exact_median(start, end, axis, mid - start))
    }

    fn sampled_median(&mut self, start: usize, end: usize, axis: usize) -> f64 {
        let count = end - start;
        let taken = MEDIAN_SAMPLE.min(count);
        self.sample.clear();
        for k in 0..taken {
            let row = start + k * count / taken;
            self.sample.push(self.rows[row * self.dim + axis]);
        }
        let (_, median, _) = self
            .sample
            .select_nth_unstable_by(taken / 2, f64::total_cmp);
        *median
    }

    /// Hoare partition of rows `start..end`: rows whose `axis` value satisfies `goes_left` first.
    /// Returns the first row of the rest.
    fn partition(
        &mut self,
        start: usize,
        end: usize,
        goes_left: impl Fn(f64) -> bool,
        axis: usize,
    ) -> usize {
        let (mut i, mut j) = (start, end);
        loop {
            while i < j && goes_left(self.value(i, axis)) {
                i += 1;
            }
            while i < j && !goes_left(self.value(j - 1, axis)) {
                j -= 1;
            }
            if i + 1 >= j {
                return i;
            }
            self.swap_rows(i, j - 1);
            i += 1;
            j -= 1;
        }
    }

    fn swap_rows(&mut self, a: usize, b: usize) {
        let dim = self.dim;
        let (head, tail) = self.rows.split_at_mut(b * dim);
        head[a * dim..(a + 1) * dim].swap_with_slice(&mut tail[..dim]);
        self.index.swap(a, b);
    }

    /// Exact positional median: the `mid` lowest rows on `axis` first; returns the median value.
    fn select_exact_median(&mut self, start: usize, end: usize, axis: usize, mid: usize) -> f64 {
        let dim = self.dim;
        let rows = &self.rows[start * dim..end * dim];
        self.keys.clear();
        self.keys
            .extend(rows.chunks_exact(dim).map(|r| r[axis]).zip(0..end - start));
        self.keys
            .select_nth_unstable_by(mid, |a, b| a.0.total_cmp(&b.0));
        self.scratch_rows.clear();
        self.scratch_index.clear();
        for &(_, r) in &self.keys {
            self.scratch_rows
                .extend_from_slice(&rows[r * dim..(r + 1) * dim]);
            self.scratch_index.push(self.index[start + r]);
        }
        self.rows[start * dim..end * dim].copy_from_slice(&self.scratch_rows);
        self.index[start..end].copy_from_slice(&self.scratch_index);
        self.keys[mid].0
    }
}

/// One best-first descent (near child first) with Arya–Mount offsets: `offsets[a]` is the query's
/// distance along axis `a` to the current cell, so Σ term(a, offsets[a]) lower-bounds every point in it.
struct Search<'t, M> {
    tree: &'t KdTree,
    metric: &'t M,
    query: &'t [f64],
    offsets: &'t mut [f64],
    best: Best,
}

impl<M: Metric> Search<'_, M> {
    #[inline(always)]
    fn can_improve(&self, node: usize, bound: f64) -> bool {
        bound < self.best.dist
            || (bound == self.best.dist && self.tree.nodes[node].min_index < self.best.index)
    }

    fn visit(&mut self, node: usize, bound: f64) {
        if !self.can_improve(node, bound) {
            return;
        }
        match self.tree.nodes[node].kind {
            NodeKind::Leaf { start, end } => self.scan_leaf(start, end),
            NodeKind::Split {
                axis,
                split,
                left,
                right,
            } => {
                let diff = self.query[axis] - split;
                let (near, far) = if diff < 0.0 {
                    (left, right)
                } else {
                    (right, left)
                };
                self.visit(near, bound);
                let saved = self.offsets[axis];
                self.offsets[axis] = diff;
                let far_bound = self.offsets_bound();
                self.visit(far, far_bound);
                self.offsets[axis] = saved;
            }
        }
    }

    fn offsets_bound(&self) -> f64 {
        self.offsets
            .iter()
            .enumerate()
            .fold(0.0, |acc, (axis, &off)| acc + self.metric.term(axis, off))
    }

    fn scan_leaf(&mut self, start: usize, end: usize) {
        let dim = self.tree.dim;
        let rows = self.tree.points[start * dim..end * dim].chunks_exact(dim);
        for (point, &index) in rows.zip(&self.tree.index[start..end]) {
            let dist = distance(self.metric, point, self.query);
            if self.best.is_beaten_by(dist, index) {
                self.best = Best { dist, index };
            }
        }
    }
}

/// Per-chunk search structures for one chunk count `k`, valid until the next extend/clear.
#[derive(Clone, Debug)]
struct ChunkTrees {
    chunks: usize,
    trees: Vec<KdTree>,
}

/// Points in representation space (row-major f64, `dim` columns) with exact nearest and
/// maximum-Gaussian-density queries. The index is rebuilt lazily on the first query after a change.
#[derive(Clone, Debug)]
pub struct SeenBuffer {
    dim: usize,
    points: Vec<f64>,
    tree: Option<KdTree>,
    chunk_trees: Option<ChunkTrees>,
}

impl SeenBuffer {
    pub fn new(dim: usize) -> CoreResult<SeenBuffer> {
        if dim == 0 {
            return core_err!("dim: must be > 0, got 0");
        }
        Ok(SeenBuffer {
            dim,
            points: Vec::new(),
            tree: None,
            chunk_trees: None,
        })
    }

    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len() / self.dim
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// All points in insertion order, row-major.
    pub fn points(&self) -> &[f64] {
        &self.points
    }

    /// Appends row-major points (`points.len()` a multiple of `dim`, all finite). Empty input is a no-op.
    pub fn extend(&mut self, points: &[f64]) -> CoreResult<()> {
        if points.len() % self.dim != 0 {
            return core_err!(
                "points: expected a multiple of dim = {} values, got {}",
                self.dim,
                points.len()
            );
        }
        if let Some(i) = points.iter().position(|v| !v.is_finite()) {
            return core_err!(
                "points: contains NaN or inf (row {}, column {})",
                i / self.dim,
                i % self.dim
            );
        }
        if points.is_empty() {
            return Ok(());
        }
        self.points.extend_from_slice(points);
        self.invalidate();
        Ok(())
    }

    pub fn clear(&mut self) {
        self.points.clear();
        self.invalidate();
    }

    fn invalidate(&mut self) {
        self.tree = None;
        self.chunk_trees = None;
    }

    /// Rebuilds the whole-buffer tree now (queries do this lazily; exposed for benchmarks).
    pub fn rebuild_index(&mut self) {
        self.tree = if self.is_empty() {
            None
        } else {
            Some(KdTree::build(&self.points, self.dim, 0))
        };
    }

    fn tree(&mut self) -> CoreResult<&KdTree> {
        if self.is_empty() {
            return core_err!("SeenBuffer is empty: extend it with points before querying");
        }
        if self.tree.is_none() {
            self.rebuild_index();
        }
        match &self.tree {
            Some(tree) => Ok(tree),
            None => core_err!("SeenBuffer: index missing after rebuild"),
        }
    }

    /// For each row-major query: the index of the nearest point (Euclidean; lowest index on exact
    /// ties) and its distance (not squared).
    pub fn nearest(&mut self, queries: &[f64]) -> CoreResult<(Vec<usize>, Vec<f64>)> {
        check_queries(queries, self.dim, "queries")?;
        let dim = self.dim;
        let tree = self.tree()?;
        let best = map_queries(queries, dim, |q| tree.nearest(&Euclidean, q));
        Ok(best.iter().map(|b| (b.index, b.dist.sqrt())).unzip())
    }

    /// For each Gaussian (row-major `means`, `stds`): the index of the point of highest density, or with
    /// `chunks = Some(k)` one per (Gaussian, chunk), row-major [M, k] (see [`SeenBuffer::max_log_prob`]).
    pub fn argmax_log_prob(
        &mut self,
        means: &[f64],
        stds: &[f64],
        chunks: Option<usize>,
    ) -> CoreResult<Vec<usize>> {
        let best = self.best_log_prob(means, stds, chunks)?;
        Ok(best.into_iter().map(|(index, _)| index).collect())
    }

    /// For each Gaussian: max over points of log N(x; m, s) = −½ Σ((x−m)/s)² − Σ ln s − (d/2) ln 2π.
    ///
    /// `chunks = Some(k)` reproduces the authors' chunked maximum (docs/reference.md §7.3): the first (N / k)·k points
    /// in insertion order are split into k contiguous chunks of N / k points and each chunk gets its own
    /// maximum; the result is row-major [M, k] and indices are buffer indices.
    pub fn max_log_prob(
        &mut self,
        means: &[f64],
        stds: &[f64],
        chunks: Option<usize>,
    ) -> CoreResult<Vec<f64>> {
        let best = self.best_log_prob(means, stds, chunks)?;
        Ok(best.into_iter().map(|(_, value)| value).collect())
    }

    /// (argmax, max) of the log-density, per Gaussian or per (Gaussian, chunk).
    fn best_log_prob(
        &mut self,
        means: &[f64],
        stds: &[f64],
        chunks: Option<usize>,
    ) -> CoreResult<Vec<(usize, f64)>> {
        let dim = self.dim;
        check_queries(means, dim, "means")?;
        check_stds(stds, means.len(), dim)?;
        let found: Vec<Best> = match chunks {
            None => {
                let tree = self.tree()?;
                map_queries_with(means, stds, dim, |m, s| {
                    tree.nearest(&Standardized::new(s), m)
                })
            }
            Some(k) => {
                let searcher = self.chunk_searcher(k)?;
                map_queries_with(means, stds, dim, |m, s| searcher.best_per_chunk(m, s))
                    .into_iter()
                    .flatten()
                    .collect()
            }
        };
        let per_query = chunks.unwrap_or(1);
        let half_log_two_pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
        let mut out = Vec::with_capacity(found.len());
        for (s, group) in stds.chunks_exact(dim).zip(found.chunks_exact(per_query)) {
            let norm = s.iter().map(|v| v.ln()).sum::<f64>() + dim as f64 * half_log_two_pi;
            out.extend(group.iter().map(|b| (b.index, -0.5 * b.dist - norm)));
        }
        Ok(out)
    }

    fn chunk_searcher(&mut self, chunks: usize) -> CoreResult<ChunkSearcher<'_>> {
        let n = self.len();
        if chunks == 0 {
            return core_err!("chunks: must be > 0, got 0");
        }
        if n == 0 {
            return core_err!("SeenBuffer is empty: extend it with points before querying");
        }
        if chunks > n {
            return core_err!("chunks: must be <= the number of points ({n}), got {chunks}");
        }
        let chunk_len = n / chunks;
        let dim = self.dim;
        if chunk_len <= BRUTE_FORCE_MAX_CHUNK {
            return Ok(ChunkSearcher::Scan {
                points: &self.points[..chunks * chunk_len * dim],
                dim,
                chunk_len,
            });
        }
        if self.chunk_trees.as_ref().map(|c| c.chunks) != Some(chunks) {
            let trees = (0..chunks)
                .map(|c| {
                    let start = c * chunk_len;
                    let rows = &self.points[start * dim..(start + chunk_len) * dim];
                    KdTree::build(rows, dim, start)
                })
                .collect();
            self.chunk_trees = Some(ChunkTrees { chunks, trees });
        }
        match &self.chunk_trees {
            Some(c) => Ok(ChunkSearcher::Trees(&c.trees)),
            None => core_err!("SeenBuffer: chunk index missing after rebuild"),
        }
    }
}

/// Answers one Gaussian's query for every chunk.
enum ChunkSearcher<'a> {
    Scan {
        points: &'a [f64],
        dim: usize,
        chunk_len: usize,
    },
    Trees(&'a [KdTree]),
}

impl ChunkSearcher<'_> {
    fn best_per_chunk(&self, mean: &[f64], stds: &[f64]) -> Vec<Best> {
        let metric = Standardized::new(stds);
        match self {
            ChunkSearcher::Scan {
                points,
                dim,
                chunk_len,
            } => points
                .chunks_exact(chunk_len * dim)
                .enumerate()
                .map(|(c, rows)| scan(&metric, rows, *dim, c * chunk_len, mean))
                .collect(),
            ChunkSearcher::Trees(trees) => trees.iter().map(|t| t.nearest(&metric, mean)).collect(),
        }
    }
}

fn check_queries(values: &[f64], dim: usize, name: &str) -> CoreResult<()> {
    if values.len() % dim != 0 {
        return core_err!(
            "{name}: expected a multiple of dim = {dim} values, got {}",
            values.len()
        );
    }
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return core_err!(
            "{name}: contains NaN or inf (row {}, column {})",
            i / dim,
            i % dim
        );
    }
    Ok(())
}

fn check_stds(stds: &[f64], means_len: usize, dim: usize) -> CoreResult<()> {
    if stds.len() != means_len {
        return core_err!(
            "stds: expected the shape of means ({} x {dim} values), got {} values",
            means_len / dim,
            stds.len()
        );
    }
    if let Some(i) = stds.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
        return core_err!(
            "stds: must be finite and > 0, got {} at (row {}, column {})",
            stds[i],
            i / dim,
            i % dim
        );
    }
    Ok(())
}

/// Applies `f` to each row-major query, in parallel only when there are enough queries to pay for it.
fn map_queries<T: Send>(
    queries: &[f64],
    dim: usize,
    f: impl Fn(&[f64]) -> T + Sync + Send,
) -> Vec<T> {
    if queries.len() / dim >= PARALLEL_MIN_QUERIES {
        queries.par_chunks_exact(dim).map(f).collect()
    } else {
        queries.chunks_exact(dim).map(f).collect()
    }
}

/// Like [`map_queries`] over paired rows of `means` and `stds`.
fn map_queries_with<T: Send>(
    means: &[f64],
    stds: &[f64],
    dim: usize,
    f: impl Fn(&[f64], &[f64]) -> T + Sync + Send,
) -> Vec<T> {
    if means.len() / dim >= PARALLEL_MIN_QUERIES {
        means
            .par_chunks_exact(dim)
            .zip(stds.par_chunks_exact(dim))
            .map(|(m, s)| f(m, s))
            .collect()
    } else {
        means
            .chunks_exact(dim)
            .zip(stds.chunks_exact(dim))
            .map(|(m, s)| f(m, s))
            .collect()
    }
}

/// Brute-force scans with the same arithmetic as the tree: the reference for tests and benchmarks.
/// No validation: inputs must be well-formed (non-empty points, matching lengths, stds > 0).
pub mod brute_force {
    use super::{scan, Euclidean, Standardized};

    /// Nearest point (index, Euclidean distance) for each row-major query.
    pub fn nearest(points: &[f64], dim: usize, queries: &[f64]) -> (Vec<usize>, Vec<f64>) {
        queries
            .chunks_exact(dim)
            .map(|q| {
                let best = scan(&Euclidean, points, dim, 0, q);
                (best.index, best.dist.sqrt())
            })
            .unzip()
    }

    /// Index of the highest-density point for each diagonal Gaussian.
    pub fn argmax_log_prob(points: &[f64], dim: usize, means: &[f64], stds: &[f64]) -> Vec<usize> {
        means
            .chunks_exact(dim)
            .zip(stds.chunks_exact(dim))
            .map(|(m, s)| scan(&Standardized::new(s), points, dim, 0, m).index)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn uniform_points(rng: &mut Rng, n: usize, dim: usize) -> Vec<f64> {
        (0..n * dim).map(|_| 2.0 * rng.uniform() - 1.0).collect()
    }

    fn uniform_stds(rng: &mut Rng, n: usize, dim: usize) -> Vec<f64> {
        (0..n * dim).map(|_| 0.1 + 0.4 * rng.uniform()).collect()
    }

    /// Points on a small integer grid: many exact duplicates and exact distance ties.
    fn grid_points(rng: &mut Rng, n: usize, dim: usize) -> Vec<f64> {
        (0..n * dim).map(|_| rng.below(3) as f64).collect()
    }

    fn log_prob(x: &[f64], m: &[f64], s: &[f64]) -> f64 {
        let quad: f64 = x
            .iter()
            .zip(m)
            .zip(s)
            .map(|((x, m), s)| ((x - m) / s).powi(2))
            .sum();
        let norm: f64 = s.iter().map(|v| v.ln()).sum();
        -0.5 * quad - norm - 0.5 * x.len() as f64 * (2.0 * std::f64::consts::PI).ln()
    }

    fn buffer_with(points: &[f64], dim: usize) -> SeenBuffer {
        let mut buf = SeenBuffer::new(dim).unwrap();
        buf.extend(points).unwrap();
        buf
    }

    #[test]
    fn nearest_matches_brute_force() {
        let mut rng = Rng::seed_from_u64(1);
        for dim in [1, 2, 3, 4, 8] {
            for n in [1, 2, 15, 16, 17, 100, 1000, 5000] {
                let points = uniform_points(&mut rng, n, dim);
                let queries = uniform_points(&mut rng, 40, dim);
                let mut buf = buffer_with(&points, dim);
                let got = buf.nearest(&queries).unwrap();
                assert_eq!(
                    got,
                    brute_force::nearest(&points, dim, &queries),
                    "dim {dim} n {n}"
                );
            }
        }
    }

    #[test]
    fn argmax_log_prob_matches_brute_force() {
        let mut rng = Rng::seed_from_u64(2);
        for dim in [1, 2, 4, 8] {
            for n in [1, 3, 16, 33, 500, 4000] {
                let points = uniform_points(&mut rng, n, dim);
                // Means outside the cube too: skills can sit where no point is.
                let means: Vec<f64> = uniform_points(&mut rng, 32, dim)
                    .iter()
                    .map(|v| 1.5 * v)
                    .collect();
                let stds = uniform_stds(&mut rng, 32, dim);
                let mut buf = buffer_with(&points, dim);
                let got = buf.argmax_log_prob(&means, &stds, None).unwrap();
                assert_eq!(
                    got,
                    brute_force::argmax_log_prob(&points, dim, &means, &stds)
                );
            }
        }
    }

    #[test]
    fn exact_ties_go_to_the_lowest_index() {
        let mut rng = Rng::seed_from_u64(3);
        for dim in [1, 2, 4] {
            for n in [2, 50, 3000] {
                let points = grid_points(&mut rng, n, dim);
                let queries: Vec<f64> = grid_points(&mut rng, 30, dim)
                    .iter()
                    .map(|v| v - 0.5)
                    .collect();
                let stds: Vec<f64> = (0..30 * dim)
                    .map(|i| if i % 3 == 0 { 0.5 } else { 1.0 })
                    .collect();
                let mut buf = buffer_with(&points, dim);
                assert_eq!(
                    buf.nearest(&queries).unwrap(),
                    brute_force::nearest(&points, dim, &queries)
                );
                assert_eq!(
                    buf.argmax_log_prob(&queries, &stds, None).unwrap(),
                    brute_force::argmax_log_prob(&points, dim, &queries, &stds)
                );
            }
        }
    }

    #[test]
    fn heavily_duplicated_points_build_a_balanced_exact_tree() {
        // 99% of the points are one value: the sampled median is useless, the exact fallback must
        // keep the tree shallow (a degenerate tree would overflow the stack here).
        let mut rng = Rng::seed_from_u64(10);
        let dim = 2;
        let points: Vec<f64> = (0..50_000 * dim)
            .map(|_| {
                if rng.below(100) == 0 {
                    rng.uniform()
                } else {
                    0.5
                }
            })
            .collect();
        let queries = uniform_points(&mut rng, 50, dim);
        let stds = uniform_stds(&mut rng, 50, dim);
        let mut buf = buffer_with(&points, dim);
        assert_eq!(
            buf.nearest(&queries).unwrap(),
            brute_force::nearest(&points, dim, &queries)
        );
        assert_eq!(
            buf.argmax_log_prob(&queries, &stds, None).unwrap(),
            brute_force::argmax_log_prob(&points, dim, &queries, &stds)
        );
    }

    #[test]
    fn all_identical_points_return_index_zero() {
        let mut buf = buffer_with(&[0.25; 2 * 500], 2);
        let (idx, dist) = buf.nearest(&[0.25, 0.25, 1.0, 0.25]).unwrap();
        assert_eq!(idx, vec![0, 0]);
        assert_eq!(dist, vec![0.0, 0.75]);
    }

    #[test]
    fn max_log_prob_is_the_density_at_the_argmax() {
        let mut rng = Rng::seed_from_u64(4);
        let dim = 4;
        let points = uniform_points(&mut rng, 700, dim);
        let means = uniform_points(&mut rng, 16, dim);
        let stds = uniform_stds(&mut rng, 16, dim);
        let mut buf = buffer_with(&points, dim);
        let idx = buf.argmax_log_prob(&means, &stds, None).unwrap();
        let val = buf.max_log_prob(&means, &stds, None).unwrap();
        for q in 0..16 {
            let m = &means[q * dim..(q + 1) * dim];
            let s = &stds[q * dim..(q + 1) * dim];
            let expected = (0..700)
                .map(|i| log_prob(&points[i * dim..(i + 1) * dim], m, s))
                .fold(f64::NEG_INFINITY, f64::max);
            let at_idx = log_prob(&points[idx[q] * dim..(idx[q] + 1) * dim], m, s);
            assert!((val[q] - expected).abs() <= 1e-12 * expected.abs().max(1.0));
            assert!((at_idx - expected).abs() <= 1e-12 * expected.abs().max(1.0));
        }
    }

    #[test]
    fn chunked_maxima_match_per_chunk_brute_force() {
        let mut rng = Rng::seed_from_u64(5);
        for dim in [2, 4] {
            // Chunk sizes on both sides of the brute-force threshold, with remainders.
            for (n, k) in [
                (1, 1),
                (7, 7),
                (96, 16),
                (100, 16),
                (1000, 16),
                (2000, 16),
                (5003, 3),
            ] {
                let points = uniform_points(&mut rng, n, dim);
                let means = uniform_points(&mut rng, 10, dim);
                let stds = uniform_stds(&mut rng, 10, dim);
                let mut buf = buffer_with(&points, dim);
                let got = buf.argmax_log_prob(&means, &stds, Some(k)).unwrap();
                let values = buf.max_log_prob(&means, &stds, Some(k)).unwrap();
                assert_eq!(got.len(), 10 * k);
                let len = n / k;
                for q in 0..10 {
                    let m = &means[q * dim..(q + 1) * dim];
                    let s = &stds[q * dim..(q + 1) * dim];
                    for c in 0..k {
                        let rows = &points[c * len * dim..(c + 1) * len * dim];
                        let local = brute_force::argmax_log_prob(rows, dim, m, s)[0];
                        assert_eq!(got[q * k + c], c * len + local, "n {n} k {k}");
                        let g = got[q * k + c];
                        let expected = log_prob(&points[g * dim..(g + 1) * dim], m, s);
                        assert!((values[q * k + c] - expected).abs() <= 1e-12 * expected.abs());
                    }
                }
            }
        }
    }

    #[test]
    fn chunk_cache_follows_extend_and_k() {
        let mut rng = Rng::seed_from_u64(6);
        let dim = 2;
        let mut points = uniform_points(&mut rng, 400, dim);
        let means = uniform_points(&mut rng, 5, dim);
        let stds = uniform_stds(&mut rng, 5, dim);
        let mut buf = buffer_with(&points, dim);
        let a = buf.argmax_log_prob(&means, &stds, Some(4)).unwrap();
        let b = buf.argmax_log_prob(&means, &stds, Some(5)).unwrap();
        assert_eq!(a.len(), 20);
        assert_eq!(b.len(), 25);
        let extra = uniform_points(&mut rng, 400, dim);
        buf.extend(&extra).unwrap();
        points.extend_from_slice(&extra);
        let c = buf.argmax_log_prob(&means, &stds, Some(4)).unwrap();
        assert_eq!(
            c,
            buffer_with(&points, dim)
                .argmax_log_prob(&means, &stds, Some(4))
                .unwrap()
        );
        assert!(c
            .iter()
            .skip(2)
            .step_by(4)
            .all(|&i| (400..600).contains(&i)));
    }

    #[test]
    fn extend_after_query_and_clear_rebuild_the_index() {
        let mut rng = Rng::seed_from_u64(7);
        let dim = 3;
        let first = uniform_points(&mut rng, 300, dim);
        let queries = uniform_points(&mut rng, 20, dim);
        let mut buf = buffer_with(&first, dim);
        buf.nearest(&queries).unwrap();
        // Put a point exactly on every query: after extend each query must find its own.
        buf.extend(&queries).unwrap();
        let (idx, dist) = buf.nearest(&queries).unwrap();
        assert_eq!(idx, (300..320).collect::<Vec<_>>());
        assert!(dist.iter().all(|&d| d == 0.0));
        buf.extend(&[]).unwrap();
        assert_eq!(buf.len(), 320);
        buf.clear();
        assert!(buf.is_empty());
        assert!(buf.nearest(&queries).is_err());
        buf.extend(&first[..3 * dim]).unwrap();
        let (idx, _) = buf.nearest(&queries).unwrap();
        assert!(idx.iter().all(|&i| i < 3));
        assert_eq!(buf.points(), &first[..3 * dim]);
    }

    #[test]
    fn many_queries_take_the_parallel_path_and_agree() {
        let mut rng = Rng::seed_from_u64(8);
        let dim = 2;
        let points = uniform_points(&mut rng, 2000, dim);
        let m = PARALLEL_MIN_QUERIES + 7;
        let queries = uniform_points(&mut rng, m, dim);
        let stds = uniform_stds(&mut rng, m, dim);
        let mut buf = buffer_with(&points, dim);
        assert_eq!(
            buf.nearest(&queries).unwrap(),
            brute_force::nearest(&points, dim, &queries)
        );
        assert_eq!(
            buf.argmax_log_prob(&queries, &stds, None).unwrap(),
            brute_force::argmax_log_prob(&points, dim, &queries, &stds)
        );
    }

    #[test]
    fn no_queries_give_empty_results() {
        let mut buf = buffer_with(&[0.0, 1.0], 2);
        assert_eq!(buf.nearest(&[]).unwrap(), (vec![], vec![]));
        assert!(buf.max_log_prob(&[], &[], Some(1)).unwrap().is_empty());
    }

    #[test]
    fn bad_input_is_an_error_naming_the_argument() {
        assert!(SeenBuffer::new(0).unwrap_err().message().contains("dim"));
        let mut buf = SeenBuffer::new(2).unwrap();
        assert!(buf
            .extend(&[1.0, 2.0, 3.0])
            .unwrap_err()
            .message()
            .contains("points"));
        assert!(buf
            .extend(&[1.0, f64::NAN])
            .unwrap_err()
            .message()
            .contains("points"));
        assert!(buf
            .nearest(&[0.0, 0.0])
            .unwrap_err()
            .message()
            .contains("empty"));
        assert!(buf
            .argmax_log_prob(&[0.0, 0.0], &[1.0, 1.0], Some(1))
            .unwrap_err()
            .message()
            .contains("empty"));
        buf.extend(&[0.0, 0.0, 1.0, 1.0, 2.0, 2.0]).unwrap();
        let m = [0.0, 0.0];
        let err = |r: CoreResult<Vec<usize>>| r.unwrap_err().message().to_string();
        assert!(buf
            .nearest(&[0.0])
            .unwrap_err()
            .message()
            .contains("queries"));
        assert!(buf
            .nearest(&[f64::INFINITY, 0.0])
            .unwrap_err()
            .message()
            .contains("queries"));
        assert!(err(buf.argmax_log_prob(&[0.0], &[1.0], None)).contains("means"));
        assert!(err(buf.argmax_log_prob(&m, &[1.0], None)).contains("stds"));
        assert!(err(buf.argmax_log_prob(&m, &[1.0, 0.0], None)).contains("stds"));
        assert!(err(buf.argmax_log_prob(&m, &[1.0, -1.0], None)).contains("stds"));
        assert!(err(buf.argmax_log_prob(&m, &[1.0, f64::NAN], None)).contains("stds"));
        assert!(err(buf.argmax_log_prob(&m, &[1.0, 1.0], Some(0))).contains("chunks"));
        assert!(err(buf.argmax_log_prob(&m, &[1.0, 1.0], Some(4))).contains("chunks"));
        assert_eq!(
            buf.argmax_log_prob(&m, &[1.0, 1.0], Some(3)).unwrap(),
            vec![0, 1, 2]
        );
    }
}
