//! The skill-generator population P_z of RSD (docs/reference.md §7.2–7.4, §7.7).
//!
//! Each member is a diagonal Gaussian `Normal(m_j, diag(σ_j²))` where `m_j = tanh μ_j` is the mean of a
//! trained generator and `σ_j` its (pre-tanh) scale — the authors evaluate the window with plain Normals,
//! not TanhNormals. Members carry stable integer ids (monotonic, never reused) so callers can attach
//! regrets, ages or plots to a member across insertions and removals.
//!
//! The mixture weights are uniform after every insertion or removal — that is the authors' `p_win`
//! (RSD.py:383) — and are replaced every epoch by the greedy weights of docs/reference.md §7.4 through
//! [`Population::set_weights_from_scores`], which floors them at `min_weight_factor / max_size`.

use rayon::prelude::*;

use crate::error::CoreResult;
use crate::rng::Rng;
use crate::{core_err, format_err};

const HALF_LN_TAU: f64 = 0.918_938_533_204_672_8; // 0.5 * ln(2π)

/// Below this many points `log_prob` runs on the calling thread. Measured on the shared 2-core
/// machine (K = 20, d = 2, load ≈ 3.5; min / median over repeats, serial ÷ rayon): N = 1024 gave
/// 1.30× / 0.97× (no gain in the typical case), N = 4096 gave 1.45× / 1.47×.
const PARALLEL_MIN_POINTS: usize = 4096;

#[derive(Clone, Debug, PartialEq)]
pub struct Population {
    dim: usize,
    max_size: usize,
    dedup_threshold: f64,
    min_weight_factor: f64,
    /// Row-major `[K, dim]`.
    means: Vec<f64>,
    /// Row-major `[K, dim]`, every entry finite and > 0.
    stds: Vec<f64>,
    /// Row-major `[K, dim]`: the mean of the generator each member came from, before its squashing
    /// (RSD's members come from TanhNormal generators, whose component mean is `tanh` of this). The
    /// population owns it so that a member's add, removal and checkpoint keep both together.
    generator_means: Vec<f64>,
    /// `[K]`, non-negative, summing to 1.
    weights: Vec<f64>,
    ids: Vec<u64>,
    next_id: u64,
}

/// The tag and version of a population snapshot (the checkpoint's `to_dict` form).
pub const SNAPSHOT_FORMAT: &str = "rsd.Population";
pub const SNAPSHOT_VERSION: i64 = 2;
/// The oldest snapshot version this build reads: version 1 has no `generator_means` (see
/// [`PopulationParts::generator_means`]).
pub const OLDEST_SNAPSHOT_VERSION: i64 = 1;
/// The keys of a snapshot: the tag, the version and one per field of [`PopulationParts`].
pub const SNAPSHOT_KEYS: [&str; 12] = [
    "format",
    "version",
    "dim",
    "max_size",
    "dedup_threshold",
    "min_weight_factor",
    "means",
    "stds",
    "generator_means",
    "weights",
    "ids",
    "next_id",
];

/// `Ok` when a snapshot's tag and version are ones this build reads.
pub fn check_snapshot_header(format: &str, version: i64) -> CoreResult<()> {
    if format != SNAPSHOT_FORMAT {
        return format_err!("format: expected '{SNAPSHOT_FORMAT}', got '{format}'");
    }
    if !(OLDEST_SNAPSHOT_VERSION..=SNAPSHOT_VERSION).contains(&version) {
        return format_err!(
            "version: this build reads versions {OLDEST_SNAPSHOT_VERSION} to {SNAPSHOT_VERSION}, got {version}"
        );
    }
    Ok(())
}

/// Everything a checkpoint needs to rebuild a [`Population`]; [`Population::from_parts`] validates it.
#[derive(Clone, Debug, PartialEq)]
pub struct PopulationParts {
    pub dim: usize,
    pub max_size: usize,
    pub dedup_threshold: f64,
    pub min_weight_factor: f64,
    pub means: Vec<f64>,
    pub stds: Vec<f64>,
    /// `None` (a version-1 snapshot, which did not hold them): each member's generator mean is its
    /// component mean, as for a member added without one.
    pub generator_means: Option<Vec<f64>>,
    pub weights: Vec<f64>,
    pub ids: Vec<u64>,
    pub next_id: u64,
}

/// Per-component constants of the diagonal-Gaussian log-density, computed once per batch call.
struct Kernel {
    dim: usize,
    means: Vec<f64>,
    inv_stds: Vec<f64>,
    /// `-Σ_i ln σ_ji − d/2 · ln 2π` per component.
    log_norms: Vec<f64>,
    /// `ln w_j` per component (`-inf` for zero weight).
    log_weights: Vec<f64>,
}

impl Kernel {
    fn new(pop: &Population) -> Self {
        let d = pop.dim;
        let inv_stds = pop.stds.iter().map(|s| 1.0 / s).collect();
        let log_norms = pop
            .stds
            .chunks_exact(d)
            .map(|row| -row.iter().map(|s| s.ln()).sum::<f64>() - d as f64 * HALF_LN_TAU)
            .collect();
        let log_weights = pop.weights.iter().map(|w| w.ln()).collect();
        Kernel {
            dim: d,
            means: pop.means.clone(),
            inv_stds,
            log_norms,
            log_weights,
        }
    }

    #[inline]
    fn component(&self, j: usize, z: &[f64]) -> f64 {
        let lo = j * self.dim;
        let m = &self.means[lo..lo + self.dim];
        let inv = &self.inv_stds[lo..lo + self.dim];
        let sq: f64 = z
            .iter()
            .zip(m)
            .zip(inv)
            .map(|((&x, &mu), &iv)| {
                let u = (x - mu) * iv;
                u * u
            })
            .sum();
        self.log_norms[j] - 0.5 * sq
    }

    /// `log Σ_j w_j N_j(z)` by logsumexp, so points far from every component stay finite.
    fn mixture(&self, z: &[f64]) -> f64 {
        let k = self.log_norms.len();
        let mut terms = [0.0f64; 32];
        let mut heap;
        let terms: &mut [f64] = if k <= terms.len() {
            &mut terms[..k]
        } else {
            heap = vec![0.0; k];
            &mut heap
        };
        let mut max = f64::NEG_INFINITY;
        for (j, t) in terms.iter_mut().enumerate() {
            *t = self.log_weights[j] + self.component(j, z);
            if *t > max {
                max = *t;
            }
        }
        if max == f64::NEG_INFINITY {
            // Every term underflowed (or has zero weight): the density is 0 in f64.
            return f64::NEG_INFINITY;
        }
        let sum: f64 = terms.iter().map(|t| (t - max).exp()).sum();
        max + sum.ln()
    }
}

fn check_positive_size(value: usize, name: &str) -> CoreResult<()> {
    if value == 0 {
        return core_err!("{name}: must be > 0, got 0");
    }
    Ok(())
}

fn check_non_negative_finite(value: f64, name: &str) -> CoreResult<()> {
    if !value.is_finite() || value < 0.0 {
        return core_err!("{name}: must be a finite number >= 0, got {value}");
    }
    Ok(())
}

fn check_finite_slice(values: &[f64], name: &str) -> CoreResult<()> {
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return core_err!("{name}: contains NaN or inf (element {i})");
    }
    Ok(())
}

fn check_stds(stds: &[f64], name: &str) -> CoreResult<()> {
    if let Some(i) = stds.iter().position(|s| !(s.is_finite() && *s > 0.0)) {
        return core_err!(
            "{name}: every std must be finite and > 0, got {} (element {i})",
            stds[i]
        );
    }
    Ok(())
}

/// Softmax of finite scores, shifted by the maximum so no term overflows.
fn softmax(scores: &[f64]) -> Vec<f64> {
    let max = scores.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let exps: Vec<f64> = scores.iter().map(|s| (s - max).exp()).collect();
    let total: f64 = exps.iter().sum();
    exps.into_iter().map(|e| e / total).collect()
}

impl Population {
    /// An empty population of `dim`-dimensional components holding at most `max_size` members.
    pub fn new(
        dim: usize,
        max_size: usize,
        dedup_threshold: f64,
        min_weight_factor: f64,
    ) -> CoreResult<Self> {
        check_positive_size(dim, "dim")?;
        check_positive_size(max_size, "max_size")?;
        check_non_negative_finite(dedup_threshold, "dedup_threshold")?;
        check_non_negative_finite(min_weight_factor, "min_weight_factor")?;
        Ok(Population {
            dim,
            max_size,
            dedup_threshold,
            min_weight_factor,
            means: Vec::new(),
            stds: Vec::new(),
            generator_means: Vec::new(),
            weights: Vec::new(),
            ids: Vec::new(),
            next_id: 0,
        })
    }

    /// Rebuild a population from a checkpoint, checking every invariant the methods rely on.
    /// Weights are stored as given (so a round trip is exact) once they are shown to sum to 1.
    pub fn from_parts(parts: PopulationParts) -> CoreResult<Self> {
        let PopulationParts {
            dim,
            max_size,
            dedup_threshold,
            min_weight_factor,
            means,
            stds,
            generator_means,
            weights,
            ids,
            next_id,
        } = parts;
        let mut pop = Population::new(dim, max_size, dedup_threshold, min_weight_factor)?;
        let k = ids.len();
        if k > max_size {
            return core_err!("ids: {k} members exceed max_size={max_size}");
        }
        if means.len() != k * dim {
            return core_err!(
                "means: expected {k} x {dim} = {} values (one row per id), got {}",
                k * dim,
                means.len()
            );
        }
        if stds.len() != k * dim {
            return core_err!(
                "stds: expected {k} x {dim} = {} values (one row per id), got {}",
                k * dim,
                stds.len()
            );
        }
        if weights.len() != k {
            return core_err!(
                "weights: expected {k} values (one per id), got {}",
                weights.len()
            );
        }
        check_finite_slice(&means, "means")?;
        check_stds(&stds, "stds")?;
        let generator_means = generator_means.unwrap_or_else(|| means.clone());
        if generator_means.len() != k * dim {
            return core_err!(
                "generator_means: expected {k} x {dim} = {} values (one row per id), got {}",
                k * dim,
                generator_means.len()
            );
        }
        check_finite_slice(&generator_means, "generator_means")?;
        if k > 0 {
            Self::check_weights(&weights, k, "weights")?;
            let total: f64 = weights.iter().sum();
            if (total - 1.0).abs() > 1e-6 {
                return core_err!("weights: must sum to 1, got a sum of {total}");
            }
        }
        let mut sorted = ids.clone();
        sorted.sort_unstable();
        if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
            return core_err!("ids: id {} appears more than once", w[0]);
        }
        if let Some(&max_id) = sorted.last() {
            if next_id <= max_id {
                return core_err!(
                    "next_id: must be greater than every id (largest is {max_id}), got {next_id}"
                );
            }
        }
        pop.means = means;
        pop.stds = stds;
        pop.generator_means = generator_means;
        pop.weights = weights;
        pop.ids = ids;
        pop.next_id = next_id;
        Ok(pop)
    }

    /// A copy of everything [`Population::from_parts`] needs.
    pub fn to_parts(&self) -> PopulationParts {
        PopulationParts {
            dim: self.dim,
            max_size: self.max_size,
            dedup_threshold: self.dedup_threshold,
            min_weight_factor: self.min_weight_factor,
            means: self.means.clone(),
            stds: self.stds.clone(),
            generator_means: Some(self.generator_means.clone()),
            weights: self.weights.clone(),
            ids: self.ids.clone(),
            next_id: self.next_id,
        }
    }

    pub fn dim(&self) -> usize {
        self.dim
    }

    pub fn max_size(&self) -> usize {
        self.max_size
    }

    pub fn dedup_threshold(&self) -> f64 {
        self.dedup_threshold
    }

    pub fn min_weight_factor(&self) -> f64 {
        self.min_weight_factor
    }

    /// The id the next successful [`Population::add`] will return.
    pub fn next_id(&self) -> u64 {
        self.next_id
    }

    pub fn len(&self) -> usize {
        self.ids.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    pub fn is_full(&self) -> bool {
        self.ids.len() >= self.max_size
    }

    /// Row-major `[K, dim]` component means.
    pub fn means(&self) -> &[f64] {
        &self.means
    }

    /// Row-major `[K, dim]` component standard deviations.
    pub fn stds(&self) -> &[f64] {
        &self.stds
    }

    /// Row-major `[K, dim]` means of the generators the members came from (see [`Population::add`]).
    pub fn generator_means(&self) -> &[f64] {
        &self.generator_means
    }

    /// `[K]` mixture weights, summing to 1.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// `[K]` member ids in insertion order (the row order of every other accessor).
    pub fn ids(&self) -> &[u64] {
        &self.ids
    }

    /// Position of `id` in [`Population::ids`], if it is a member.
    pub fn index_of(&self, id: u64) -> Option<usize> {
        self.ids.iter().position(|&x| x == id)
    }

    fn check_vector_len(&self, values: &[f64], name: &str) -> CoreResult<()> {
        if values.len() != self.dim {
            return core_err!(
                "{name}: expected {} values (dim), got {}",
                self.dim,
                values.len()
            );
        }
        Ok(())
    }

    /// Some member whose mean lies strictly closer than `dedup_threshold` (Euclidean) to `mean`.
    fn near_duplicate(&self, mean: &[f64]) -> Option<usize> {
        self.means.chunks_exact(self.dim).position(|row| {
            let dist_sq: f64 = row.iter().zip(mean).map(|(a, b)| (a - b) * (a - b)).sum();
            // The norm itself, not its square against threshold², so the boundary `‖Δ‖ = threshold`
            // is decided as the authors' `norm(...) < 0.1` decides it.
            dist_sq.sqrt() < self.dedup_threshold
        })
    }

    fn reset_uniform_weights(&mut self) {
        let k = self.ids.len();
        self.weights = vec![1.0 / k as f64; k];
    }

    /// Insert a component unless its mean is within `dedup_threshold` of a member's (then `Ok(None)`).
    /// Weights become uniform. Errors when the population is full or the input is malformed. The
    /// member's generator mean is its component mean (see [`Population::add_from_generator`]).
    pub fn add(&mut self, mean: &[f64], std: &[f64]) -> CoreResult<Option<u64>> {
        self.add_from_generator(mean, std, mean)
    }

    /// [`Population::add`] of a component that a generator with mean `generator_mean` (before its
    /// squashing) proposed; the population keeps that mean with the member.
    pub fn add_from_generator(
        &mut self,
        mean: &[f64],
        std: &[f64],
        generator_mean: &[f64],
    ) -> CoreResult<Option<u64>> {
        self.check_vector_len(mean, "mean")?;
        self.check_vector_len(std, "std")?;
        self.check_vector_len(generator_mean, "generator_mean")?;
        check_finite_slice(mean, "mean")?;
        check_stds(std, "std")?;
        check_finite_slice(generator_mean, "generator_mean")?;
        if self.is_full() {
            return core_err!(
                "population is full (max_size={}); remove a member first",
                self.max_size
            );
        }
        if self.near_duplicate(mean).is_some() {
            return Ok(None);
        }
        let id = self.next_id;
        self.next_id += 1;
        self.means.extend_from_slice(mean);
        self.stds.extend_from_slice(std);
        self.generator_means.extend_from_slice(generator_mean);
        self.ids.push(id);
        self.reset_uniform_weights();
        Ok(Some(id))
    }

    /// Remove the member `id`; weights become uniform over the rest.
    pub fn remove(&mut self, id: u64) -> CoreResult<()> {
        let Some(idx) = self.index_of(id) else {
            return core_err!("id: no member with id {id} (members: {:?})", self.ids);
        };
        self.remove_at(idx);
        Ok(())
    }

    fn remove_at(&mut self, idx: usize) {
        let d = self.dim;
        self.means.drain(idx * d..(idx + 1) * d);
        self.stds.drain(idx * d..(idx + 1) * d);
        self.generator_means.drain(idx * d..(idx + 1) * d);
        self.ids.remove(idx);
        self.reset_uniform_weights();
    }

    fn check_scores(&self, scores: &[f64], name: &str) -> CoreResult<()> {
        if self.is_empty() {
            return core_err!("{name}: the population is empty");
        }
        if scores.len() != self.len() {
            return core_err!(
                "{name}: expected {} values (one per member, in ids() order), got {}",
                self.len(),
                scores.len()
            );
        }
        check_finite_slice(scores, name)
    }

    /// Remove and return the member with the lowest score (`scores` aligned with [`Population::ids`]);
    /// ties go to the earliest member.
    pub fn remove_lowest(&mut self, scores: &[f64]) -> CoreResult<u64> {
        self.check_scores(scores, "scores")?;
        let mut best = 0;
        for (i, &s) in scores.iter().enumerate().skip(1) {
            if s < scores[best] {
                best = i;
            }
        }
        let id = self.ids[best];
        self.remove_at(best);
        Ok(id)
    }

    /// The greedy weights of docs/reference.md §7.4: `p = softmax(scores)`, `p ← max(p, min_weight_factor / max_size)`
    /// (the configured `max_size`, as the authors), renormalised.
    pub fn set_weights_from_scores(&mut self, scores: &[f64]) -> CoreResult<()> {
        self.check_scores(scores, "scores")?;
        let floor = self.min_weight_factor / self.max_size as f64;
        let floored: Vec<f64> = softmax(scores).into_iter().map(|p| p.max(floor)).collect();
        let total: f64 = floored.iter().sum();
        self.weights = floored.into_iter().map(|p| p / total).collect();
        Ok(())
    }

    fn check_weights(weights: &[f64], k: usize, name: &str) -> CoreResult<()> {
        if weights.len() != k {
            return core_err!(
                "{name}: expected {k} values (one per member), got {}",
                weights.len()
            );
        }
        if let Some(i) = weights.iter().position(|w| !(w.is_finite() && *w >= 0.0)) {
            return core_err!(
                "{name}: every weight must be finite and >= 0, got {} (element {i})",
                weights[i]
            );
        }
        if weights.iter().sum::<f64>() <= 0.0 {
            return core_err!("{name}: weights must not all be zero");
        }
        Ok(())
    }

    /// Set the mixture weights directly (non-negative, not all zero); they are renormalised to sum 1.
    pub fn set_weights(&mut self, weights: &[f64]) -> CoreResult<()> {
        if self.is_empty() {
            return core_err!("weights: the population is empty");
        }
        Self::check_weights(weights, self.len(), "weights")?;
        // Scale by the largest weight first, so that weights near f64::MAX do not sum to infinity.
        let largest = weights.iter().cloned().fold(0.0, f64::max);
        let scaled: Vec<f64> = weights.iter().map(|w| w / largest).collect();
        let total: f64 = scaled.iter().sum();
        self.weights = scaled.into_iter().map(|w| w / total).collect();
        Ok(())
    }

    fn check_points(&self, z: &[f64], name: &str) -> CoreResult<usize> {
        if self.is_empty() {
            return core_err!("{name}: cannot evaluate the density of an empty population");
        }
        if z.len() % self.dim != 0 {
            return core_err!(
                "{name}: expected a row-major [N, {}] buffer, got {} values",
                self.dim,
                z.len()
            );
        }
        check_finite_slice(z, name)?;
        Ok(z.len() / self.dim)
    }

    /// `log p(z)` of the weighted mixture for row-major points `z` `[N, dim]` → `[N]`.
    pub fn log_prob(&self, z: &[f64]) -> CoreResult<Vec<f64>> {
        let n = self.check_points(z, "z")?;
        let kernel = Kernel::new(self);
        if n >= PARALLEL_MIN_POINTS {
            Ok(z.par_chunks_exact(self.dim)
                .map(|row| kernel.mixture(row))
                .collect())
        } else {
            Ok(z.chunks_exact(self.dim)
                .map(|row| kernel.mixture(row))
                .collect())
        }
    }

    /// `log p(z)` computed on the calling thread only (benchmark baseline for [`Population::log_prob`]).
    pub fn log_prob_serial(&self, z: &[f64]) -> CoreResult<Vec<f64>> {
        self.check_points(z, "z")?;
        let kernel = Kernel::new(self);
        Ok(z.chunks_exact(self.dim)
            .map(|row| kernel.mixture(row))
            .collect())
    }

    /// `log p(z)` always split over the rayon pool (benchmark comparison for [`Population::log_prob`]).
    pub fn log_prob_parallel(&self, z: &[f64]) -> CoreResult<Vec<f64>> {
        self.check_points(z, "z")?;
        let kernel = Kernel::new(self);
        Ok(z.par_chunks_exact(self.dim)
            .map(|row| kernel.mixture(row))
            .collect())
    }

    /// Unweighted component log-densities `log N_j(z_i)`, row-major `[N, K]`.
    pub fn component_log_prob(&self, z: &[f64]) -> CoreResult<Vec<f64>> {
        let n = self.check_points(z, "z")?;
        let kernel = Kernel::new(self);
        let k = self.len();
        let mut out = Vec::with_capacity(n * k);
        for row in z.chunks_exact(self.dim) {
            out.extend((0..k).map(|j| kernel.component(j, row)));
        }
        Ok(out)
    }

    /// Draw `n` points from the mixture; returns row-major `[n, dim]` points and the component index
    /// (position in [`Population::ids`]) each came from. `clamp = Some((lo, hi))` clips every coordinate,
    /// as the authors do with `(-1, 1)` before handing skills to the policy.
    pub fn sample_with_components(
        &self,
        n: usize,
        seed: u64,
        clamp: Option<(f64, f64)>,
    ) -> CoreResult<(Vec<f64>, Vec<usize>)> {
        if self.is_empty() {
            return core_err!("population is empty: add a member before sampling");
        }
        if let Some((lo, hi)) = clamp {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return core_err!(
                    "clamp: expected finite (low, high) with low <= high, got ({lo}, {hi})"
                );
            }
        }
        let d = self.dim;
        let cdf: Vec<f64> = self
            .weights
            .iter()
            .scan(0.0, |acc, w| {
                *acc += w;
                Some(*acc)
            })
            .collect();
        let total = cdf[cdf.len() - 1];
        // Rounding can leave `u` at `total`; then take the last member that has any weight.
        let last_positive = self.weights.iter().rposition(|&w| w > 0.0).unwrap_or(0);
        let mut rng = Rng::seed_from_u64(seed);
        let mut points: Vec<f64> = Vec::new();
        let mut components: Vec<usize> = Vec::new();
        // A huge `n` from user input must become an error, not a capacity-overflow panic or an abort.
        let reserved = n
            .checked_mul(d)
            .is_some_and(|len| points.try_reserve_exact(len).is_ok())
            && components.try_reserve_exact(n).is_ok();
        if !reserved {
            return core_err!("n: cannot allocate {n} samples of dimension {d}");
        }
        for _ in 0..n {
            let u = rng.uniform() * total;
            let j = cdf.partition_point(|&c| c <= u).min(last_positive);
            components.push(j);
            let m = &self.means[j * d..(j + 1) * d];
            let s = &self.stds[j * d..(j + 1) * d];
            for (&mu, &sigma) in m.iter().zip(s) {
                let x = mu + sigma * rng.normal();
                points.push(match clamp {
                    Some((lo, hi)) => x.clamp(lo, hi),
                    None => x,
                });
            }
        }
        Ok((points, components))
    }

    /// Draw `n` points from the mixture, row-major `[n, dim]` (see [`Population::sample_with_components`]).
    pub fn sample(&self, n: usize, seed: u64, clamp: Option<(f64, f64)>) -> CoreResult<Vec<f64>> {
        Ok(self.sample_with_components(n, seed, clamp)?.0)
    }

    /// Monte-Carlo entropy `−mean log p(z)`, `z ~ p` unclamped (the paper's "entropy of P_z"; the
    /// authors' code does not compute it, docs/reference.md §7.7).
    pub fn entropy(&self, n_samples: usize, seed: u64) -> CoreResult<f64> {
        if self.is_empty() {
            return core_err!("population is empty: the entropy needs at least one member");
        }
        check_positive_size(n_samples, "n_samples")?;
        let z = self.sample(n_samples, seed, None)?;
        let lp = self.log_prob(&z)?;
        Ok(-lp.iter().sum::<f64>() / n_samples as f64)
    }

    /// [`Population::entropy`] of the mixture with equal weights, leaving this population's weights as they
    /// are (a read-only query: the weights a later draw uses are never changed by measuring).
    pub fn uniform_entropy(&self, n_samples: usize, seed: u64) -> CoreResult<f64> {
        if self.is_empty() {
            return core_err!("population is empty: the entropy needs at least one member");
        }
        let mut uniform = self.clone();
        uniform.set_weights(&vec![1.0; self.len()])?;
        uniform.entropy(n_samples, seed)
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn snapshot_header_accepts_only_this_format_and_version() {
        assert!(
            super::check_snapshot_header(super::SNAPSHOT_FORMAT, super::SNAPSHOT_VERSION).is_ok()
        );
        let wrong_tag = super::check_snapshot_header("rsd.TransitionBuffer", 1).unwrap_err();
        assert!(wrong_tag
            .to_string()
            .contains("format: expected 'rsd.Population'"));
        assert!(super::check_snapshot_header(super::SNAPSHOT_FORMAT, 1).is_ok());
        let newer = super::check_snapshot_header(super::SNAPSHOT_FORMAT, 3).unwrap_err();
        assert!(newer.to_string().contains("reads versions 1 to 2, got 3"));
        assert!(super::check_snapshot_header(super::SNAPSHOT_FORMAT, 0).is_err());
    }

    use super::*;

    fn pop2() -> Population {
        Population::new(2, 5, 0.1, 0.1).unwrap()
    }

    fn direct_log_normal(z: &[f64], m: &[f64], s: &[f64]) -> f64 {
        z.iter()
            .zip(m)
            .zip(s)
            .map(|((x, mu), sd)| {
                let u = (x - mu) / sd;
                -0.5 * u * u - sd.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln()
            })
            .sum()
    }

    #[test]
    fn new_rejects_bad_configuration() {
        assert!(Population::new(0, 5, 0.1, 0.1)
            .unwrap_err()
            .message()
            .contains("dim"));
        assert!(Population::new(2, 0, 0.1, 0.1)
            .unwrap_err()
            .message()
            .contains("max_size"));
        let e = Population::new(2, 5, -0.1, 0.1).unwrap_err();
        assert!(e.message().contains("dedup_threshold"), "{e}");
        let e = Population::new(2, 5, 0.1, f64::NAN).unwrap_err();
        assert!(e.message().contains("min_weight_factor"), "{e}");
    }

    #[test]
    fn add_assigns_monotonic_ids_and_uniform_weights() {
        let mut p = pop2();
        assert_eq!(p.add(&[0.0, 0.0], &[0.3, 0.3]).unwrap(), Some(0));
        assert_eq!(p.add(&[0.5, 0.0], &[0.3, 0.2]).unwrap(), Some(1));
        p.set_weights(&[3.0, 1.0]).unwrap();
        assert_eq!(p.weights(), &[0.75, 0.25]);
        assert_eq!(p.add(&[0.0, 0.5], &[0.1, 0.2]).unwrap(), Some(2));
        assert_eq!(p.weights(), &[1.0 / 3.0; 3]);
        p.remove(1).unwrap();
        assert_eq!(p.ids(), &[0, 2]);
        assert_eq!(p.means(), &[0.0, 0.0, 0.0, 0.5]);
        assert_eq!(p.stds(), &[0.3, 0.3, 0.1, 0.2]);
        assert_eq!(p.weights(), &[0.5, 0.5]);
        // Ids are never reused.
        assert_eq!(p.add(&[0.5, 0.5], &[0.3, 0.3]).unwrap(), Some(3));
    }

    #[test]
    fn dedup_is_strict_euclidean_below_threshold() {
        let mut p = pop2();
        p.add(&[0.0, 0.0], &[0.3, 0.3]).unwrap();
        // ‖(0.06, 0.079)‖ ≈ 0.0991 < 0.1 although neither coordinate alone is close to 0.1.
        assert_eq!(p.add(&[0.06, 0.079], &[0.3, 0.3]).unwrap(), None);
        assert_eq!(p.add(&[0.0999, 0.0], &[0.3, 0.3]).unwrap(), None);
        assert_eq!(p.len(), 1);
        // Exactly at the threshold is not a duplicate (strict `<`).
        assert_eq!(p.add(&[0.1, 0.0], &[0.3, 0.3]).unwrap(), Some(1));
        assert_eq!(p.add(&[-0.1001, 0.0], &[0.3, 0.3]).unwrap(), Some(2));
    }

    #[test]
    fn add_rejects_full_and_malformed() {
        let mut p = Population::new(1, 2, 0.1, 0.1).unwrap();
        p.add(&[0.0], &[0.3]).unwrap();
        p.add(&[0.5], &[0.3]).unwrap();
        let e = p.add(&[0.9], &[0.3]).unwrap_err();
        assert_eq!(
            e.message(),
            "population is full (max_size=2); remove a member first"
        );
        let mut p = pop2();
        assert!(p
            .add(&[0.0], &[0.3, 0.3])
            .unwrap_err()
            .message()
            .contains("mean"));
        assert!(p
            .add(&[0.0, 0.0], &[0.3])
            .unwrap_err()
            .message()
            .contains("std"));
        assert!(p
            .add(&[f64::NAN, 0.0], &[0.3, 0.3])
            .unwrap_err()
            .message()
            .contains("mean"));
        assert!(p
            .add(&[0.0, 0.0], &[0.3, 0.0])
            .unwrap_err()
            .message()
            .contains("std"));
        assert!(p
            .add(&[0.0, 0.0], &[0.3, -1.0])
            .unwrap_err()
            .message()
            .contains("std"));
        assert!(p
            .add(&[0.0, 0.0], &[f64::INFINITY, 0.3])
            .unwrap_err()
            .message()
            .contains("std"));
        assert!(p.is_empty());
    }

    #[test]
    fn remove_unknown_id_is_an_error() {
        let mut p = pop2();
        p.add(&[0.0, 0.0], &[0.3, 0.3]).unwrap();
        assert!(p.remove(7).unwrap_err().message().contains("id"));
        assert_eq!(p.len(), 1);
    }

    #[test]
    fn remove_lowest_takes_the_minimum_and_breaks_ties_early() {
        let mut p = pop2();
        for x in [0.0, 0.2, 0.4, 0.6] {
            p.add(&[x, 0.0], &[0.3, 0.3]).unwrap();
        }
        assert_eq!(p.remove_lowest(&[1.0, -2.0, 5.0, -2.0]).unwrap(), 1);
        assert_eq!(p.ids(), &[0, 2, 3]);
        assert_eq!(p.remove_lowest(&[0.5, 0.5, 0.5]).unwrap(), 0);
        assert_eq!(p.ids(), &[2, 3]);
        assert!(p
            .remove_lowest(&[1.0])
            .unwrap_err()
            .message()
            .contains("scores"));
        assert!(p
            .remove_lowest(&[1.0, f64::NAN])
            .unwrap_err()
            .message()
            .contains("scores"));
        let mut empty = pop2();
        assert!(empty
            .remove_lowest(&[])
            .unwrap_err()
            .message()
            .contains("empty"));
    }

    #[test]
    fn weights_from_scores_apply_the_floor_of_the_configured_max_size() {
        // max_size 20, 3 members: floor = 0.1 / 20 = 0.005, not 0.1 / 3.
        let mut p = Population::new(1, 20, 0.1, 0.1).unwrap();
        for x in [0.0, 0.5, -0.5] {
            p.add(&[x], &[0.3]).unwrap();
        }
        p.set_weights_from_scores(&[0.0, -800.0, -900.0]).unwrap();
        // softmax ≈ (1, e^-800, e^-900): the last two get exactly the floor before renormalising.
        let total = 1.0 + 2.0 * 0.005;
        let expected = [1.0 / total, 0.005 / total, 0.005 / total];
        for (w, e) in p.weights().iter().zip(expected) {
            assert!((w - e).abs() < 1e-15, "{w} vs {e}");
        }
        // Huge scores do not overflow.
        p.set_weights_from_scores(&[1e308, 1e308, -1e308]).unwrap();
        let w = p.weights();
        assert!((w[0] - w[1]).abs() < 1e-15 && w.iter().all(|x| x.is_finite()));
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        // Moderate scores: compare with the formula.
        p.set_weights_from_scores(&[1.0, 2.0, 0.5]).unwrap();
        let e: Vec<f64> = [1.0f64, 2.0, 0.5].iter().map(|s| s.exp()).collect();
        let s: f64 = e.iter().sum();
        let floored: Vec<f64> = e.iter().map(|x| (x / s).max(0.005)).collect();
        let t: f64 = floored.iter().sum();
        for (w, f) in p.weights().iter().zip(&floored) {
            assert!((w - f / t).abs() < 1e-15);
        }
    }

    #[test]
    fn set_weights_validates_and_renormalises() {
        let mut p = pop2();
        assert!(p
            .set_weights(&[1.0])
            .unwrap_err()
            .message()
            .contains("empty"));
        p.add(&[0.0, 0.0], &[0.3, 0.3]).unwrap();
        p.add(&[0.5, 0.0], &[0.3, 0.3]).unwrap();
        assert!(p.set_weights(&[1.0]).is_err());
        assert!(p.set_weights(&[1.0, -0.1]).is_err());
        assert!(p.set_weights(&[0.0, 0.0]).is_err());
        p.set_weights(&[0.0, 2.0]).unwrap();
        assert_eq!(p.weights(), &[0.0, 1.0]);
        // A zero-weight component contributes nothing, and is never sampled.
        let lp = p.log_prob(&[0.0, 0.0]).unwrap()[0];
        let direct = direct_log_normal(&[0.0, 0.0], &[0.5, 0.0], &[0.3, 0.3]);
        assert!((lp - direct).abs() < 1e-12);
        let (_, comps) = p.sample_with_components(500, 1, None).unwrap();
        assert!(comps.iter().all(|&c| c == 1));
    }

    #[test]
    fn log_prob_matches_the_direct_formula() {
        let mut p = Population::new(3, 10, 0.1, 0.1).unwrap();
        let comps = [
            ([0.1, -0.2, 0.3], [0.3, 0.2, 0.4]),
            ([0.7, 0.5, -0.6], [0.1, 0.5, 0.3]),
            ([-0.5, 0.0, 0.9], [0.25, 0.25, 0.15]),
        ];
        for (m, s) in &comps {
            p.add(m, s).unwrap();
        }
        p.set_weights(&[0.2, 0.5, 0.3]).unwrap();
        let z = [0.0, 0.0, 0.0, 0.7, 0.4, -0.5, 1.0, -1.0, 0.2];
        let lp = p.log_prob(&z).unwrap();
        let clp = p.component_log_prob(&z).unwrap();
        for (i, row) in z.chunks(3).enumerate() {
            let direct: Vec<f64> = comps
                .iter()
                .map(|(m, s)| direct_log_normal(row, m, s))
                .collect();
            let mix: f64 = direct
                .iter()
                .zip(p.weights())
                .map(|(l, w)| w * l.exp())
                .sum::<f64>()
                .ln();
            assert!((lp[i] - mix).abs() < 1e-12, "{} vs {mix}", lp[i]);
            for j in 0..3 {
                assert!((clp[i * 3 + j] - direct[j]).abs() < 1e-12);
            }
        }
        // Serial, parallel and the dispatched version agree exactly.
        let many: Vec<f64> = (0..3000)
            .map(|i| ((i * 37) % 101) as f64 / 50.0 - 1.0)
            .collect();
        let a = p.log_prob(&many).unwrap();
        assert_eq!(a, p.log_prob_serial(&many).unwrap());
        assert_eq!(a, p.log_prob_parallel(&many).unwrap());
    }

    #[test]
    fn log_prob_is_stable_far_from_every_component() {
        let mut p = Population::new(1, 10, 0.1, 0.1).unwrap();
        p.add(&[0.0], &[0.1]).unwrap();
        p.add(&[1.0], &[0.1]).unwrap();
        let lp = p.log_prob(&[100.0]).unwrap()[0];
        // Dominated by the component at 1: log(0.5) + log N(100; 1, 0.1).
        let expected = 0.5f64.ln() + direct_log_normal(&[100.0], &[1.0], &[0.1]);
        assert!(lp.is_finite());
        assert!((lp - expected).abs() < 1e-9 * expected.abs());
    }

    #[test]
    fn density_calls_reject_empty_and_malformed_input() {
        let p = pop2();
        assert!(p
            .log_prob(&[0.0, 0.0])
            .unwrap_err()
            .message()
            .contains("empty"));
        assert!(p
            .component_log_prob(&[0.0, 0.0])
            .unwrap_err()
            .message()
            .contains("empty"));
        assert!(p
            .sample(3, 0, None)
            .unwrap_err()
            .message()
            .contains("empty"));
        assert!(p.entropy(3, 0).unwrap_err().message().contains("empty"));
        let mut p = pop2();
        p.add(&[0.0, 0.0], &[0.3, 0.3]).unwrap();
        assert!(p
            .log_prob(&[0.0, 0.0, 0.0])
            .unwrap_err()
            .message()
            .contains('z'));
        assert!(p
            .log_prob(&[0.0, f64::NAN])
            .unwrap_err()
            .message()
            .contains("NaN"));
        assert!(p.entropy(0, 0).unwrap_err().message().contains("n_samples"));
        assert!(p
            .sample(3, 0, Some((1.0, -1.0)))
            .unwrap_err()
            .message()
            .contains("clamp"));
        assert_eq!(p.log_prob(&[]).unwrap(), Vec::<f64>::new());
        assert!(p
            .sample(usize::MAX / 2, 0, None)
            .unwrap_err()
            .message()
            .contains("n:"));
    }

    #[test]
    fn sample_clamps_follows_weights_and_is_reproducible() {
        let mut p = pop2();
        p.add(&[0.9, -0.9], &[0.5, 0.5]).unwrap();
        p.add(&[-0.5, 0.5], &[0.1, 0.2]).unwrap();
        p.set_weights(&[0.25, 0.75]).unwrap();
        let n = 40_000;
        let (z, comps) = p.sample_with_components(n, 42, Some((-1.0, 1.0))).unwrap();
        assert_eq!(z.len(), 2 * n);
        assert!(z.iter().all(|x| (-1.0..=1.0).contains(x)));
        assert!(z.contains(&1.0), "the wide component must hit the clamp");
        let frac1 = comps.iter().filter(|&&c| c == 1).count() as f64 / n as f64;
        assert!((frac1 - 0.75).abs() < 0.01, "{frac1}");
        // Within-component moments of the unclamped narrow component.
        let (z, comps) = p.sample_with_components(n, 43, None).unwrap();
        let xs: Vec<(f64, f64)> = comps
            .iter()
            .enumerate()
            .filter(|(_, &c)| c == 1)
            .map(|(i, _)| (z[2 * i], z[2 * i + 1]))
            .collect();
        let m = xs.len() as f64;
        let mean0 = xs.iter().map(|x| x.0).sum::<f64>() / m;
        let mean1 = xs.iter().map(|x| x.1).sum::<f64>() / m;
        let sd1 = (xs.iter().map(|x| (x.1 - mean1).powi(2)).sum::<f64>() / m).sqrt();
        assert!((mean0 + 0.5).abs() < 0.005 && (mean1 - 0.5).abs() < 0.01);
        assert!((sd1 - 0.2).abs() < 0.005, "{sd1}");
        assert_eq!(
            p.sample(100, 7, None).unwrap(),
            p.sample(100, 7, None).unwrap()
        );
        assert_ne!(
            p.sample(100, 7, None).unwrap(),
            p.sample(100, 8, None).unwrap()
        );
        assert_eq!(
            p.sample(100, 7, None).unwrap(),
            p.sample_with_components(100, 7, None).unwrap().0
        );
    }

    #[test]
    fn uniform_entropy_leaves_the_weights_and_equals_the_entropy_under_equal_weights() {
        let mut p = pop2();
        p.add(&[0.0, 0.0], &[0.2, 0.2]).unwrap();
        p.add(&[0.8, -0.5], &[0.1, 0.3]).unwrap();
        p.set_weights(&[3.0, 1.0]).unwrap();
        let before = p.weights().to_vec();
        let measured = p.uniform_entropy(5_000, 9).unwrap();
        assert_eq!(p.weights(), &before[..]);
        let mut equal = p.clone();
        equal.set_weights(&[1.0, 1.0]).unwrap();
        assert_eq!(measured, equal.entropy(5_000, 9).unwrap());
        assert_ne!(measured, p.entropy(5_000, 9).unwrap());
        assert!(Population::new(2, 5, 0.1, 0.1)
            .unwrap()
            .uniform_entropy(10, 0)
            .is_err());
    }

    #[test]
    fn entropy_of_one_gaussian_is_close_to_the_analytic_value() {
        let mut p = Population::new(3, 4, 0.1, 0.1).unwrap();
        let s = [0.3, 0.1, 0.5];
        p.add(&[0.2, -0.4, 0.0], &s).unwrap();
        let analytic: f64 = s
            .iter()
            .map(|sd: &f64| 0.5 * (2.0 * std::f64::consts::PI * std::f64::consts::E).ln() + sd.ln())
            .sum();
        let mc = p.entropy(200_000, 5).unwrap();
        // The MC standard error is sqrt(d/2 / n) ≈ 0.0027.
        assert!((mc - analytic).abs() < 0.015, "{mc} vs {analytic}");
    }

    #[test]
    fn parts_round_trip_and_validation() {
        let mut p = pop2();
        p.add(&[0.0, 0.0], &[0.3, 0.3]).unwrap();
        p.add(&[0.5, 0.0], &[0.2, 0.3]).unwrap();
        p.add(&[0.0, 0.5], &[0.2, 0.3]).unwrap();
        p.remove(0).unwrap();
        p.set_weights_from_scores(&[0.3, -1.0]).unwrap();
        let parts = p.to_parts();
        let q = Population::from_parts(parts.clone()).unwrap();
        assert_eq!(p, q);
        let bad = |f: &dyn Fn(&mut PopulationParts), key: &str| {
            let mut b = parts.clone();
            f(&mut b);
            let e = Population::from_parts(b).unwrap_err();
            assert!(e.message().contains(key), "{e} should name {key}");
        };
        bad(&|b| b.ids = vec![1, 1], "ids");
        bad(&|b| b.next_id = 2, "next_id");
        bad(&|b| b.means.pop().map(|_| ()).unwrap_or(()), "means");
        bad(&|b| b.stds[0] = 0.0, "stds");
        bad(&|b| b.weights = vec![0.5], "weights");
        bad(&|b| b.weights = vec![0.5, 0.6], "weights");
        bad(&|b| b.weights = vec![-0.5, 1.5], "weights");
        bad(&|b| b.max_size = 1, "max_size");
        bad(&|b| b.dim = 0, "dim");
        bad(&|b| b.means[1] = f64::NAN, "means");
        bad(
            &|b| b.generator_means = Some(vec![0.0; 3]),
            "generator_means",
        );
        bad(
            &|b| b.generator_means.as_mut().unwrap()[0] = f64::INFINITY,
            "generator_means",
        );
        // A version-1 snapshot holds no generator means: each member's is its component mean.
        let old = Population::from_parts(PopulationParts {
            generator_means: None,
            ..parts.clone()
        })
        .unwrap();
        assert_eq!(old.generator_means(), old.means());
        // An empty population keeps its id counter.
        let mut e = pop2();
        e.add(&[0.0, 0.0], &[0.3, 0.3]).unwrap();
        e.remove(0).unwrap();
        let e2 = Population::from_parts(e.to_parts()).unwrap();
        assert_eq!(e2.next_id(), 1);
    }

    #[test]
    fn generator_means_travel_with_their_members() {
        let mut p = pop2();
        p.add_from_generator(&[0.0, 0.0], &[0.3, 0.3], &[0.01, 0.02])
            .unwrap();
        p.add_from_generator(&[0.5, 0.0], &[0.2, 0.3], &[0.55, 0.03])
            .unwrap();
        p.add(&[0.0, 0.5], &[0.2, 0.3]).unwrap();
        assert_eq!(p.generator_means(), &[0.01, 0.02, 0.55, 0.03, 0.0, 0.5]);
        // A near duplicate is not added, and its generator mean is not kept either.
        assert_eq!(
            p.add_from_generator(&[0.0, 0.01], &[0.3, 0.3], &[9.0, 9.0])
                .unwrap(),
            None
        );
        p.remove(0).unwrap();
        assert_eq!(p.generator_means(), &[0.55, 0.03, 0.0, 0.5]);
        p.remove_lowest(&[0.0, 1.0]).unwrap();
        assert_eq!(p.generator_means(), &[0.0, 0.5]);
        let q = Population::from_parts(p.to_parts()).unwrap();
        assert_eq!(q.generator_means(), p.generator_means());
        let e = p
            .add_from_generator(&[0.9, 0.9], &[0.3, 0.3], &[1.0])
            .unwrap_err();
        assert!(e.message().contains("generator_mean"), "{e}");
        let e = p
            .add_from_generator(&[0.9, 0.9], &[0.3, 0.3], &[1.0, f64::NAN])
            .unwrap_err();
        assert!(e.message().contains("generator_mean"), "{e}");
    }
}
