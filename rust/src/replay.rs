//! `TransitionBuffer`: the FIFO replay ring of transitions (docs/reference.md §3).
//!
//! Each slot is one contiguous f32 row holding its columns side by side:
//! `obs | next_obs | actions | skills | done | path id (two u32 words)`. Sampling reads random slots,
//! and one contiguous row costs far fewer cache and TLB misses than five scattered column reads
//! (measured: `sample(1024)` at 1M capacity, obs 29: ~160 µs with separate column arrays, see
//! README for the row layout's number). The start state `s0` of a transition is the first
//! observation of its path; it is stored once per path in a small ring of path rows (a 300-step path
//! costs one s0 row instead of 300). Paths are written whole; when the ring is full the oldest
//! transitions are overwritten first.
//!
//! Sampling draws slot indices uniformly with replacement from an owned, serialisable RNG, so a buffer
//! saved and loaded mid-run samples exactly what an uninterrupted one would.

use std::fs::{self, File};
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::Path;

use crate::error::{human_bytes, physical_memory, try_zeroed_vec, CoreError, CoreResult, Zeroable};
use crate::rng::Rng;
use crate::{core_err, format_err};

#[cfg(not(target_endian = "little"))]
compile_error!("the TransitionBuffer file format assumes a little-endian machine");

/// Shapes of one buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dims {
    pub capacity: usize,
    pub obs: usize,
    pub action: usize,
    pub skill: usize,
}

/// One path of `t` transitions, row-major columns borrowed from the caller.
pub struct PathRef<'a> {
    pub obs: &'a [f32],
    pub next_obs: &'a [f32],
    pub actions: &'a [f32],
    pub skills: &'a [f32],
    pub dones: &'a [f32],
    pub t: usize,
}

/// Destination of a gathered batch: row-major output columns of `batch` rows each.
pub struct BatchMut<'a> {
    pub obs: &'a mut [f32],
    pub next_obs: &'a mut [f32],
    pub actions: &'a mut [f32],
    pub skills: &'a mut [f32],
    pub s0: &'a mut [f32],
    pub dones: &'a mut [f32],
}

impl Dims {
    /// Offsets of the columns inside a packed row.
    fn next_obs_at(&self) -> usize {
        self.obs
    }
    fn actions_at(&self) -> usize {
        2 * self.obs
    }
    fn skills_at(&self) -> usize {
        2 * self.obs + self.action
    }
    fn done_at(&self) -> usize {
        2 * self.obs + self.action + self.skill
    }
    fn path_id_at(&self) -> usize {
        self.done_at() + 1
    }
    /// f32 words per slot: the five columns plus the path id as two u32 words.
    fn row_width(&self) -> usize {
        self.path_id_at() + 2
    }
}

pub struct TransitionBuffer {
    dims: Dims,
    /// `capacity` packed rows of `dims.row_width()` words.
    rows: Vec<f32>,
    /// Start states, row `id % path_slots` for path `id`; grows when more paths are live than rows.
    s0: Vec<f32>,
    path_slots: usize,
    len: usize,
    /// Next slot to write.
    head: usize,
    next_path_id: u64,
    rng: Rng,
}

const INITIAL_PATH_SLOTS: usize = 64;

/// A zeroed array of `n` values. Large columns ask the kernel for transparent huge pages:
/// sampling touches random rows, and with 4 KiB pages nearly every row costs a TLB miss
/// (measured: sample(1024) at 1M capacity spends most of its time in page walks without this).
fn zeroed_column<T: Zeroable>(n: usize, what: &str) -> CoreResult<Vec<T>> {
    let v = try_zeroed_vec(n, what)?;
    advise_huge_pages(&v);
    Ok(v)
}

fn advise_huge_pages<T>(v: &[T]) {
    #[cfg(target_os = "linux")]
    {
        const HUGE: usize = 2 << 20;
        let start = v.as_ptr() as usize;
        let end = start + std::mem::size_of_val(v);
        let aligned = start.div_ceil(HUGE) * HUGE;
        if end > aligned + HUGE {
            // SAFETY: the range lies inside the live allocation `v`; madvise only sets a hint and
            // failure (e.g. THP disabled) is harmless, so its result is ignored.
            unsafe {
                libc::madvise(
                    aligned as *mut libc::c_void,
                    (end - aligned) / HUGE * HUGE,
                    libc::MADV_HUGEPAGE,
                );
            }
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = v;
}

impl std::fmt::Debug for TransitionBuffer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TransitionBuffer")
            .field("dims", &self.dims)
            .field("len", &self.len)
            .field("paths_added", &self.next_path_id)
            .finish()
    }
}

impl TransitionBuffer {
    pub fn new(dims: Dims, seed: u64) -> CoreResult<Self> {
        for (name, v) in [
            ("capacity", dims.capacity),
            ("obs_dim", dims.obs),
            ("action_dim", dims.action),
            ("skill_dim", dims.skill),
        ] {
            if v == 0 {
                return core_err!("{name}: must be > 0, got 0");
            }
        }
        let cap = dims.capacity;
        let words = cap.checked_mul(dims.row_width());
        let what = format!(
            "capacity: {cap} transitions of {} bytes",
            dims.row_width() * 4
        );
        let rows = match words {
            Some(n) => zeroed_column(n, &what)?,
            None => {
                return Err(CoreError::OutOfMemory(format!(
                    "{what}: cannot allocate more bytes than an address space holds"
                )))
            }
        };
        let path_slots = INITIAL_PATH_SLOTS.min(cap);
        // Zeroed pages are mapped lazily: a 3M buffer costs memory only as it fills.
        Ok(TransitionBuffer {
            dims,
            rows,
            s0: try_zeroed_vec(path_slots * dims.obs, "s0")?,
            path_slots,
            len: 0,
            head: 0,
            next_path_id: 0,
            rng: Rng::seed_from_u64(seed),
        })
    }

    pub fn dims(&self) -> Dims {
        self.dims
    }
    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    pub fn paths_added(&self) -> u64 {
        self.next_path_id
    }
    pub fn rng_state(&self) -> [u64; 4] {
        self.rng.state()
    }
    pub fn set_rng_state(&mut self, state: [u64; 4]) -> CoreResult<()> {
        match Rng::from_state(state) {
            Some(r) => {
                self.rng = r;
                Ok(())
            }
            None => core_err!("state: the all-zero RNG state is invalid"),
        }
    }

    /// Bytes held by the columns and path rows (what `capacity` costs once full).
    pub fn nbytes(&self) -> usize {
        4 * (self.rows.len() + self.s0.len())
    }

    fn check_path(&self, p: &PathRef<'_>) -> CoreResult<()> {
        let d = self.dims;
        if p.t == 0 {
            return core_err!("obs: a path needs at least one transition, got T = 0");
        }
        for (name, col, width) in [
            ("obs", p.obs, d.obs),
            ("next_obs", p.next_obs, d.obs),
            ("actions", p.actions, d.action),
            ("skills", p.skills, d.skill),
            ("dones", p.dones, 1),
        ] {
            if col.len() != p.t * width {
                return core_err!(
                    "{name}: expected {} values (T = {} rows of {width}), got {}",
                    p.t * width,
                    p.t,
                    col.len()
                );
            }
            if let Some(i) = col.iter().position(|v| !v.is_finite()) {
                return core_err!("{name}: contains NaN or inf (row {})", i / width);
            }
        }
        if let Some(i) = p.dones.iter().position(|&v| v != 0.0 && v != 1.0) {
            return core_err!("dones: must be 0 or 1, got {} (row {i})", p.dones[i]);
        }
        Ok(())
    }

    /// Append one path. Paths longer than the capacity keep their last `capacity` transitions
    /// (what a FIFO ring would hold after writing them one by one).
    pub fn add_path(&mut self, p: &PathRef<'_>) -> CoreResult<()> {
        self.check_path(p)?;
        let d = self.dims;
        let cap = d.capacity;
        let id = self.next_path_id;
        let skip = p.t.saturating_sub(cap);
        let w = d.row_width();
        let (id_lo, id_hi) = (f32::from_bits(id as u32), f32::from_bits((id >> 32) as u32));
        for step in skip..p.t {
            let row = &mut self.rows[self.head * w..(self.head + 1) * w];
            row[..d.obs].copy_from_slice(&p.obs[step * d.obs..(step + 1) * d.obs]);
            row[d.next_obs_at()..d.actions_at()]
                .copy_from_slice(&p.next_obs[step * d.obs..(step + 1) * d.obs]);
            row[d.actions_at()..d.skills_at()]
                .copy_from_slice(&p.actions[step * d.action..(step + 1) * d.action]);
            row[d.skills_at()..d.done_at()]
                .copy_from_slice(&p.skills[step * d.skill..(step + 1) * d.skill]);
            row[d.done_at()] = p.dones[step];
            row[d.path_id_at()] = id_lo;
            row[d.path_id_at() + 1] = id_hi;
            self.head = (self.head + 1) % cap;
        }
        self.len = (self.len + (p.t - skip)).min(cap);
        self.next_path_id += 1;
        self.store_s0(id, &p.obs[..d.obs]);
        Ok(())
    }

    fn path_id(&self, slot: usize) -> u64 {
        let at = slot * self.dims.row_width() + self.dims.path_id_at();
        (self.rows[at].to_bits() as u64) | ((self.rows[at + 1].to_bits() as u64) << 32)
    }

    fn oldest_live_path(&self) -> u64 {
        let tail = (self.head + self.dims.capacity - self.len) % self.dims.capacity;
        self.path_id(tail)
    }

    fn store_s0(&mut self, id: u64, s0: &[f32]) {
        let live = (id - self.oldest_live_path() + 1) as usize;
        if live > self.path_slots {
            self.grow_path_slots(live);
        }
        let row = (id % self.path_slots as u64) as usize;
        let w = self.dims.obs;
        self.s0[row * w..(row + 1) * w].copy_from_slice(s0);
    }

    /// Re-home the live paths' s0 rows into a larger ring (ids keep their `id % slots` rule).
    fn grow_path_slots(&mut self, at_least: usize) {
        let w = self.dims.obs;
        let new_slots = (self.path_slots * 2).max(at_least).min(self.dims.capacity);
        let mut s0 = vec![0.0; new_slots * w];
        let oldest = self.oldest_live_path();
        // The newest path (next_path_id - 1) has no row yet; its caller writes it after growing.
        for id in oldest..self.next_path_id.saturating_sub(1) {
            let from = (id % self.path_slots as u64) as usize;
            let to = (id % new_slots as u64) as usize;
            s0[to * w..(to + 1) * w].copy_from_slice(&self.s0[from * w..(from + 1) * w]);
        }
        self.s0 = s0;
        self.path_slots = new_slots;
    }

    /// Slot indices drawn uniformly with replacement from the filled part of the ring.
    pub fn draw_indices(&mut self, batch: usize) -> CoreResult<Vec<usize>> {
        if self.len == 0 {
            return core_err!("cannot sample from an empty buffer: add a path first");
        }
        // The batch's own arrays (five columns and s0) plus these indices must fit in memory.
        let d = self.dims;
        let row = (3 * d.obs + d.action + d.skill + 1) * 4 + std::mem::size_of::<usize>();
        let bytes = batch.checked_mul(row);
        let limit = physical_memory().unwrap_or(isize::MAX as usize);
        if bytes.is_none_or(|b| b > limit) {
            let need = bytes.map_or_else(
                || "more bytes than an address space holds".into(),
                human_bytes,
            );
            return Err(CoreError::OutOfMemory(format!(
                "batch_size: {batch} transitions need {need}, more than this machine's memory ({})",
                human_bytes(limit)
            )));
        }
        let mut slots = try_zeroed_vec::<usize>(batch, "batch_size")?;
        let n = self.len as u64;
        for s in slots.iter_mut() {
            *s = self.rng.below(n) as usize;
        }
        Ok(slots)
    }

    /// Gather the rows at `slots` (each `< len`) into `out`. Validated by the caller via
    /// [`Self::check_slots`] or produced by [`Self::draw_indices`].
    ///
    /// Serial on purpose: splitting a 1024-row gather over two rayon threads measured slower
    /// (66-83 µs vs 42-48 µs at 1M capacity), the thread hand-off costing more than it overlaps.
    pub fn gather(&self, slots: &[usize], out: &mut BatchMut<'_>) {
        let d = self.dims;
        let w = d.row_width();
        let ps = self.path_slots as u64;
        // No software prefetch: the row loads are independent, out-of-order execution already
        // overlaps their misses, and prefetching 4-32 rows ahead measured 30 % slower.
        for (k, &slot) in slots.iter().enumerate() {
            let row = &self.rows[slot * w..(slot + 1) * w];
            out.obs[k * d.obs..(k + 1) * d.obs].copy_from_slice(&row[..d.obs]);
            out.next_obs[k * d.obs..(k + 1) * d.obs]
                .copy_from_slice(&row[d.next_obs_at()..d.actions_at()]);
            out.actions[k * d.action..(k + 1) * d.action]
                .copy_from_slice(&row[d.actions_at()..d.skills_at()]);
            out.skills[k * d.skill..(k + 1) * d.skill]
                .copy_from_slice(&row[d.skills_at()..d.done_at()]);
            out.dones[k] = row[d.done_at()];
            let id = (row[d.path_id_at()].to_bits() as u64)
                | ((row[d.path_id_at() + 1].to_bits() as u64) << 32);
            let s0_row = (id % ps) as usize;
            out.s0[k * d.obs..(k + 1) * d.obs]
                .copy_from_slice(&self.s0[s0_row * d.obs..(s0_row + 1) * d.obs]);
        }
    }

    pub fn check_slots(&self, slots: &[usize]) -> CoreResult<()> {
        match slots.iter().find(|&&s| s >= self.len) {
            Some(s) => core_err!(
                "indices: slot {s} is out of range for a buffer of {} transitions",
                self.len
            ),
            None => Ok(()),
        }
    }

    /// Logical position of slot `slot`: 0 = oldest transition in the ring.
    pub fn age_order(&self, slot: usize) -> usize {
        let cap = self.dims.capacity;
        let tail = (self.head + cap - self.len) % cap;
        (slot + cap - tail) % cap
    }

    pub fn clear(&mut self) {
        self.len = 0;
        self.head = 0;
    }
}

// ---------------------------------------------------------------------------------------------
// File format (version 1), little-endian:
//   magic "RSDTBUF\0" | u32 version | u32 reserved
//   header: capacity, obs, action, skill, len, head, next_path_id, path_slots (u64 each), rng [u64; 4]
//   sections: the packed rows of the filled slots `0..filled` (filled = len, or capacity once it
//     wrapped), then s0 (f32, path_slots rows)
//   trailer: u64 checksum over header and sections | magic "RSDTEND\0"
// Written to a temporary file in the same folder, fsynced, then renamed over the target.
// ---------------------------------------------------------------------------------------------

const MAGIC: &[u8; 8] = b"RSDTBUF\0";
const END_MAGIC: &[u8; 8] = b"RSDTEND\0";
const VERSION: u32 = 1;

/// Word-at-a-time 64-bit checksum: detects truncation and corruption, not tampering.
struct Checksum(u64);

impl Checksum {
    fn update(&mut self, bytes: &[u8]) {
        let mut h = self.0;
        let mut chunks = bytes.chunks_exact(8);
        for c in &mut chunks {
            let mut w = [0u8; 8];
            w.copy_from_slice(c);
            h = (h ^ u64::from_le_bytes(w))
                .wrapping_mul(0x0000_0100_0000_01B3)
                .rotate_left(29);
        }
        for &b in chunks.remainder() {
            h = (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01B3);
        }
        // Mix the length so that sections cannot slide into each other.
        self.0 = h ^ (bytes.len() as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    }
}

fn f32_bytes(v: &[f32]) -> &[u8] {
    // SAFETY: f32 has no padding or invalid bit patterns as bytes; the length is scaled exactly.
    unsafe { std::slice::from_raw_parts(v.as_ptr() as *const u8, std::mem::size_of_val(v)) }
}
fn f32_bytes_mut(v: &mut [f32]) -> &mut [u8] {
    // SAFETY: every byte pattern is a valid f32; the length is scaled exactly.
    unsafe { std::slice::from_raw_parts_mut(v.as_mut_ptr() as *mut u8, std::mem::size_of_val(v)) }
}
fn u64_bytes(v: &[u64]) -> &[u8] {
    // SAFETY: as above, for u64.
    unsafe { std::slice::from_raw_parts(v.as_ptr() as *const u8, std::mem::size_of_val(v)) }
}
fn u64_bytes_mut(v: &mut [u64]) -> &mut [u8] {
    // SAFETY: as above, for u64.
    unsafe { std::slice::from_raw_parts_mut(v.as_mut_ptr() as *mut u8, std::mem::size_of_val(v)) }
}

struct HashingWriter<W: Write> {
    inner: W,
    sum: Checksum,
}

impl<W: Write> HashingWriter<W> {
    fn put(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.sum.update(bytes);
        // Large sections go out in 8 MiB pieces so the checksum and the writer share the cache.
        for piece in bytes.chunks(8 << 20) {
            self.inner.write_all(piece)?;
        }
        Ok(())
    }
}

struct HashingReader<R: Read> {
    inner: R,
    sum: Checksum,
}

impl<R: Read> HashingReader<R> {
    fn take(&mut self, buf: &mut [u8], what: &str, path: &Path) -> CoreResult<()> {
        for piece in buf.chunks_mut(8 << 20) {
            self.inner.read_exact(piece).map_err(|e| {
                if e.kind() == std::io::ErrorKind::UnexpectedEof {
                    CoreError::Format(format!(
                        "{}: file is truncated (ended inside the {what} section)",
                        path.display()
                    ))
                } else {
                    CoreError::io(path.display(), &e)
                }
            })?;
        }
        self.sum.update(buf);
        Ok(())
    }
}

impl TransitionBuffer {
    fn filled(&self) -> usize {
        if self.next_path_id == 0 {
            0
        } else if self.len < self.dims.capacity && self.head == self.len {
            self.len
        } else {
            self.dims.capacity
        }
    }

    fn header_words(&self) -> [u64; 12] {
        let d = self.dims;
        let r = self.rng.state();
        [
            d.capacity as u64,
            d.obs as u64,
            d.action as u64,
            d.skill as u64,
            self.len as u64,
            self.head as u64,
            self.next_path_id,
            self.path_slots as u64,
            r[0],
            r[1],
            r[2],
            r[3],
        ]
    }

    /// Write the whole state to `path` atomically (temporary file + fsync + rename).
    pub fn save(&self, path: &Path) -> CoreResult<()> {
        let dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        let name = path
            .file_name()
            .ok_or_else(|| CoreError::Invalid(format!("path: {} names no file", path.display())))?;
        if let Ok(meta) = fs::symlink_metadata(path) {
            if !meta.is_file() {
                // Renaming over it would replace a device node, a FIFO or a link with a regular file.
                return core_err!("{}: exists and is not a regular file", path.display());
            }
        }
        let tmp = dir.join(format!(
            ".{}.tmp-{}",
            name.to_string_lossy(),
            std::process::id()
        ));
        let result = self.write_to(&tmp).and_then(|_| {
            fs::rename(&tmp, path)?;
            // Make the rename itself durable.
            if let Ok(d) = File::open(dir) {
                let _ = d.sync_all();
            }
            Ok(())
        });
        if result.is_err() {
            let _ = fs::remove_file(&tmp);
        }
        result.map_err(|e| match e {
            CoreError::Io { message, errno } => CoreError::Io {
                message: format!("{}: could not save: {message}", path.display()),
                errno,
            },
            other => other,
        })
    }

    fn write_to(&self, tmp: &Path) -> CoreResult<()> {
        let file = File::create(tmp)?;
        let mut w = HashingWriter {
            inner: BufWriter::with_capacity(1 << 20, file),
            sum: Checksum(0xCBF2_9CE4_8422_2325),
        };
        let d = self.dims;
        let n = self.filled();
        w.inner.write_all(MAGIC)?;
        // Version and the reserved word are one 8-byte section, as `load` reads them.
        let mut version = [0u8; 8];
        version[..4].copy_from_slice(&VERSION.to_le_bytes());
        w.put(&version)?;
        w.put(u64_bytes(&self.header_words()))?;
        w.put(f32_bytes(&self.rows[..n * d.row_width()]))?;
        w.put(f32_bytes(&self.s0))?;
        let sum = w.sum.0;
        w.inner.write_all(&sum.to_le_bytes())?;
        w.inner.write_all(END_MAGIC)?;
        let file = w
            .inner
            .into_inner()
            .map_err(|e| CoreError::from(e.into_error()))?;
        file.sync_all()?;
        Ok(())
    }

    /// Read a buffer written by [`Self::save`]; refuses foreign, truncated or corrupt files.
    pub fn load(path: &Path) -> CoreResult<Self> {
        let shown = path.display();
        let meta = fs::metadata(path).map_err(|e| CoreError::io(&shown, &e))?;
        if !meta.is_file() {
            // A FIFO would block the open, a device would read forever: only regular files hold buffers.
            return core_err!("{shown}: not a regular file");
        }
        let file = File::open(path).map_err(|e| CoreError::io(&shown, &e))?;
        let file_len = file.metadata()?.len();
        let mut r = HashingReader {
            inner: BufReader::with_capacity(1 << 20, file),
            sum: Checksum(0xCBF2_9CE4_8422_2325),
        };
        let mut magic = [0u8; 8];
        if r.inner.read_exact(&mut magic).is_err() || &magic != MAGIC {
            return format_err!("{shown}: not an rsd TransitionBuffer file (bad magic)");
        }
        let mut v = [0u8; 8];
        r.take(&mut v, "header", path)?;
        let version = u32::from_le_bytes([v[0], v[1], v[2], v[3]]);
        if version != VERSION {
            return format_err!(
                "{shown}: TransitionBuffer file version {version} is not supported (this build reads {VERSION})"
            );
        }
        let mut h = [0u64; 12];
        r.take(u64_bytes_mut(&mut h), "header", path)?;
        let [cap, obs, action, skill, len, head, next_path_id, path_slots, r0, r1, r2, r3] = h;
        let as_usize = |v: u64, what: &str| {
            usize::try_from(v)
                .map_err(|_| CoreError::Format(format!("{shown}: corrupt header ({what} = {v})")))
        };
        let dims = Dims {
            capacity: as_usize(cap, "capacity")?,
            obs: as_usize(obs, "obs_dim")?,
            action: as_usize(action, "action_dim")?,
            skill: as_usize(skill, "skill_dim")?,
        };
        let (len, head, path_slots) = (
            as_usize(len, "len")?,
            as_usize(head, "head")?,
            as_usize(path_slots, "path_slots")?,
        );
        let row_bytes = dims.row_width() as u64 * 4;
        let sane = dims.capacity > 0
            && dims.obs > 0
            && dims.action > 0
            && dims.skill > 0
            && len <= dims.capacity
            && head < dims.capacity
            && path_slots >= 1
            && path_slots <= dims.capacity
            && (dims.capacity as u64)
                .checked_mul(row_bytes)
                .is_some_and(|b| b <= file_len.saturating_mul(1 << 40));
        if !sane {
            return format_err!("{shown}: corrupt header (inconsistent sizes)");
        }
        let rng = Rng::from_state([r0, r1, r2, r3]).ok_or_else(|| {
            CoreError::Format(format!("{shown}: corrupt header (zero RNG state)"))
        })?;
        let mut buf = TransitionBuffer {
            dims,
            rows: Vec::new(),
            s0: Vec::new(),
            path_slots,
            len,
            head,
            next_path_id,
            rng,
        };
        let n = buf.filled();
        let w = dims.row_width();
        // The header's sizes must account for the file's length exactly. Checked before anything is
        // allocated, so the reads below are bounded by the file's own size.
        let expect = (n as u64)
            .checked_mul(row_bytes)
            .and_then(|rows| {
                rows.checked_add((path_slots as u64).checked_mul(dims.obs as u64 * 4)?)
            })
            .and_then(|data| data.checked_add(8 + 8 + 96 + 16));
        match expect {
            Some(e) if file_len < e => {
                return format_err!("{shown}: file is truncated ({file_len} bytes, expected {e})")
            }
            Some(e) if file_len > e => {
                return format_err!(
                    "{shown}: file has {} unexpected trailing bytes",
                    file_len - e
                )
            }
            Some(_) => {}
            None => return format_err!("{shown}: corrupt header (inconsistent sizes)"),
        }
        let mut rows = try_zeroed_vec::<f32>(n * w, "transitions")?;
        r.take(f32_bytes_mut(&mut rows), "transitions", path)?;
        buf.s0 = try_zeroed_vec::<f32>(path_slots * dims.obs, "s0")?;
        r.take(f32_bytes_mut(&mut buf.s0), "s0", path)?;
        let computed = r.sum.0;
        let mut trailer = [0u8; 16];
        r.inner
            .read_exact(&mut trailer)
            .map_err(|_| CoreError::Format(format!("{shown}: file is truncated (no trailer)")))?;
        let mut stored = [0u8; 8];
        stored.copy_from_slice(&trailer[..8]);
        if &trailer[8..] != END_MAGIC {
            return format_err!("{shown}: file is truncated or corrupt (bad end marker)");
        }
        if u64::from_le_bytes(stored) != computed {
            return format_err!("{shown}: checksum mismatch, the file is corrupt");
        }
        // Only now, with the header verified, allocate the buffer's full capacity.
        if rows.len() == dims.capacity * w {
            buf.rows = rows;
            advise_huge_pages(&buf.rows);
        } else {
            buf.rows = zeroed_column(dims.capacity * w, "capacity")?;
            buf.rows[..n * w].copy_from_slice(&rows);
        }
        let live_ok = (0..n).all(|slot| buf.path_id(slot) < next_path_id);
        if !live_ok {
            return format_err!("{shown}: corrupt path table");
        }
        Ok(buf)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dims(cap: usize) -> Dims {
        Dims {
            capacity: cap,
            obs: 3,
            action: 2,
            skill: 2,
        }
    }

    /// A path whose values encode (path, step) so that gathered rows can be checked.
    type Columns = (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>);

    fn path(pid: usize, t: usize) -> Columns {
        let v = |s: usize, c: usize| (pid * 1000 + s * 10 + c) as f32;
        let obs = (0..t).flat_map(|s| (0..3).map(move |c| v(s, c))).collect();
        let next = (0..t)
            .flat_map(|s| (0..3).map(move |c| v(s + 1, c)))
            .collect();
        let act = (0..t).flat_map(|s| (0..2).map(move |c| -v(s, c))).collect();
        let sk = (0..t).flat_map(|_| [pid as f32, 0.5]).collect();
        let dn = (0..t).map(|s| if s + 1 == t { 1.0 } else { 0.0 }).collect();
        (obs, next, act, sk, dn)
    }

    fn add(b: &mut TransitionBuffer, pid: usize, t: usize) {
        let (o, n, a, s, d) = path(pid, t);
        b.add_path(&PathRef {
            obs: &o,
            next_obs: &n,
            actions: &a,
            skills: &s,
            dones: &d,
            t,
        })
        .unwrap();
    }

    fn gather_all(b: &TransitionBuffer, slots: &[usize]) -> (Vec<f32>, Vec<f32>) {
        let m = slots.len();
        let (mut o, mut n, mut a, mut s, mut s0, mut d) = (
            vec![0.0; m * 3],
            vec![0.0; m * 3],
            vec![0.0; m * 2],
            vec![0.0; m * 2],
            vec![0.0; m * 3],
            vec![0.0; m],
        );
        b.gather(
            slots,
            &mut BatchMut {
                obs: &mut o,
                next_obs: &mut n,
                actions: &mut a,
                skills: &mut s,
                s0: &mut s0,
                dones: &mut d,
            },
        );
        (o, s0)
    }

    #[test]
    fn fifo_overwrites_oldest_and_keeps_s0() {
        let mut b = TransitionBuffer::new(dims(10), 1).unwrap();
        add(&mut b, 1, 4);
        add(&mut b, 2, 4);
        add(&mut b, 3, 4); // wraps: overwrites path 1's first two steps
        assert_eq!(b.len(), 10);
        let slots: Vec<usize> = (0..10).collect();
        let (obs, s0) = gather_all(&b, &slots);
        // Slots 0,1 hold path 3 steps 2,3; slots 2,3 still path 1 steps 2,3.
        assert_eq!(obs[0], 3020.0);
        assert_eq!(obs[3], 3030.0);
        assert_eq!(obs[6], 1020.0);
        assert_eq!(s0[0], 3000.0);
        assert_eq!(s0[6], 1000.0);
        assert_eq!(s0[4 * 3], 2000.0);
        assert_eq!(b.age_order(2), 0);
        assert_eq!(b.age_order(1), 9);
    }

    #[test]
    fn many_short_paths_grow_the_s0_ring() {
        let mut b = TransitionBuffer::new(dims(500), 1).unwrap();
        for pid in 0..700 {
            add(&mut b, pid, 1 + pid % 3);
        }
        let slots: Vec<usize> = (0..b.len()).collect();
        let (obs, s0) = gather_all(&b, &slots);
        for k in 0..slots.len() {
            let pid = (obs[k * 3] / 1000.0).floor();
            assert_eq!(s0[k * 3], pid * 1000.0, "slot {k}");
        }
    }

    #[test]
    fn path_longer_than_capacity_keeps_its_tail() {
        let mut b = TransitionBuffer::new(dims(5), 1).unwrap();
        add(&mut b, 7, 12);
        let (obs, s0) = gather_all(&b, &[0, 1, 2, 3, 4]);
        let mut steps: Vec<f32> = (0..5).map(|k| obs[k * 3]).collect();
        steps.sort_by(|a, b| a.partial_cmp(b).unwrap());
        assert_eq!(steps, vec![7070.0, 7080.0, 7090.0, 7100.0, 7110.0]);
        assert!(s0.chunks(3).all(|r| r[0] == 7000.0));
    }

    #[test]
    fn sampling_is_seeded_and_in_range() {
        let mut a = TransitionBuffer::new(dims(100), 9).unwrap();
        let mut b = TransitionBuffer::new(dims(100), 9).unwrap();
        assert!(a.draw_indices(4).is_err());
        add(&mut a, 1, 30);
        add(&mut b, 1, 30);
        let ia = a.draw_indices(1000).unwrap();
        assert_eq!(ia, b.draw_indices(1000).unwrap());
        assert!(ia.iter().all(|&i| i < 30));
    }

    #[test]
    fn bad_paths_are_refused() {
        let mut b = TransitionBuffer::new(dims(10), 1).unwrap();
        let (o, n, a, s, mut d) = path(1, 3);
        let bad_len = PathRef {
            obs: &o[..6],
            next_obs: &n,
            actions: &a,
            skills: &s,
            dones: &d,
            t: 3,
        };
        assert!(b.add_path(&bad_len).unwrap_err().message().contains("obs"));
        d[1] = f32::NAN;
        let nan = PathRef {
            obs: &o,
            next_obs: &n,
            actions: &a,
            skills: &s,
            dones: &d,
            t: 3,
        };
        assert!(b.add_path(&nan).unwrap_err().message().contains("dones"));
        assert!(TransitionBuffer::new(dims(0), 1).is_err());
        assert_eq!(b.len(), 0);
    }

    #[test]
    fn save_load_roundtrip_and_resume_exactness() {
        let dir = std::env::temp_dir().join(format!("rsd-replay-test-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let file = dir.join("buf.bin");
        let mut a = TransitionBuffer::new(dims(50), 3).unwrap();
        for pid in 0..9 {
            add(&mut a, pid, 7);
        }
        a.draw_indices(5).unwrap();
        a.save(&file).unwrap();
        let mut b = TransitionBuffer::load(&file).unwrap();
        assert_eq!(a.draw_indices(64).unwrap(), b.draw_indices(64).unwrap());
        let slots: Vec<usize> = (0..50).collect();
        assert_eq!(gather_all(&a, &slots), gather_all(&b, &slots));
        add(&mut a, 10, 7);
        add(&mut b, 10, 7);
        assert_eq!(gather_all(&a, &slots), gather_all(&b, &slots));

        // Truncation, corruption and foreign files are refused.
        let bytes = fs::read(&file).unwrap();
        fs::write(&file, &bytes[..bytes.len() - 20]).unwrap();
        assert!(TransitionBuffer::load(&file)
            .unwrap_err()
            .message()
            .contains("truncated"));
        let mut flipped = bytes.clone();
        flipped[200] ^= 0xFF;
        fs::write(&file, &flipped).unwrap();
        assert!(TransitionBuffer::load(&file)
            .unwrap_err()
            .message()
            .contains("corrupt"));
        fs::write(&file, b"hello world, not a buffer").unwrap();
        assert!(TransitionBuffer::load(&file)
            .unwrap_err()
            .message()
            .contains("magic"));
        fs::remove_dir_all(&dir).unwrap();
    }
}
