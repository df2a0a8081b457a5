//! The bf16 Linear kernel of the bf16 precision tier: `y = act(residual + (x · Wᵀ + bias))` with
//! `x` and `W` rounded to bf16 and every sum accumulated in f32 (`docs/ARCHITECTURE.md`,
//! "Precision tiers").
//!
//! [`PackedBf16`] holds `W` `[n, k]` once, converted at load (round to nearest even) into panels
//! of [`PANEL`] = 16 output columns, an even number of panels, `k` zero-padded to a multiple of
//! 32. Inside a panel the layout is the "VNNI" pair layout both instruction sets read:
//! `panel[q][j][e] = W[16p + j, 2q + e]` (pair `q` of the input, column `j`), so 16 pairs of one
//! panel are exactly one AMX B tile (16 rows × 64 bytes) and one pair of a panel is one `zmm` for
//! `vdpbf16ps`.
//!
//! At each call the activations `x` are converted to bf16 once (rows padded to a multiple of 32,
//! columns to the padded `k`, zeros) into this thread's reusable buffer, then:
//! - **AMX** ([`MatmulPath::Amx`]): the activations in A-tile order (each 16 × 32 tile 1 KB
//!   contiguous, converted with `vcvtne2ps2bf16`); 32 × 32 output blocks in four `tmm`
//!   accumulators (`tdpbf16ps`, 16 × 16 × 32 each), A tiles from the converted rows, B tiles
//!   from the panels; the tile configuration is loaded once per task and released when it ends,
//!   and each tile load comes right before the first product that reads it (tiles are not
//!   renamed, so a load waits for the last reader of its register);
//! - **AVX512-BF16** ([`MatmulPath::Avx512Bf16`]): the activations row-major (converted with
//!   `vcvtne2ps2bf16` too); 12 rows × 32 columns in 24 `zmm` accumulators, one `vdpbf16ps` per
//!   pair of inputs;
//! - **emulated** ([`MatmulPath::Emulated`], asked for in the configuration, any CPU): the
//!   activations rounded to bf16 but kept as f32, times a bf16-rounded copy of `W` packed for
//!   the f32 kernel ([`PackedBf16::with_f32_copy`]). A product of two bf16 values is exact in
//!   f32, so this is the tier's arithmetic (bf16 inputs, f32 sums) with the f32 kernel's
//!   summation order: for accuracy studies and tests on CPUs without bf16 instructions (slower
//!   than f32: the rounding pass is extra);
//! - anything else: a portable reference loop (bf16 products, f32 sums; tests and CPUs without
//!   either instruction set never reach it through [`super::select::Kernels`], which keeps such
//!   layers f32).
//!
//! The hardware sums pairs of products inside one instruction, so the paths agree to f32 rounding
//! of the sums (about `k · 2⁻²⁴ · Σ|x·w|`), not bitwise. Bias, residual and activation are the f32
//! epilogue of the f32 kernel ([`super::packed::Epilogue`]). Work is split as in the f32 kernel:
//! at most one task per thread, column blocks first, and the result does not depend on the thread
//! count (each output is summed by one task in a fixed order).

use rayon::prelude::*;

use super::{Act, SendPtr};
use super::packed::{self, Epilogue, PAR_MIN_FLOPS, PackedMatrix, PanelLayout, finish_rows, split};
use super::select::MatmulPath;
use super::simd::{Isa, multiversion};

/// Output columns per packed panel.
pub const PANEL: usize = 16;
/// Input depth of one AMX step (and the padding of `k`).
const KB: usize = 32;
/// Rows per AMX block (two A tiles) and the row granularity of the task split.
const RB: usize = 32;
/// Columns per block (two panels).
const CB: usize = 2 * PANEL;
/// Rows per AVX512-BF16 microkernel call.
const MR: usize = 12;
/// Rows per L2 block of a task (a multiple of [`RB`]).
const MC: usize = 192;

/// `x` rounded to bf16, round to nearest even (NaN stays a quiet NaN; ±∞ stays ±∞; values past
/// the largest bf16 round to ±∞ as in IEEE). Branch-free (vectorizes).
#[inline(always)]
pub fn f32_to_bf16(x: f32) -> u16 {
    let b = x.to_bits();
    let rounded = (b.wrapping_add(0x7fff + ((b >> 16) & 1)) >> 16) as u16;
    let nan = (b & 0x7fff_ffff) > 0x7f80_0000;
    if nan {
        ((b >> 16) | 0x40) as u16
    } else {
        rounded
    }
}

/// `x` rounded to the nearest bf16, as an f32 (exact: every bf16 is an f32).
#[inline(always)]
pub fn round_to_bf16(x: f32) -> f32 {
    bf16_to_f32(f32_to_bf16(x))
}

/// The f32 value of a bf16.
#[inline(always)]
pub fn bf16_to_f32(h: u16) -> f32 {
    f32::from_bits((h as u32) << 16)
}

/// A 64-byte aligned `u16` buffer.
struct Aligned {
    buf: Vec<u16>,
    offset: usize,
    len: usize,
}

impl Aligned {
    fn zeros(len: usize) -> Self {
        let buf = vec![0u16; len + 32];
        let offset = buf.as_ptr().align_offset(64).min(32);
        Aligned { buf, offset, len }
    }
    fn as_slice(&self) -> &[u16] {
        &self.buf[self.offset..self.offset + self.len]
    }
    fn as_mut_slice(&mut self) -> &mut [u16] {
        &mut self.buf[self.offset..self.offset + self.len]
    }
}

/// A weight matrix `W` `[n, k]` in bf16, packed for [`matmul_bf16`] (module docs).
pub struct PackedBf16 {
    n: usize,
    k: usize,
    /// `k` padded to a multiple of 32.
    kp: usize,
    /// Panels of 16 columns (even).
    panels: usize,
    data: Aligned,
    /// The bf16-rounded `W` packed for the f32 kernel, held only for the emulated path
    /// ([`MatmulPath::Emulated`], [`PackedBf16::with_f32_copy`]).
    emulated: Option<PackedMatrix>,
}

impl std::fmt::Debug for PackedBf16 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "PackedBf16[{}×{}]", self.n, self.k)
    }
}

impl PackedBf16 {
    /// Packs `w` (row-major f32 `[n, k]`), rounding each value to bf16.
    ///
    /// # Panics
    /// If `w.len() != n·k` (a programming error: the loader checks shapes first).
    pub fn from_rows(w: &[f32], n: usize, k: usize) -> Self {
        assert_eq!(
            w.len(),
            n * k,
            "PackedBf16::from_rows: {} ≠ {n}·{k}",
            w.len()
        );
        let kp = k.div_ceil(KB) * KB;
        let panels = n.div_ceil(CB) * 2;
        let mut data = Aligned::zeros(panels * kp * PANEL);
        let d = data.as_mut_slice();
        for i in 0..n {
            let (p, j) = (i / PANEL, i % PANEL);
            for (kk, v) in w[i * k..(i + 1) * k].iter().enumerate() {
                d[p * kp * PANEL + (kk / 2) * 2 * PANEL + j * 2 + kk % 2] = f32_to_bf16(*v);
            }
        }
        PackedBf16 {
            n,
            k,
            kp,
            panels,
            data,
            emulated: None,
        }
    }

    /// Also holds the bf16-rounded `W` packed in `layout` for the f32 kernel, which the emulated
    /// path ([`MatmulPath::Emulated`]) multiplies the bf16-rounded activations with.
    pub fn with_f32_copy(mut self, layout: PanelLayout) -> Self {
        let rows = self.to_rows();
        self.emulated = Some(PackedMatrix::from_rows_in(&rows, self.n, self.k, layout));
        self
    }

    /// Output width `n`.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Input width `k`.
    pub fn k(&self) -> usize {
        self.k
    }

    /// The (bf16-rounded) matrix back in row-major f32 `[n, k]`.
    pub fn to_rows(&self) -> Vec<f32> {
        self.columns_to_rows(0, self.k)
    }

    /// Columns `[start, start + len)` of the (bf16-rounded) `W` as row-major f32 `[n, len]`.
    ///
    /// # Panics
    /// If the range is past `k`.
    pub fn columns_to_rows(&self, start: usize, len: usize) -> Vec<f32> {
        assert!(
            start + len <= self.k,
            "columns {start}+{len} past k = {}",
            self.k
        );
        let d = self.data.as_slice();
        let mut out = vec![0f32; self.n * len];
        for i in 0..self.n {
            let (p, j) = (i / PANEL, i % PANEL);
            for c in 0..len {
                let kk = start + c;
                let h = d[p * self.kp * PANEL + (kk / 2) * 2 * PANEL + j * 2 + kk % 2];
                out[i * len + c] = bf16_to_f32(h);
            }
        }
        out
    }

    /// `k` padded to a multiple of 32: the row length of the activations a product reads
    /// ([`matmul_bf16_from_bf16`]).
    pub(crate) fn padded_k(&self) -> usize {
        self.kp
    }

    /// Panel `p` (`kp/2` pairs × 16 columns × 2).
    fn panel(&self, p: usize) -> &[u16] {
        &self.data.as_slice()[p * self.kp * PANEL..(p + 1) * self.kp * PANEL]
    }
}

#[inline(always)]
fn convert_body(src: &[f32], dst: &mut [u16]) {
    for (d, s) in dst.iter_mut().zip(src) {
        *d = f32_to_bf16(*s);
    }
}

multiversion!(fn convert_slice(src: &[f32], dst: &mut [u16]) => convert_body);

/// `x` `[m, k]` → bf16 `dst` (`mp·kp` values: rows padded to a multiple of [`RB`], zeros past
/// `k` and `m`); every element of `dst` is written. On rayon's pool when `parallel`.
///
/// Row-major `[mp, kp]`, or with `tiles` (the AMX path only) in A-tile order: for each group of
/// 16 rows, its `kp/32` tiles one after the other, each 16 rows × 32 values contiguous (1 KB), so
/// an A tile is one contiguous load and a block's A operands are two sequential streams. The
/// AVX512-BF16 path converts with `vcvtne2ps2bf16`, as the AMX path does: the same values
/// as [`f32_to_bf16`] but for denormal inputs, which become zero. Measured against the
/// vectorized [`f32_to_bf16`] loop (best of 1000 calls each, alternating, 1 thread, a product of
/// 16 columns so that the conversion dominates): 192 × 512 rows 23.9–24.0 → 21.5–22.2 µs, 192 ×
/// 224 11.7–12.2 → 9.3–9.5 µs, 2048 × 512 260.8–269.6 → 254.0–257.7 µs.
fn convert_rows(
    isa: Isa,
    x: &[f32],
    (m, k, kp): (usize, usize, usize),
    dst: &mut [u16],
    (parallel, path): (bool, MatmulPath),
) {
    // Only the AMX path asks for tile order, and it exists only on x86-64.
    let tiles = cfg!(target_arch = "x86_64") && path == MatmulPath::Amx;
    // The AVX512-BF16 path converts with `vcvtne2ps2bf16`.
    #[cfg(target_arch = "x86_64")]
    let hw = path == MatmulPath::Avx512Bf16;
    let used = if tiles { m.div_ceil(16) * 16 } else { m } * kp;
    let (rows, pad) = dst.split_at_mut(used);
    pad.fill(0);
    #[cfg(target_arch = "x86_64")]
    if tiles {
        // Groups of 16 rows: dst group g = rows 16g..16g+16.
        let convert = |(g, dst): (usize, &mut [u16])| {
            let (r0, r1) = ((16 * g).min(m), (16 * g + 16).min(m));
            // SAFETY: tile order is asked only by the AMX path, which needs AVX512-BF16 (with
            // AVX-512 F/BW; `select::amx_supported`).
            unsafe { x86::convert_group_tiled(&x[r0 * k..r1 * k], k, dst) };
        };
        if parallel {
            rows.par_chunks_mut(16 * kp).enumerate().for_each(convert);
        } else {
            rows.chunks_mut(16 * kp).enumerate().for_each(convert);
        }
        return;
    }
    let convert = |(dst, src): (&mut [u16], &[f32])| {
        for (d, s) in dst.chunks_exact_mut(kp).zip(src.chunks(k.max(1))) {
            #[cfg(target_arch = "x86_64")]
            if hw {
                // SAFETY: the AVX512-BF16 path runs only where the CPU has AVX512-BF16 with
                // AVX-512F/BW (`select::avx512_bf16_supported`).
                unsafe { x86::convert_row(&s[..k], d) };
                continue;
            }
            convert_slice(isa, &s[..k], &mut d[..k]);
            d[k..].fill(0);
        }
    };
    if parallel {
        let rows_per_task = (super::rows::ELEMS_PER_TASK / kp.max(1)).max(1);
        rows.par_chunks_mut(rows_per_task * kp)
            .zip(x.par_chunks(rows_per_task * k.max(1)))
            .for_each(convert);
    } else {
        convert((rows, x));
    }
}

std::thread_local! {
    /// Each thread's buffer for the converted activations (grown as needed, never shrunk), so
    /// a product does not allocate and zero a fresh one.
    static SCRATCH: std::cell::RefCell<Vec<u16>> = const { std::cell::RefCell::new(Vec::new()) };
}

std::thread_local! {
    /// Each thread's buffer for bf16 products written as bf16 ([`with_bf16_output`]).
    static OUTPUT: std::cell::RefCell<Vec<u16>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Runs `f` on a 64-byte aligned `len`-element buffer (contents unspecified): this thread's
/// scratch, taken out for the call and put back after, so a product started from inside another
/// one's parallel section on the same thread finds it empty and uses a fresh one.
fn with_scratch<R>(len: usize, f: impl FnOnce(&mut [u16]) -> R) -> R {
    with_scratch_in(&SCRATCH, len, f)
}

/// [`with_scratch`] on this thread's second buffer, for a product's bf16 output that the next
/// product reads ([`matmul_bf16_to_bf16`], [`matmul_bf16_from_bf16`]) while their own
/// conversions use the first.
pub(crate) fn with_bf16_output<R>(len: usize, f: impl FnOnce(&mut [u16]) -> R) -> R {
    with_scratch_in(&OUTPUT, len, f)
}

fn with_scratch_in<R>(
    key: &'static std::thread::LocalKey<std::cell::RefCell<Vec<u16>>>,
    len: usize,
    f: impl FnOnce(&mut [u16]) -> R,
) -> R {
    let mut v = key.with(|cell| std::mem::take(&mut *cell.borrow_mut()));
    if v.len() < len + 32 {
        v.resize(len + 32, 0);
    }
    let off = v.as_ptr().align_offset(64).min(32);
    let r = f(&mut v[off..off + len]);
    key.with(|cell| {
        let mut kept = cell.borrow_mut();
        if kept.len() < v.len() {
            *kept = v;
        }
    });
    r
}

/// `out = act(residual + (bf16(x) · bf16(W)ᵀ + bias))` as the [`Epilogue`] says (sums in f32),
/// on `path`. `x` row-major `[m, k]`, `out` `[m, n]`, fully overwritten. `isa` runs the epilogue
/// and the conversion. A `path` this CPU cannot run (or [`MatmulPath::F32`]) runs the portable
/// reference loop.
///
/// # Panics
/// On mismatched lengths or `ep.accumulate` (programming errors; callers check shapes).
pub fn matmul_bf16(
    path: MatmulPath,
    isa: Isa,
    x: &[f32],
    m: usize,
    w: &PackedBf16,
    out: &mut [f32],
    ep: &Epilogue,
) {
    matmul_bf16_on((path, isa, true), (x, m), w, out, ep)
}

/// Panics unless `ep` fits an `[m, n]` product on the bf16 kernel: no accumulation, a bias of
/// `n` values, a residual of `m · n` (programming errors).
fn check_epilogue(ep: &Epilogue, (m, n): (usize, usize)) {
    assert!(!ep.accumulate, "bf16 matmul: accumulate is not supported");
    if let Some(b) = ep.bias {
        assert_eq!(b.len(), n, "bf16 matmul: bias has {} ≠ {n}", b.len());
    }
    if let Some(r) = ep.residual {
        assert_eq!(r.len(), m * n, "bf16 matmul: residual has {} ≠ {m}·{n}", r.len());
    }
}

/// [`matmul_bf16`], on rayon's pool when `parallel`, else on the calling thread alone (for
/// callers that already run one task per block of rows). The same result either way: each
/// output is summed by one task in a fixed order.
///
/// # Panics
/// As [`matmul_bf16`].
pub fn matmul_bf16_on(
    (path, isa, parallel): (MatmulPath, Isa, bool),
    (x, m): (&[f32], usize),
    w: &PackedBf16,
    out: &mut [f32],
    ep: &Epilogue,
) {
    let (n, k) = (w.n, w.k);
    assert_eq!(x.len(), m * k, "bf16 matmul: x has {} ≠ {m}·{k}", x.len());
    assert_eq!(
        out.len(),
        m * n,
        "bf16 matmul: out has {} ≠ {m}·{n}",
        out.len()
    );
    check_epilogue(ep, (m, n));
    if m == 0 || n == 0 {
        return;
    }
    let isa = if isa.supported() { isa } else { Isa::Scalar };
    if path == MatmulPath::Emulated
        && let Some(wf) = &w.emulated
    {
        // The activations rounded to bf16 (kept as f32, exactly) into this thread's buffer,
        // then the f32 kernel on the rounded weight: every product of two bf16 values is exact
        // in f32, and the sums are f32 chains (module docs).
        return super::with_buffers(m * k, |[xr]| {
            let xr = &mut xr[..m * k];
            for (d, s) in xr.iter_mut().zip(x) {
                *d = round_to_bf16(*s);
            }
            packed::matmul_fused_on((isa, parallel), (xr, m), wf, out, ep)
        });
    }
    let path = if path.supported() && path != MatmulPath::Emulated {
        path
    } else {
        MatmulPath::F32
    };
    let mp = m.div_ceil(RB) * RB;
    let res_cached = packed::residual_cached(parallel, (m, n, k));
    with_scratch(mp * w.kp, |xs| {
        let parallel = parallel && rayon::current_num_threads() > 1;
        convert_rows(isa, x, (m, k, w.kp), xs, (parallel, path));
        let dst = Dest::F32(SendPtr(out.as_mut_ptr()));
        // SAFETY: `xs` holds the converted rows (`mp · kp`), `out` is `[m, n]`.
        unsafe { run_tasks((path, isa, parallel, res_cached), (xs, m), w, dst, ep) }
    })
}

/// Where a task writes: f32 `[m, n]`, or bf16 rows of `ld ≥ n` values ([`matmul_bf16_to_bf16`]).
#[derive(Clone, Copy)]
enum Dest {
    F32(SendPtr),
    Bf16(*mut u16, usize),
}

// SAFETY: as `SendPtr`: each task writes its own disjoint region of the buffer, which outlives
// the parallel loop.
unsafe impl Send for Dest {}
// SAFETY: as above.
unsafe impl Sync for Dest {}

/// The tasks of one product on converted rows `xs` (`[mp, kp]`), on rayon's pool when
/// `parallel`.
///
/// # Safety
/// `dst` addresses `m` rows of the output (`n` f32 values, or `ld` bf16 values, each), owned by
/// the caller for the call; a bf16 destination only with the AVX512-BF16 path and an epilogue
/// the tiles apply whole ([`bf16_output_supported`]).
unsafe fn run_tasks(
    (path, isa, parallel, res_cached): (MatmulPath, Isa, bool, bool),
    (xs, m): (&[u16], usize),
    w: &PackedBf16,
    dst: Dest,
    ep: &Epilogue,
) {
    let (n, k) = (w.n, w.k);
    let blocks = w.panels / 2;
    let threads = rayon::current_num_threads().max(1);
    let (pt, rt) = if m * n * k.max(1) < PAR_MIN_FLOPS || !parallel {
        (1, 1)
    } else {
        split(threads, blocks, m.div_ceil(RB))
    };
    let run = |t: usize| {
        let (bi, ri) = (t % pt, t / pt);
        let (b0, b1) = (blocks * bi / pt, blocks * (bi + 1) / pt);
        let rblocks = m.div_ceil(RB);
        let r0 = (rblocks * ri / rt) * RB;
        let r1 = ((rblocks * (ri + 1) / rt) * RB).min(m);
        // SAFETY: task t writes only rows r0..r1 × columns of blocks b0..b1 of the output,
        // disjoint from every other task's region, and it outlives the parallel loop.
        unsafe { task((path, res_cached), isa, xs, w, dst, (r0, r1), (b0, b1), ep) }
    };
    if pt * rt == 1 {
        run(0);
    } else {
        (0..pt * rt).into_par_iter().for_each(run);
    }
}

/// Whether [`matmul_bf16_to_bf16`] and [`matmul_bf16_from_bf16`] run `ep` on `path`: the
/// AVX512-BF16 path on this CPU, and an epilogue its tiles apply whole (a bias and a ReLU at
/// most: no residual, no GELU).
pub(crate) fn bf16_output_supported(path: MatmulPath, ep: &Epilogue) -> bool {
    path == MatmulPath::Avx512Bf16
        && path.supported()
        && !ep.accumulate
        && ep.residual.is_none()
        && ep.act != Act::Gelu
}

/// [`matmul_bf16_on`] on the calling thread with the product written as bf16 (`vcvtne2ps2bf16`
/// on the tile's registers, the values [`convert_rows`] would give them): `out` holds `m` rows
/// of `ld` values, `ld` = `n` rounded up to 32 (the padded `k` of a layer reading them), the
/// columns past `n` written as zeros. For a Linear whose only reader is the next bf16 Linear
/// ([`matmul_bf16_from_bf16`]): no f32 store, reload and conversion between the two.
///
/// # Panics
/// If [`bf16_output_supported`] is false, or on mismatched lengths (programming errors).
pub(crate) fn matmul_bf16_to_bf16(
    isa: Isa,
    (x, m): (&[f32], usize),
    w: &PackedBf16,
    (out, ld): (&mut [u16], usize),
    ep: &Epilogue,
) {
    let path = MatmulPath::Avx512Bf16;
    assert!(bf16_output_supported(path, ep), "bf16 output: unsupported epilogue or CPU");
    let (n, k) = (w.n, w.k);
    assert_eq!(x.len(), m * k, "bf16 matmul: x has {} ≠ {m}·{k}", x.len());
    assert_eq!(ld, n.div_ceil(KB) * KB, "bf16 output: row length {ld} for {n} columns");
    assert!(out.len() >= m * ld, "bf16 output: {} values for {m} rows of {ld}", out.len());
    check_epilogue(ep, (m, n));
    if m == 0 || n == 0 {
        return;
    }
    let isa = if isa.supported() { isa } else { Isa::Scalar };
    let mp = m.div_ceil(RB) * RB;
    with_scratch(mp * w.kp, |xs| {
        convert_rows(isa, x, (m, k, w.kp), xs, (false, path));
        let dst = Dest::Bf16(out.as_mut_ptr(), ld);
        // SAFETY: `xs` holds the converted rows; `out` holds m rows of ld; the path and the
        // epilogue were checked.
        unsafe { run_tasks((path, isa, false, false), (xs, m), w, dst, ep) }
    })
}

/// [`matmul_bf16_on`] on the calling thread on activations already in bf16: `xb` holds `m`
/// rows of the layer's padded `k` values ([`matmul_bf16_to_bf16`]'s output), read as the
/// product's own conversion would have written them, so the result is the same bits.
///
/// # Panics
/// If the AVX512-BF16 path is not supported, or on mismatched lengths (programming errors).
pub(crate) fn matmul_bf16_from_bf16(
    isa: Isa,
    (xb, m): (&[u16], usize),
    w: &PackedBf16,
    out: &mut [f32],
    ep: &Epilogue,
) {
    let path = MatmulPath::Avx512Bf16;
    assert!(path.supported(), "bf16 input: no AVX512-BF16");
    let (n, k) = (w.n, w.k);
    assert!(xb.len() >= m * w.kp, "bf16 input: {} values for {m} rows of {}", xb.len(), w.kp);
    assert_eq!(out.len(), m * n, "bf16 matmul: out has {} ≠ {m}·{n}", out.len());
    check_epilogue(ep, (m, n));
    if m == 0 || n == 0 {
        return;
    }
    let isa = if isa.supported() { isa } else { Isa::Scalar };
    let res_cached = packed::residual_cached(false, (m, n, k));
    let dst = Dest::F32(SendPtr(out.as_mut_ptr()));
    // SAFETY: `xb` holds m rows of kp (the AVX512-BF16 path reads rows below m only); `out` is
    // [m, n].
    unsafe { run_tasks((path, isa, false, res_cached), (xb, m), w, dst, ep) }
}

/// One task: rows `r0..r1` (`r0` a multiple of [`RB`]), column blocks `b0..b1`.
///
/// # Safety
/// As [`super::packed`]'s task: the region is this task's alone; `xb` is `[mp, kp]`.
#[allow(clippy::too_many_arguments)]
unsafe fn task(
    (path, res_cached): (MatmulPath, bool),
    isa: Isa,
    xb: &[u16],
    w: &PackedBf16,
    dst: Dest,
    (r0, r1): (usize, usize),
    (b0, b1): (usize, usize),
    ep: &Epilogue,
) {
    let (n, kp) = (w.n, w.kp);
    // A bf16 destination is only asked with the AVX512-BF16 path and an epilogue its tiles
    // apply whole (the callers check `bf16_output_supported`).
    let (out, out16) = match dst {
        Dest::F32(p) => (p, None),
        Dest::Bf16(p, ld) => (SendPtr(std::ptr::null_mut()), Some((p, ld))),
    };
    assert!(
        out16.is_none() || path == MatmulPath::Avx512Bf16,
        "bf16 output on the {path:?} path"
    );
    let (col0, col1) = ((b0 * CB).min(n), (b1 * CB).min(n));
    // The AVX512-BF16 kernel adds the bias, a residual likely in cache
    // (`packed::residual_cached`) and applies a ReLU to its sums in registers before the store
    // (the operations and order of `finish_rows`, so the same bits); a GELU or a residual from
    // memory stays a pass over the finished block.
    let in_tile = path == MatmulPath::Avx512Bf16 && ep.in_tile_avx512(res_cached);
    // Only a GELU is left where the bias, residual and ReLU were applied in the tiles.
    let rest = if in_tile { ep.after_tile() } else { *ep };
    #[cfg(target_arch = "x86_64")]
    let _tiles = (path == MatmulPath::Amx).then(|| {
        // SAFETY: AMX is supported (checked by the caller); the guard releases the tiles when
        // the task ends (also on unwinding).
        unsafe { x86::Tiles::configure() }
    });
    for c0 in (r0..r1).step_by(MC) {
        let c1 = (c0 + MC).min(r1);
        for b in b0..b1 {
            let cols = CB.min(n.saturating_sub(b * CB));
            if cols == 0 {
                continue;
            }
            let (p0, p1) = (w.panel(2 * b), w.panel(2 * b + 1));
            match path {
                #[cfg(target_arch = "x86_64")]
                MatmulPath::Amx => {
                    let mut tile = [0f32; RB * CB];
                    for r in (c0..c1).step_by(RB) {
                        if cols == CB && r + RB <= c1 {
                            // SAFETY: AMX is supported and the tiles are configured (above);
                            // rows r..r+32 of `xb` exist, both panels hold kp/2 pairs, and rows
                            // r..r+32 × columns b·32..b·32+32 of `out` are this task's.
                            unsafe {
                                x86::amx_block(
                                    xb[r * kp..].as_ptr(),
                                    kp / KB,
                                    (p0.as_ptr(), p1.as_ptr()),
                                    out.0.add(r * n + b * CB),
                                    n,
                                )
                            };
                            continue;
                        }
                        // SAFETY: as above, into the 32 × 32 `tile`.
                        unsafe {
                            x86::amx_block(
                                xb[r * kp..].as_ptr(),
                                kp / KB,
                                (p0.as_ptr(), p1.as_ptr()),
                                tile.as_mut_ptr(),
                                CB,
                            )
                        };
                        for rr in r..(r + RB).min(c1) {
                            let src = &tile[(rr - r) * CB..(rr - r) * CB + cols];
                            // SAFETY: row rr < m, columns b·32..b·32+cols are this task's.
                            unsafe {
                                std::ptr::copy_nonoverlapping(
                                    src.as_ptr(),
                                    out.0.add(rr * n + b * CB),
                                    cols,
                                )
                            };
                        }
                    }
                }
                #[cfg(target_arch = "x86_64")]
                MatmulPath::Avx512Bf16 => {
                    let tile_ep = if in_tile {
                        ep.tile_part(b * CB)
                    } else {
                        x86::TileEpilogue::NONE
                    };
                    let mut r = c0;
                    while r < c1 {
                        let rows = MR.min(c1 - r);
                        // SAFETY: AVX512-BF16 is supported (checked by the caller); rows
                        // r..r+rows of `xb` and `out` exist, columns b·32..b·32+cols are this
                        // task's, each panel holds kp/2 pairs.
                        unsafe {
                            x86::dp_tile(
                                rows,
                                kp / 2,
                                xb[r * kp..].as_ptr(),
                                kp,
                                p0.as_ptr(),
                                p1.as_ptr(),
                                match out16 {
                                    None => x86::TileOut::F32(out.0.add(r * n + b * CB), n),
                                    Some((p, ld)) => x86::TileOut::Bf16(p.add(r * ld + b * CB), ld),
                                },
                                cols,
                                tile_ep.rows_down(r, n),
                            )
                        };
                        r += rows;
                    }
                }
                _ => {
                    for r in c0..c1 {
                        let a = &xb[r * kp..(r + 1) * kp];
                        for j in 0..cols {
                            let panel = if j < PANEL { p0 } else { p1 };
                            let jj = j % PANEL;
                            let mut acc = 0f32;
                            for q in 0..kp / 2 {
                                for e in 0..2 {
                                    let av = bf16_to_f32(a[2 * q + e]);
                                    let wv = bf16_to_f32(panel[q * 2 * PANEL + jj * 2 + e]);
                                    acc = av.mul_add(wv, acc);
                                }
                            }
                            // SAFETY: row r < m, column b·32 + j < n are this task's.
                            unsafe { *out.0.add(r * n + b * CB + j) = acc };
                        }
                    }
                }
            }
        }
        if out16.is_some() {
            // The tiles applied the whole epilogue (`bf16_output_supported`).
            debug_assert!(rest.bias.is_none() && rest.residual.is_none() && rest.act == Act::None);
            continue;
        }
        // SAFETY: rows c0..c1, columns col0..col1 are this task's.
        unsafe { finish_rows(isa, out, n, (c0, c1), (col0, col1), &rest) };
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::asm;
    use std::arch::x86_64::*;

    use super::PANEL;
    pub(super) use super::super::packed::TileEpilogue;

    /// The AMX tile configuration: palette 1, all eight tiles 16 rows × 64 bytes.
    #[repr(C, align(64))]
    struct TileConfig {
        palette: u8,
        start_row: u8,
        reserved: [u8; 14],
        colsb: [u16; 16],
        rows: [u8; 16],
    }

    const CONFIG: TileConfig = TileConfig {
        palette: 1,
        start_row: 0,
        reserved: [0; 14],
        colsb: [64, 64, 64, 64, 64, 64, 64, 64, 0, 0, 0, 0, 0, 0, 0, 0],
        rows: [16, 16, 16, 16, 16, 16, 16, 16, 0, 0, 0, 0, 0, 0, 0, 0],
    };

    /// The tile configuration of this thread while a task runs ([`amx_block`] needs it): loaded
    /// by [`Tiles::configure`], released (`tilerelease`) on drop.
    pub(super) struct Tiles(());

    impl Tiles {
        /// Loads [`CONFIG`] into this thread's tile state.
        ///
        /// # Safety
        /// AMX-TILE is usable (CPU and OS permission).
        pub(super) unsafe fn configure() -> Tiles {
            let cfg = &CONFIG;
            // SAFETY: the caller's contract; `cfg` is a valid 64-byte palette-1 configuration.
            unsafe { asm!("ldtilecfg [{cfg}]", cfg = in(reg) cfg, options(nostack)) };
            Tiles(())
        }
    }

    impl Drop for Tiles {
        fn drop(&mut self) {
            // SAFETY: a `Tiles` exists only after a successful `ldtilecfg` on a CPU with AMX.
            unsafe { asm!("tilerelease", options(nostack, nomem)) };
        }
    }

    /// A 32 × 32 f32 block at `c` (row stride `ldc` floats) = 32 rows of A (bf16 in A-tile
    /// order: two groups of 16 rows, each `steps` contiguous 16 × 32 tiles) times panels `b0`,
    /// `b1` (`16·steps` pairs × 16 columns × 2 each): tmm0..3 accumulate the four 16 × 16
    /// quarters, tmm4/5 hold the two A tiles, tmm6/7 the two B tiles of each 32-deep step. Needs
    /// the tiles configured ([`Tiles`]) on this thread.
    ///
    /// # Safety
    /// AMX-TILE and AMX-BF16 are usable and configured; `a` addresses `2·steps` tiles (512
    /// values each), `b0`/`b1` `512·steps` values each, `steps > 0`, `c` 32 rows of 32 floats at
    /// stride `ldc`.
    pub(super) unsafe fn amx_block(
        a: *const u16,
        steps: usize,
        (b0, b1): (*const u16, *const u16),
        c: *mut f32,
        ldc: usize,
    ) {
        // SAFETY: the caller's contract; every load stays within the rows and panels above and
        // the stores write exactly the 32 × 32 block.
        unsafe {
            asm!(
                "tilezero tmm0",
                "tilezero tmm1",
                "tilezero tmm2",
                "tilezero tmm3",
                // Each load comes right before the first product that reads it, so it waits
                // only for the previous step's last reader of its tile (tiles are not renamed).
                "2:",
                "tileloadd tmm4, [{a0} + {s}*1]",
                "tileloadd tmm6, [{b0} + {s}*1]",
                "tdpbf16ps tmm0, tmm4, tmm6",
                "tileloadd tmm7, [{b1} + {s}*1]",
                "tdpbf16ps tmm1, tmm4, tmm7",
                "tileloadd tmm5, [{a1} + {s}*1]",
                "tdpbf16ps tmm2, tmm5, tmm6",
                "tdpbf16ps tmm3, tmm5, tmm7",
                "add {a0}, 1024",
                "add {a1}, 1024",
                "add {b0}, 1024",
                "add {b1}, 1024",
                "dec {steps}",
                "jnz 2b",
                "tilestored [{c} + {ldc}*1], tmm0",
                "tilestored [{c} + {ldc}*1 + 64], tmm1",
                "tilestored [{c2} + {ldc}*1], tmm2",
                "tilestored [{c2} + {ldc}*1 + 64], tmm3",
                a0 = inout(reg) a => _,
                a1 = inout(reg) a.add(512 * steps) => _,
                b0 = inout(reg) b0 => _,
                b1 = inout(reg) b1 => _,
                ldc = in(reg) ldc * 4,
                s = inout(reg) 64usize => _,
                steps = inout(reg) steps => _,
                c = in(reg) c,
                c2 = in(reg) c.add(16 * ldc),
                options(nostack),
            );
        }
    }

    /// One group of 16 rows in A-tile order: `src` (at most 16 rows of `k` values) into `dst`
    /// (the group's `kp/32` tiles of 16 × 32), zeros past `k` and past the rows, with
    /// `vcvtne2ps2bf16` (32 values per instruction, round to nearest even, NaN stays NaN;
    /// denormal inputs become zero, as the tile unit reads bf16 denormals anyway).
    ///
    /// # Safety
    /// The CPU supports AVX512-BF16 and AVX-512F/BW; `dst` holds whole 16 × 32 tiles and `src`
    /// at most 16 rows of `k` values, `k ≤ 32 ·` the tiles.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512bf16")]
    pub(super) unsafe fn convert_group_tiled(src: &[f32], k: usize, dst: &mut [u16]) {
        let rows = src.len() / k.max(1);
        for (t, tile) in dst.chunks_exact_mut(16 * 32).enumerate() {
            let c0 = (t * 32).min(k);
            let len = ((t + 1) * 32).min(k) - c0;
            for (i, d) in tile.chunks_exact_mut(32).enumerate() {
                // SAFETY: `cvt32` reads only `len` values of row i from column c0 (inside
                // `src`); the store writes the 64 bytes of `d`.
                unsafe {
                    let v = if i < rows {
                        cvt32(src.as_ptr().add(i * k + c0), len)
                    } else {
                        _mm512_setzero_si512()
                    };
                    _mm512_storeu_si512(d.as_mut_ptr().cast(), v);
                }
            }
        }
    }

    /// One row `src` (`k` values) into `dst` (`kp ≥ k` values, zeros past `k`) with
    /// `vcvtne2ps2bf16`, 32 values per instruction (as [`convert_group_tiled`]).
    ///
    /// # Safety
    /// The CPU supports AVX512-BF16 and AVX-512F/BW; `dst.len() ≥ src.len()`.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512bf16")]
    pub(super) unsafe fn convert_row(src: &[f32], dst: &mut [u16]) {
        let k = src.len();
        assert!(dst.len() >= k, "bf16 row: {} values for {k}", dst.len());
        for (c, d) in (0..).step_by(32).zip(dst.chunks_mut(32)) {
            // SAFETY: `cvt32` reads the row's values from column c on (none past k: the pointer
            // is at most one past the end); the stores write inside `d`.
            unsafe {
                let v = cvt32(src.as_ptr().add(c.min(k)), k.saturating_sub(c));
                if d.len() == 32 {
                    _mm512_storeu_si512(d.as_mut_ptr().cast(), v);
                } else {
                    _mm512_mask_storeu_epi16(d.as_mut_ptr().cast(), (1u32 << d.len()) - 1, v);
                }
            }
        }
    }

    /// The first `min(len, 32)` values at `p` as bf16 (`vcvtne2ps2bf16`), zeros past them.
    ///
    /// # Safety
    /// The CPU supports AVX512-BF16 and AVX-512F/BW; `p` addresses `min(len, 32)` values.
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512bf16")]
    unsafe fn cvt32(p: *const f32, len: usize) -> __m512i {
        let (m_lo, m_hi): (__mmask16, __mmask16) = if len >= 32 {
            (0xffff, 0xffff)
        } else if len > 16 {
            (0xffff, ((1u32 << (len - 16)) - 1) as u16)
        } else {
            (((1u32 << len) - 1) as u16, 0)
        };
        // SAFETY: the masked loads read only the values the caller guarantees.
        unsafe {
            let lo = _mm512_maskz_loadu_ps(m_lo, p);
            let hi = _mm512_maskz_loadu_ps(m_hi, p.wrapping_add(16));
            std::mem::transmute::<__m512bh, __m512i>(_mm512_cvtne2ps_pbh(hi, lo))
        }
    }

    /// AVX512-BF16 tile of up to 12 rows × 32 columns, written to `c` (row stride `ldc`, `cols`
    /// valid columns), after `ep`.
    ///
    /// # Safety
    /// The CPU supports AVX512-BF16 and AVX-512F/BW/VL; `a` holds `rows` rows of `2·kq` values
    /// (stride `lda`), `b0`/`b1` `kq` pairs × 16 columns each, `c` `rows` rows of `cols`.
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn dp_tile(
        rows: usize,
        kq: usize,
        a: *const u16,
        lda: usize,
        b0: *const u16,
        b1: *const u16,
        c: TileOut,
        cols: usize,
        ep: TileEpilogue<'_>,
    ) {
        debug_assert!(ep.bias.is_none_or(|b| b.len() >= cols));
        // SAFETY: forwarded; each instantiation reads `rows` rows of `a` and writes `rows` rows.
        unsafe {
            macro_rules! go {
                ($($r:literal),*) => {
                    match rows {
                        $($r => dp_kernel::<$r>(kq, a, lda, b0, b1, c, cols, ep),)*
                        _ => unreachable!("tile rows {rows}"),
                    }
                };
            }
            go!(1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12)
        }
    }

    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512bf16")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn dp_kernel<const R: usize>(
        kq: usize,
        a: *const u16,
        lda: usize,
        b0: *const u16,
        b1: *const u16,
        c: TileOut,
        cols: usize,
        ep: TileEpilogue<'_>,
    ) {
        // The residual's rows are the f32 output's (a bf16 output never has one).
        let ldc = match c {
            TileOut::F32(_, ld) => ld,
            TileOut::Bf16(..) => 0,
        };
        let m0: __mmask16 = if cols >= 16 {
            0xffff
        } else {
            (1u16 << cols) - 1
        };
        let m1: __mmask16 = if cols >= 32 {
            0xffff
        } else if cols > 16 {
            (1u16 << (cols - 16)) - 1
        } else {
            0
        };
        let mut acc0 = [_mm512_setzero_ps(); 12];
        let mut acc1 = [_mm512_setzero_ps(); 12];
        // SAFETY: the caller guarantees the rows, pairs and columns read and written.
        unsafe {
            // Rows 0, 3, 6, 9 as base pointers (u32 = one pair), the others one or two strides
            // past one of them.
            let s = lda / 2;
            let mut p0 = a as *const i32;
            let mut p3 = if R > 3 { p0.add(3 * s) } else { p0 };
            let mut p6 = if R > 6 { p0.add(6 * s) } else { p0 };
            let mut p9 = if R > 9 { p0.add(9 * s) } else { p0 };
            let (mut w0, mut w1) = (b0, b1);
            for _ in 0..kq {
                let v0: __m512bh = std::mem::transmute(_mm512_loadu_si512(w0 as *const _));
                let v1: __m512bh = std::mem::transmute(_mm512_loadu_si512(w1 as *const _));
                macro_rules! row {
                    ($r:literal, $p:ident, $o:literal) => {
                        if $r < R {
                            let av: __m512bh = std::mem::transmute(_mm512_set1_epi32(
                                $p.add($o * s).read_unaligned(),
                            ));
                            acc0[$r] = _mm512_dpbf16_ps(acc0[$r], av, v0);
                            acc1[$r] = _mm512_dpbf16_ps(acc1[$r], av, v1);
                        }
                    };
                }
                row!(0, p0, 0);
                row!(1, p0, 1);
                row!(2, p0, 2);
                row!(3, p3, 0);
                row!(4, p3, 1);
                row!(5, p3, 2);
                row!(6, p6, 0);
                row!(7, p6, 1);
                row!(8, p6, 2);
                row!(9, p9, 0);
                row!(10, p9, 1);
                row!(11, p9, 2);
                p0 = p0.add(1);
                p3 = p3.add(1);
                p6 = p6.add(1);
                p9 = p9.add(1);
                w0 = w0.add(2 * PANEL);
                w1 = w1.add(2 * PANEL);
            }
            ep.apply_avx512::<R>((&mut acc0, &mut acc1), (m0, m1), ldc);
            match c {
                TileOut::F32(c, ldc) => {
                    for r in 0..R {
                        _mm512_mask_storeu_ps(c.add(r * ldc), m0, acc0[r]);
                        _mm512_mask_storeu_ps(c.add(r * ldc + 16), m1, acc1[r]);
                    }
                }
                TileOut::Bf16(c, ldc) => {
                    // All 32 columns: past `cols` the panels' zero padding and the masked bias
                    // leave zeros, the padding a reader's `k` needs.
                    for r in 0..R {
                        let v = _mm512_cvtne2ps_pbh(acc1[r], acc0[r]);
                        _mm512_storeu_si512(c.add(r * ldc).cast(), std::mem::transmute::<__m512bh, __m512i>(v));
                    }
                }
            }
        }
    }

    /// Where a tile stores its sums: f32 rows (pointer at the tile's first element, row stride),
    /// or bf16 rows of 32 values each (rounded with `vcvtne2ps2bf16`).
    #[derive(Clone, Copy)]
    pub(super) enum TileOut {
        F32(*mut f32, usize),
        Bf16(*mut u16, usize),
    }
}

#[cfg(test)]
mod tests {
    use super::super::Act;
    use super::*;

    fn data(len: usize, seed: u64) -> Vec<f32> {
        let mut s = seed;
        (0..len)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
            })
            .collect()
    }

    /// bf16-rounded inputs, products and sums in f64: what every path approximates, with the
    /// bound `Σ|x·w|` of each output for the tolerance.
    fn reference(x: &[f32], m: usize, w: &[f32], n: usize, k: usize) -> (Vec<f64>, Vec<f64>) {
        let r = |v: f32| round_to_bf16(v) as f64;
        let mut out = vec![0f64; m * n];
        let mut mag = vec![0f64; m * n];
        for i in 0..m {
            for j in 0..n {
                for kk in 0..k {
                    let p = r(x[i * k + kk]) * r(w[j * k + kk]);
                    out[i * n + j] += p;
                    mag[i * n + j] += p.abs();
                }
            }
        }
        (out, mag)
    }

    fn paths() -> Vec<MatmulPath> {
        [
            MatmulPath::F32,
            MatmulPath::Emulated,
            MatmulPath::Avx512Bf16,
            MatmulPath::Amx,
        ]
            .into_iter()
            .filter(|p| p.supported())
            .collect()
    }

    #[test]
    fn bf16_rounding_is_nearest_even_and_keeps_specials() {
        assert_eq!(f32_to_bf16(1.0), 0x3f80);
        // 1 + 2^-8 is exactly halfway between 1 and 1 + 2^-7: ties to even (1.0).
        assert_eq!(f32_to_bf16(1.0 + 1.0 / 256.0), 0x3f80);
        assert_eq!(f32_to_bf16(1.0 + 3.0 / 256.0), 0x3f82);
        assert_eq!(f32_to_bf16(-2.5), 0xc020);
        assert_eq!(f32_to_bf16(f32::INFINITY), 0x7f80);
        assert_eq!(f32_to_bf16(f32::NEG_INFINITY), 0xff80);
        assert!(bf16_to_f32(f32_to_bf16(f32::NAN)).is_nan());
        assert_eq!(f32_to_bf16(f32::MAX), 0x7f80);
        assert_eq!(bf16_to_f32(f32_to_bf16(0.1)), 0.100_097_656);
    }

    /// The AVX512-BF16 path's row conversion (`vcvtne2ps2bf16`) is [`f32_to_bf16`] on every
    /// length (whole steps of 32, masked tails, the zeros past `k`), ties, ±∞, NaN and the
    /// largest values, except that denormal inputs become zero.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn hardware_row_conversion_is_the_rounding_but_for_denormals() {
        if !super::super::select::avx512_bf16_supported() {
            eprintln!("skipped: no AVX512-BF16");
            return;
        }
        let mut src = data(100, 21);
        src[0] = 1.0 + 1.0 / 256.0;
        src[1] = f32::INFINITY;
        src[2] = f32::NEG_INFINITY;
        src[3] = f32::NAN;
        src[4] = f32::MAX;
        src[5] = -0.0;
        src[6] = f32::MIN_POSITIVE;
        src[40] = 1.0 + 3.0 / 256.0;
        let denormal = f32::MIN_POSITIVE / 4.0;
        src[70] = denormal;
        for k in [0, 1, 7, 16, 17, 31, 32, 33, 64, 71, 100] {
            let mut got = vec![0xffffu16; k + 9];
            // SAFETY: AVX512-BF16 checked above; `got` is longer than the row.
            unsafe { x86::convert_row(&src[..k], &mut got) };
            for (i, (&g, &x)) in got.iter().zip(&src[..k]).enumerate() {
                let want = if x == denormal { 0 } else { f32_to_bf16(x) };
                if x.is_nan() {
                    assert!(bf16_to_f32(g).is_nan(), "k {k}, element {i}: NaN became {g:#x}");
                } else {
                    assert_eq!(g, want, "k {k}, element {i} ({x:e})");
                }
            }
            assert!(got[k..].iter().all(|&z| z == 0), "k {k}: nonzero padding");
        }
    }

    #[test]
    fn pack_roundtrip_gives_the_rounded_matrix() {
        let (n, k) = (37, 45);
        let w = data(n * k, 1);
        let p = PackedBf16::from_rows(&w, n, k);
        let want: Vec<f32> = w.iter().map(|&v| round_to_bf16(v)).collect();
        assert_eq!(p.to_rows(), want);
        let cols = p.columns_to_rows(3, 7);
        for i in 0..n {
            assert_eq!(&cols[i * 7..i * 7 + 7], &want[i * k + 3..i * k + 10]);
        }
        assert_eq!(p.data.as_slice().as_ptr().align_offset(64), 0);
        assert_eq!((p.kp, p.panels), (64, 4));
    }

    /// `f` on a pool of `threads` threads.
    fn on_threads<R: Send>(threads: usize, f: impl FnOnce() -> R + Send) -> R {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(f)
    }

    /// `w` packed with the emulated path's f32 copy too (the other paths ignore it).
    fn pack(w: &[f32], n: usize, k: usize) -> PackedBf16 {
        PackedBf16::from_rows(w, n, k).with_f32_copy(PanelLayout::for_isa(super::super::best_isa()))
    }

    /// The emulated path is the f32 kernel on the bf16-rounded operands, bitwise (on 1 and 3
    /// threads), and without its f32 copy it runs the portable loop.
    #[test]
    fn emulated_path_is_the_f32_product_of_the_rounded_operands() {
        use super::super::packed::matmul_fused_on;
        let (m, n, k) = (45, 70, 300);
        let x = data(m * k, 12);
        let w = data(n * k, 13);
        let bias = data(n, 14);
        let ep = Epilogue {
            bias: Some(&bias),
            act: Act::Relu,
            ..Epilogue::default()
        };
        let r = |v: &f32| round_to_bf16(*v);
        let (xr, wr): (Vec<f32>, Vec<f32>) = (x.iter().map(r).collect(), w.iter().map(r).collect());
        let isa = super::super::best_isa();
        let wf = PackedMatrix::from_rows_in(&wr, n, k, PanelLayout::for_isa(isa));
        let mut want = vec![0f32; m * n];
        matmul_fused_on((isa, false), (&xr, m), &wf, &mut want, &ep);
        let p = pack(&w, n, k);
        for threads in [1, 3] {
            let mut out = vec![f32::NAN; m * n];
            on_threads(threads, || {
                matmul_bf16(MatmulPath::Emulated, isa, &x, m, &p, &mut out, &ep)
            });
            if let Some(i) = (0..m * n).find(|&i| out[i].to_bits() != want[i].to_bits()) {
                panic!("{threads} threads, element {i}: {} vs {}", out[i], want[i]);
            }
        }
        let mut portable = vec![f32::NAN; m * n];
        let bare = PackedBf16::from_rows(&w, n, k);
        matmul_bf16(MatmulPath::F32, isa, &x, m, &bare, &mut portable, &ep);
        let mut emulated_bare = vec![f32::NAN; m * n];
        matmul_bf16(MatmulPath::Emulated, isa, &x, m, &bare, &mut emulated_bare, &ep);
        assert_eq!(portable, emulated_bare);
    }

    /// Every path on this CPU (AMX, AVX512-BF16, the emulation and the portable loop) against
    /// the f64 sum of the bf16-rounded products, within f32 summation rounding, on shapes with
    /// row, column and depth tails; and the paths against each other.
    #[test]
    fn every_bf16_path_matches_the_rounded_product() {
        for &(m, n, k) in &[
            (1, 16, 32),
            (13, 33, 7),
            (45, 70, 300),
            (257, 64, 384),
            (33, 100, 65),
            (0, 8, 8),
        ] {
            let x = data(m * k, 2);
            let w = data(n * k, 3);
            let p = pack(&w, n, k);
            let (want, mag) = reference(&x, m, &w, n, k);
            for path in paths() {
                let mut out = vec![f32::NAN; m * n];
                matmul_bf16(path, Isa::Scalar, &x, m, &p, &mut out, &Epilogue::default());
                for i in 0..m * n {
                    let tol = 2.0 * (k as f64 + 2.0) * f32::EPSILON as f64 * mag[i] + 1e-30;
                    let err = (out[i] as f64 - want[i]).abs();
                    assert!(
                        err <= tol,
                        "{path:?} m={m} n={n} k={k} at {i}: {} vs {} (tol {tol:e})",
                        out[i],
                        want[i]
                    );
                }
            }
        }
    }

    /// The epilogue is the f32 kernel's: bias, residual, activation after the sum, every path,
    /// any thread count (bitwise the same result with 1 and 3 threads).
    #[test]
    fn epilogue_and_thread_count_independence() {
        // 90 columns: the last block of 32 has 26 (both store masks partial). 70 × 90 reads
        // a residual in the AVX512-BF16 tiles, 420 × 330 (past 2¹⁷ outputs) in a pass.
        for (m, n, k) in [(70, 90, 128), (420, 330, 64)] {
            epilogue_at(m, n, k);
        }
    }

    fn epilogue_at(m: usize, n: usize, k: usize) {
        let x = data(m * k, 5);
        let w = data(n * k, 6);
        let bias = data(n, 7);
        let res = data(m * n, 8);
        let p = pack(&w, n, k);
        for path in paths() {
            let mut plain = vec![0f32; m * n];
            matmul_bf16(
                path,
                Isa::Scalar,
                &x,
                m,
                &p,
                &mut plain,
                &Epilogue::default(),
            );
            // In the AVX512-BF16 tile's registers or in a pass, the same bits.
            for (with_bias, with_res) in [(true, true), (false, true), (true, false), (false, false)] {
                for act in [Act::None, Act::Relu, Act::Gelu] {
                    let ep = Epilogue {
                        accumulate: false,
                        bias: with_bias.then_some(&bias[..]),
                        residual: with_res.then_some(&res[..]),
                        act,
                    };
                    let mut want: Vec<f32> = (0..m * n)
                        .map(|i| {
                            let b = if with_bias { bias[i % n] } else { 0.0 };
                            let s = if with_bias { plain[i] + b } else { plain[i] };
                            if with_res { res[i] + s } else { s }
                        })
                        .collect();
                    match act {
                        Act::None => {}
                        Act::Relu => super::super::rows::relu_inplace(Isa::Scalar, &mut want),
                        Act::Gelu => super::super::rows::gelu_inplace(Isa::Scalar, &mut want),
                    }
                    let mut outs = Vec::new();
                    for threads in [1, 3] {
                        let mut out = vec![f32::NAN; m * n];
                        on_threads(threads, || {
                            matmul_bf16(path, Isa::Scalar, &x, m, &p, &mut out, &ep)
                        });
                        outs.push(out);
                    }
                    // A caller's own block of rows (residual in the tiles at any size).
                    let mut own = vec![f32::NAN; m * n];
                    matmul_bf16_on((path, Isa::Scalar, false), (&x, m), &p, &mut own, &ep);
                    let what = format!(
                        "{path:?} {m}×{n}×{k} {act:?} bias {with_bias} residual {with_res}"
                    );
                    assert_eq!(outs[0], want, "{what}");
                    assert_eq!(outs[1], want, "{what}, 3 threads");
                    assert_eq!(own, want, "{what}, the caller's block");
                }
            }
        }
    }
}
