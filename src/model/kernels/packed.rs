//! Linear layers with their weights packed once at load (the ViT's and the heads'
//! matrix products).
//!
//! A Linear `y = x · Wᵀ` multiplies the same weight `W` `[n, k]` with a new activation `x`
//! `[m, k]` at every call. A general gemm repacks `W` into its microkernel's panel layout at
//! every call; for the network's shapes (m = 257 tokens, or T = 2048 pairs) that repacking took
//! 22% of the ViT's time (`perf`). [`PackedMatrix`] stores `W` in that layout once:
//! panels of [`NR`] = 32 output columns, each panel `k × 32` contiguous (zero past `n`),
//! 64-byte aligned. The kernel then streams `x` in place (row-major, no packing) and `W`'s
//! panels. Inside a panel the order is the kernel's ([`PanelLayout`], chosen when the layer is
//! packed for its [`Isa`]): AVX-512 and the portable kernel read the 32 columns of each k step
//! together (`panel[p][kk][j] = W[32p + j, kk]`); AVX2, which computes one 16-column half of a
//! panel at a time, reads each half as its own contiguous run (`panel[p][j / 16][kk][j % 16]`).
//! With the 32 columns interleaved, an AVX2 half-panel of a 512-deep k-block took every other
//! 64-byte line, so its 32 KB fell into half of L1's sets. Contiguous, the products ran up to
//! 10 % faster on the Zen 3 machine of `docs/PERFORMANCE-avx2.md` (`examples/packed_gemm`, ten
//! of the network's shapes, best of 3 alternating rounds, GFLOP/s interleaved → halves: 1 thread
//! 257 × 1152 × 384 94.2 → 97.4, 257 × 384 × 1536 88.4 → 94.2, 2048 × 512 × 512 92.7 → 96.6,
//! 1024 × 2048 × 1024 83.1 → 91.2, 4096 × 128 × 128 unchanged (94.8 → 94.9); 2 threads
//! 187.6 → 194.0, 184.0 → 186.6, 185.4 → 193.1, 169.6 → 184.9, 186.3 → 185.6). Every kernel
//! reads either layout and the layout does not change a bit: the tests run each ISA on both
//! (the AVX-512 kernel's walk of the new layout could not run on that machine, which has no
//! AVX-512; its own layout's walk is the old code's constants).
//!
//! Microkernels, chosen at run time ([`Isa`]): AVX-512 — 12 rows × 32 columns in 24 `zmm`
//! accumulators; AVX2 + FMA — 6 rows × 16 columns in 12 `ymm`; portable scalar code otherwise.
//! Every output element is one sequential chain of fused multiply-adds over `kk = 0, 1, …, k−1`
//! from zero (or from the old `out` when accumulating), then `residual + (Σ + bias)` and the
//! activation ([`Epilogue`]), so **all three variants give bitwise-identical results** (tests
//! check it), and the result does not depend on the thread count or the blocking.
//!
//! Work is split into at most one task per thread (column panels first, rows when there are too
//! few panels); inside a task the loop order is 192-row block → k-block → panel → row tile, so
//! the panel's k-block stays in cache while the rows stream past it, and the block's epilogue
//! runs while it is still in cache. On AVX2 and AVX-512, a Linear without a residual adds its
//! bias and applies a ReLU in each tile's registers after the last k-block, before the store
//! (the same operations, so the same bits; a GELU still makes a pass over the finished block).
//! Measured with the product alone (AVX2, 1 thread, minimum of 60, interleaved with the pass):
//! bias + ReLU 0.364 → 0.355 ms for 1024 × 128 × 128 and 0.037 → 0.027 ms for the PointNet's
//! k = 3 first layer; AVX-512 on the Zen 5 (best of each, alternating call by call, 1 / 2
//! threads): 4096 × 128 × 128 0.902 → 0.846 / 0.480 → 0.421 ms, 1024 × 128 × 3 0.031 → 0.014 /
//! 0.051 → 0.031 ms, 2048 × 512 × 512 6.51 → 6.24 / 5.68 → 5.56 ms. A residual is added in the
//! AVX-512 tiles (f32 and AVX512-BF16, `residual + (Σ + bias)`, the pass's order) only where it
//! is likely in cache ([`residual_cached`]: a caller's own block of rows, or at most 2¹⁷
//! values, with k ≥ 64); elsewhere, and always on AVX2, it stays in the pass. On AVX2 (Zen 3)
//! the tiles were slower for every residual, also with its rows prefetched (2048 × 512 × 512:
//! 11.6–12.5 → 11.8–13.2 ms; 180 × 512 × 512: 0.98 → 1.02–1.04). On the Zen 5, best of 400
//! calls alternating call by call, pass → tiles: a residual from memory, 2048 × 512 × 512, was
//! slower (+6 / +10 % f32 at 2 / 1 threads, +9 / +17 % bf16; prefetching its rows at the tile's
//! start did not help), so it stays in the pass; a cached one was as fast or faster (192 × 512
//! × 512 on one thread's block −0.1 to −1.2 %, 257 × 384 × 384 −1 to −6 %). The network's
//! stages, golden weights, best of 40 calls alternating both ways, 2 threads, f32 and bf16,
//! over 10 runs (5 before the `k ≥ 64` condition, 5 after): the PointNet −0.8 to −4.9 %
//! (faster in every run), the box head −3.8 to +1.2 %, DINOv2 −3.5 to +1.7 %, and after the
//! condition one NOCS evaluation −4.2 to +3.4 % (the host's noise is about ±4 %: two identical
//! arms read −3.8 %). Before it one NOCS evaluation was 2.7–4.3 % slower (3 runs): its k = 6
//! first layers read their residual (the pair part) from memory.
//!
//! AVX-512: k-blocks of 4096, so every layer of the network is one block (its panel slice, up
//! to 2051 × 32 values = 256 KB, in L2) and each 12-row tile over the panel's 32 columns is
//! summed in registers over the whole k and stored once. Blocks of 256 (a 32 KB slice in L1)
//! stored and reloaded each tile k / 256 times; on the Zen 5 machine of
//! `docs/PERFORMANCE-avx512-bf16.md` one block was as fast or faster on every shape with
//! k > 256 (a probe alternating both depths call by call in one process, best GFLOP/s, 1 / 2
//! threads: 2048 × 512 × 512 181 → 191 / 322 → 324, 2048 × 512 × 2051 165 → 176 / 296 → 326,
//! 1024 × 2048 × 1024 134 → 166 / 193 → 210, 257 × 1536 × 384 189 → 201 / 327 → 350) and no
//! slower on the rest. AVX2: k-blocks of 512, and each 16-column half of the panel passes every
//! 6-row tile before the other half; on the Zen 3 machine of `docs/PERFORMANCE-avx2.md` that was
//! 3 % faster at 1 thread and 5 % at 2 (sum over the network's shapes, interleaved in one
//! process) than 256 with both halves per tile (presumably the longer unbroken streams over each
//! row of `x` and the fewer reloads of the output tile; not measured apart). Neither changes a
//! bit: every output is the same chain whatever the blocking.

use rayon::prelude::*;

use super::simd::Isa;
use super::{Act, SendPtr};

/// Output columns per packed panel.
pub const NR: usize = 32;
/// Depth of one k-block for the AVX-512 and portable kernels: every layer of the network
/// (k ≤ 2051) in one block, its panel slice (≤ 512 KB) in L2 (module docs).
const KC: usize = 4096;
/// Depth of one k-block for the AVX2 kernel (module docs).
const KC256: usize = 512;
/// Rows per AVX-512 microkernel call.
const MR512: usize = 12;
/// Rows per AVX2 microkernel call.
const MR256: usize = 6;
/// Rows per L2 block of `x` (a multiple of every microkernel's rows).
const MC: usize = 192;
/// Below this many multiply-adds a product runs on the calling thread.
pub(super) const PAR_MIN_FLOPS: usize = 1 << 18;

/// A weight matrix `W` `[n, k]` (PyTorch's Linear layout) stored as 64-byte aligned panels of
/// [`NR`] columns.
#[derive(Clone)]
pub struct PackedMatrix {
    n: usize,
    k: usize,
    layout: PanelLayout,
    /// Backing store; the panels start at `offset` (for 64-byte alignment).
    buf: Vec<f32>,
    offset: usize,
}

impl std::fmt::Debug for PackedMatrix {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "PackedMatrix[{}×{}, {:?}]", self.n, self.k, self.layout)
    }
}

/// The order of the `k × 32` values inside one panel. Every kernel reads either layout and
/// gives the same bits with both; each ISA has the one its kernel streams fastest (module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PanelLayout {
    /// `panel[kk][j]`: the 32 columns of each k step together (the AVX-512 kernel's two
    /// 16-column vectors per step, one 128-byte run).
    Interleaved,
    /// `panel[j / 16][kk][j % 16]`: each 16-column half contiguous over k (the AVX2 kernel's
    /// half-panel, one unbroken stream).
    Halves,
}

impl PanelLayout {
    /// The layout `isa`'s kernel reads fastest.
    pub fn for_isa(isa: Isa) -> Self {
        match isa {
            Isa::Avx2 => PanelLayout::Halves,
            Isa::Avx512 | Isa::Scalar => PanelLayout::Interleaved,
        }
    }

    /// Position of `W[32p + j, kk]` inside panel `p` (`j < 32`), for panels of depth `k`.
    fn index(self, k: usize, kk: usize, j: usize) -> usize {
        match self {
            PanelLayout::Interleaved => kk * NR + j,
            PanelLayout::Halves => (j / 16) * k * 16 + kk * 16 + j % 16,
        }
    }

    /// Where k-block `kb` starts inside a panel of depth `k`, for column half 0: the offset of
    /// its first value, the distance from there to half 1's first value, and the step from one
    /// `kk` to the next (within a half, the 16 columns are consecutive).
    fn walk(self, k: usize, kb: usize) -> (usize, usize, usize) {
        match self {
            PanelLayout::Interleaved => (kb * NR, 16, NR),
            PanelLayout::Halves => (kb * 16, k * 16, 16),
        }
    }
}

impl PackedMatrix {
    /// Packs `w` (row-major `[n, k]`, `w.len() == n·k`) in the layout of the machine's best
    /// kernel ([`PanelLayout::for_isa`] of [`super::simd::best_isa`]).
    ///
    /// # Panics
    /// If `w.len() != n·k` (a programming error: the loader checks shapes first).
    pub fn from_rows(w: &[f32], n: usize, k: usize) -> Self {
        Self::from_rows_in(w, n, k, PanelLayout::for_isa(super::simd::best_isa()))
    }

    /// Packs `w` (row-major `[n, k]`) in `layout`.
    ///
    /// # Panics
    /// If `w.len() != n·k`.
    pub fn from_rows_in(w: &[f32], n: usize, k: usize, layout: PanelLayout) -> Self {
        assert_eq!(
            w.len(),
            n * k,
            "PackedMatrix::from_rows: {} ≠ {n}·{k}",
            w.len()
        );
        let panels = n.div_ceil(NR);
        let len = panels * k * NR;
        let mut buf = vec![0f32; len + 16];
        let offset = buf.as_ptr().align_offset(64).min(16);
        {
            let data = &mut buf[offset..offset + len];
            for (p, panel) in data
                .chunks_exact_mut((k * NR).max(1))
                .enumerate()
                .take(panels)
            {
                for j in 0..NR.min(n - p * NR) {
                    let row = &w[(p * NR + j) * k..(p * NR + j + 1) * k];
                    for (kk, v) in row.iter().enumerate() {
                        panel[layout.index(k, kk, j)] = *v;
                    }
                }
            }
        }
        PackedMatrix {
            n,
            k,
            layout,
            buf,
            offset,
        }
    }

    /// The panel layout.
    pub fn layout(&self) -> PanelLayout {
        self.layout
    }

    /// Output width `n`.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Input width `k`.
    pub fn k(&self) -> usize {
        self.k
    }

    fn data(&self) -> &[f32] {
        &self.buf[self.offset..self.offset + self.n.div_ceil(NR) * self.k * NR]
    }

    /// The matrix back in row-major `[n, k]`.
    pub fn to_rows(&self) -> Vec<f32> {
        self.columns_to_rows(0, self.k)
    }

    /// Columns `[start, start + len)` of `W` as row-major `[n, len]`.
    ///
    /// # Panics
    /// If the range is past `k`.
    pub fn columns_to_rows(&self, start: usize, len: usize) -> Vec<f32> {
        assert!(
            start + len <= self.k,
            "columns {start}+{len} past k = {}",
            self.k
        );
        let data = self.data();
        let mut out = vec![0f32; self.n * len];
        for i in 0..self.n {
            let (p, j) = (i / NR, i % NR);
            for c in 0..len {
                out[i * len + c] = data[p * self.k * NR + self.layout.index(self.k, start + c, j)];
            }
        }
        out
    }
}

/// `out[i, j] = out[i, j]·[accumulate] + Σ_kk x[i, kk] · W[j, kk]` for `x` row-major `[m, k]`
/// and `out` row-major `[m, n]`. With `accumulate == false` the old contents of `out` are
/// ignored. Threads: rayon's pool (one task per thread at most).
///
/// # Panics
/// If `x.len() != m·k` or `out.len() != m·n` (programming errors; callers check shapes).
pub fn matmul(isa: Isa, x: &[f32], m: usize, w: &PackedMatrix, out: &mut [f32], accumulate: bool) {
    let ep = Epilogue {
        accumulate,
        ..Epilogue::default()
    };
    matmul_fused(isa, x, m, w, out, &ep)
}

/// What a fused Linear does around its product, inside each task's cache-resident block (no
/// separate passes over the output): `out = act(residual + (Σ + bias))` with either part
/// optional, or `out += Σ` when `accumulate`.
#[derive(Clone, Copy, Debug)]
pub struct Epilogue<'a> {
    /// Start from the old contents of `out` (then `bias` and `residual` must be `None`).
    pub accumulate: bool,
    /// `[n]`.
    pub bias: Option<&'a [f32]>,
    /// `[m, n]` row-major.
    pub residual: Option<&'a [f32]>,
    /// Applied to the final sums.
    pub act: Act,
}

impl Default for Epilogue<'_> {
    /// Plain product: no accumulate, bias, residual or activation.
    fn default() -> Self {
        Epilogue {
            accumulate: false,
            bias: None,
            residual: None,
            act: Act::None,
        }
    }
}

impl Epilogue<'_> {
    /// Whether a tile can apply this epilogue's bias and ReLU to its sums in registers before its
    /// store (what [`Self::after_tile`] leaves is then a GELU at most): no accumulate, no
    /// residual, and a bias or a ReLU to apply.
    pub(super) fn bias_relu_in_tile(&self) -> bool {
        !self.accumulate && self.residual.is_none() && (self.bias.is_some() || self.act == Act::Relu)
    }

    /// Whether an AVX-512 tile (f32 or AVX512-BF16) applies this epilogue's bias, residual and
    /// ReLU in its registers: [`Self::bias_relu_in_tile`], or a residual (with or without the
    /// others).
    pub(super) fn in_tile_avx512(&self, residual_cached: bool) -> bool {
        self.bias_relu_in_tile()
            || (!self.accumulate && self.residual.is_some() && residual_cached)
    }

    /// What is left once a tile applied the bias, the residual and a ReLU in its registers: a
    /// GELU, if any.
    pub(super) fn after_tile(&self) -> Self {
        Epilogue {
            act: if self.act == Act::Gelu { Act::Gelu } else { Act::None },
            ..Epilogue::default()
        }
    }

    /// The part a tile applies in its registers, for the tile whose first column is `col`: the
    /// bias and the residual (of row 0, [`TileEpilogue::rows_down`]) from that column, and the
    /// ReLU.
    #[cfg(target_arch = "x86_64")]
    pub(super) fn tile_part(&self, col: usize) -> TileEpilogue<'_> {
        TileEpilogue {
            bias: self.bias.map(|b| &b[col..]),
            relu: self.act == Act::Relu,
            residual: self.residual.map(|r| (r[col..].as_ptr(), r.len() - col)),
        }
    }
}

/// Whether the AVX-512 tiles read a product's residual themselves, at their end, rather than
/// leave it to a pass over each finished block: when it is likely still in cache (a caller's own
/// block of rows, `!parallel`, which the same task produced just before; or at most 2¹⁷ values,
/// 512 KB, in all) and each tile is long enough (`k ≥ 64`) for its loads to hide. A residual
/// from memory streams faster in the pass (module docs).
pub(super) fn residual_cached(parallel: bool, (m, n, k): (usize, usize, usize)) -> bool {
    k >= 64 && (!parallel || m * n <= 1 << 17)
}

/// What a tile applies to its sums in registers before its store (the f32 AVX2 and AVX-512
/// tiles after their last k-block, the AVX512-BF16 tile): `residual + (Σ + bias)`, then a ReLU,
/// the operations of [`finish_rows`] (so the same bits), without a second pass over the block.
/// Only the AVX-512 tiles get a residual.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy, Debug)]
pub(super) struct TileEpilogue<'a> {
    /// From the tile's first column: at least its columns.
    pub bias: Option<&'a [f32]>,
    pub relu: bool,
    /// The residual from the tile's first column of row 0 (pointer, values left from it): row
    /// `r` of the tile starts `r·ldc` values on ([`Self::apply_avx512`]). The AVX2 tiles never
    /// get one.
    pub residual: Option<(*const f32, usize)>,
}

#[cfg(target_arch = "x86_64")]
impl TileEpilogue<'_> {
    /// Nothing to apply (what the plain kernel is passed).
    pub(super) const NONE: Self = TileEpilogue {
        bias: None,
        relu: false,
        residual: None,
    };

    /// This epilogue for the tile whose first row is `r` rows below the one it was built for (the
    /// residual moves on `r` rows of `ld` values).
    #[inline(always)]
    pub(super) fn rows_down(self, r: usize, ld: usize) -> Self {
        TileEpilogue {
            residual: self.residual.map(|(p, len)| {
                assert!(r * ld <= len, "residual row {r} past its end");
                // SAFETY: in bounds (just checked).
                (unsafe { p.add(r * ld) }, len - r * ld)
            }),
            ..self
        }
    }

    /// Applies this to the sums of an AVX-512 tile of `R` rows × 32 columns (`acc0`: columns
    /// 0–15, `acc1`: 16–31; `m0`, `m1` mask the tile's valid columns), in registers: the f32
    /// AVX-512 and the AVX512-BF16 kernel call it after their last product, before the store.
    ///
    /// # Safety
    /// Only inlined into a function compiled with AVX-512F; the bias holds the tile's columns.
    #[inline(always)]
    pub(super) unsafe fn apply_avx512<const R: usize>(
        &self,
        (acc0, acc1): (&mut [std::arch::x86_64::__m512; 12], &mut [std::arch::x86_64::__m512; 12]),
        (m0, m1): (std::arch::x86_64::__mmask16, std::arch::x86_64::__mmask16),
        ldc: usize,
    ) {
        use std::arch::x86_64::*;
        // SAFETY: the caller's contract (AVX-512F, a bias at least as long as the tile's columns;
        // the masked loads read only those).
        unsafe {
            if let Some(bias) = self.bias {
                let v0 = _mm512_maskz_loadu_ps(m0, bias.as_ptr());
                let v1 = _mm512_maskz_loadu_ps(m1, bias.as_ptr().wrapping_add(16));
                for r in 0..R {
                    acc0[r] = _mm512_add_ps(acc0[r], v0);
                    acc1[r] = _mm512_add_ps(acc1[r], v1);
                }
            }
            if let Some((res, _)) = self.residual {
                // `residual + (Σ + bias)`, the order of `finish_rows`.
                for r in 0..R {
                    let v0 = _mm512_maskz_loadu_ps(m0, res.add(r * ldc));
                    let v1 = _mm512_maskz_loadu_ps(m1, res.add(r * ldc + 16));
                    acc0[r] = _mm512_add_ps(v0, acc0[r]);
                    acc1[r] = _mm512_add_ps(v1, acc1[r]);
                }
            }
            if self.relu {
                // max(0, x) keeps a NaN (the second operand) and -0, as `relu_inplace` does.
                let zero = _mm512_setzero_ps();
                for r in 0..R {
                    acc0[r] = _mm512_max_ps(zero, acc0[r]);
                    acc1[r] = _mm512_max_ps(zero, acc1[r]);
                }
            }
        }
    }
}

/// `out = act(residual + (x · Wᵀ + bias))` as the [`Epilogue`] says. `out` is `[m, n]` and fully
/// overwritten (read only when `ep.accumulate`).
///
/// # Panics
/// On mismatched lengths, or `accumulate` together with a bias or residual (programming
/// errors; callers check shapes).
pub fn matmul_fused(
    isa: Isa,
    x: &[f32],
    m: usize,
    w: &PackedMatrix,
    out: &mut [f32],
    ep: &Epilogue,
) {
    matmul_fused_on((isa, true), (x, m), w, out, ep)
}

/// [`matmul_fused`], on rayon's pool when `parallel`, else on the calling thread alone (for
/// callers that already run one task per block of rows). The same result either way: it does
/// not depend on the split.
pub fn matmul_fused_on(
    (isa, parallel): (Isa, bool),
    (x, m): (&[f32], usize),
    w: &PackedMatrix,
    out: &mut [f32],
    ep: &Epilogue,
) {
    let (n, k) = (w.n, w.k);
    assert_eq!(x.len(), m * k, "packed matmul: x has {} ≠ {m}·{k}", x.len());
    assert_eq!(
        out.len(),
        m * n,
        "packed matmul: out has {} ≠ {m}·{n}",
        out.len()
    );
    assert!(
        !(ep.accumulate && (ep.bias.is_some() || ep.residual.is_some())),
        "packed matmul: accumulate excludes bias / residual"
    );
    if let Some(b) = ep.bias {
        assert_eq!(b.len(), n, "packed matmul: bias has {} ≠ {n}", b.len());
    }
    if let Some(r) = ep.residual {
        assert_eq!(
            r.len(),
            m * n,
            "packed matmul: residual has {} ≠ {m}·{n}",
            r.len()
        );
    }
    if m == 0 || n == 0 {
        return;
    }
    let isa = if isa.supported() { isa } else { Isa::Scalar };
    let panels = n.div_ceil(NR);
    let threads = rayon::current_num_threads().max(1);
    let (pt, rt) = if m * n * k.max(1) < PAR_MIN_FLOPS || threads == 1 || !parallel {
        (1, 1)
    } else {
        split(threads, panels, m.div_ceil(mr(isa)))
    };
    let res_cached = residual_cached(parallel, (m, n, k));
    let out_ptr = SendPtr(out.as_mut_ptr());
    let run = |t: usize| {
        let (pi, ri) = (t % pt, t / pt);
        let p0 = panels * pi / pt;
        let p1 = panels * (pi + 1) / pt;
        let mrows = mr(isa);
        let blocks = m.div_ceil(mrows);
        let r0 = (blocks * ri / rt) * mrows;
        let r1 = ((blocks * (ri + 1) / rt) * mrows).min(m);
        // SAFETY: task t writes only rows r0..r1 × panel columns p0·NR..min(p1·NR, n) of
        // `out`, disjoint from every other task's region (the (pi, ri) grid partitions it), and
        // `out` outlives the parallel loop. x, the panels, bias and residual are only read.
        unsafe { task((isa, res_cached), x, k, w, out_ptr, n, (r0, r1), (p0, p1), ep) }
    };
    if pt * rt == 1 {
        run(0);
    } else {
        (0..pt * rt).into_par_iter().for_each(run);
    }
}

/// The (panel groups, row groups) grid for `threads` tasks: panels when they divide well,
/// otherwise rows, otherwise whatever is larger.
pub(super) fn split(threads: usize, panels: usize, row_blocks: usize) -> (usize, usize) {
    if panels >= threads && (panels.is_multiple_of(threads) || panels >= 4 * threads) {
        (threads, 1)
    } else if row_blocks >= threads {
        (1, threads)
    } else {
        (panels.min(threads).max(1), 1)
    }
}

fn mr(isa: Isa) -> usize {
    match isa {
        Isa::Avx512 => MR512,
        Isa::Avx2 => MR256,
        Isa::Scalar => 4,
    }
}

/// One task: rows `r0..r1`, panels `p0..p1`, in blocks of `mc` rows: the block's initial values
/// (bias / residual), then its k-blocks, then its activation, while the block is in cache.
///
/// # Safety
/// `out` must address an `[m, n]` row-major buffer with `m ≥ r1`, not written elsewhere in this
/// region meanwhile; `x` is `[m, k]`.
#[allow(clippy::too_many_arguments)]
unsafe fn task(
    (isa, res_cached): (Isa, bool),
    x: &[f32],
    k: usize,
    w: &PackedMatrix,
    out: SendPtr,
    n: usize,
    (r0, r1): (usize, usize),
    (p0, p1): (usize, usize),
    ep: &Epilogue,
) {
    let data = w.data();
    let mrows = mr(isa);
    let (col0, col1) = (p0 * NR, (p1 * NR).min(n));
    // SAFETY (every `row` below): row r, columns col0..col1 belong to this task (see the caller).
    let row =
        |r: usize| unsafe { std::slice::from_raw_parts_mut(out.0.add(r * n + col0), col1 - col0) };
    for c0 in (r0..r1).step_by(MC) {
        let c1 = (c0 + MC).min(r1);
        if k == 0 && !ep.accumulate {
            for r in c0..c1 {
                row(r).fill(0.0);
            }
        }
        let kc_max = if isa == Isa::Avx2 { KC256 } else { KC };
        // AVX2 and AVX-512 add the bias and apply a ReLU in the tile's registers after its last
        // k-block (the operations and order of `finish_rows`, so the same bits); AVX-512 also
        // adds a residual there when it is likely in cache (`residual_cached`), AVX2 never.
        // Everything else (a GELU, a residual from memory) is a pass over the finished block
        // (module docs).
        let in_tile = k > 0
            && match isa {
                Isa::Avx512 => ep.in_tile_avx512(res_cached),
                Isa::Avx2 => ep.bias_relu_in_tile(),
                Isa::Scalar => false,
            };
        for kb in (0..k).step_by(kc_max) {
            let kc = kc_max.min(k - kb);
            let load = ep.accumulate || kb > 0;
            let last = kb + kc == k;
            let (start, h1, step) = w.layout.walk(k, kb);
            for p in p0..p1 {
                let cols = NR.min(n - p * NR);
                // From half 0's first value of this k-block to the panel's end.
                let panel = &data[p * k * NR + start..(p + 1) * k * NR];
                // AVX2 tiles are 16 columns wide: one half-panel after the other (module docs).
                let halves = if isa == Isa::Avx2 { cols.div_ceil(16) } else { 1 };
                for half in 0..halves {
                    // The bias and ReLU in the tiles' registers, after the last k-block, from
                    // this half-panel's first column (AVX-512 tiles span the whole panel: half 0).
                    #[cfg(target_arch = "x86_64")]
                    let tile_ep = (in_tile && last).then(|| ep.tile_part(p * NR + 16 * half));
                    let mut r = c0;
                    while r < c1 {
                        let rows = mrows.min(c1 - r);
                        let a = &x[r * k + kb..];
                        // SAFETY: rows r..r+rows, columns p·NR..p·NR+cols are inside `out` (see
                        // the caller); `a` holds rows·k − kb ≥ (rows−1)·k + kc elements from its
                        // start; `panel` holds, for both halves (`h1` apart), kc steps of
                        // `step` (the layout's walk of this k-block, inside the panel); the ISA
                        // was checked as supported by `matmul_fused`; `half < cols.div_ceil(16)`.
                        unsafe {
                            let c = out.0.add(r * n + p * NR);
                            match isa {
                                #[cfg(target_arch = "x86_64")]
                                Isa::Avx512 => x86::tile_avx512(
                                    rows,
                                    kc,
                                    a,
                                    k,
                                    (panel, h1, step),
                                    c,
                                    n,
                                    cols,
                                    (load, tile_ep.map(|e| e.rows_down(r, n))),
                                ),
                                #[cfg(target_arch = "x86_64")]
                                Isa::Avx2 => x86::tile_avx2(
                                    (rows, half),
                                    kc,
                                    a,
                                    k,
                                    (panel, h1, step),
                                    c,
                                    n,
                                    cols,
                                    (load, tile_ep),
                                ),
                                _ => tile_scalar(
                                    rows,
                                    kc,
                                    a,
                                    k,
                                    (panel, h1, step),
                                    c,
                                    n,
                                    cols,
                                    load,
                                ),
                            }
                        }
                        r += rows;
                    }
                }
            }
        }
        // Only a GELU is left where the bias, residual and ReLU were applied in the tiles.
        let rest = if in_tile { ep.after_tile() } else { *ep };
        // SAFETY: rows c0..c1, columns col0..col1 are this task's (see the caller).
        unsafe { finish_rows(isa, out, n, (c0, c1), (col0, col1), &rest) };
    }
}

/// A block's epilogue, after its product is complete in `out`: `residual + (Σ + bias)` then the
/// activation, on rows `c0..c1`, columns `col0..col1` (shared by the f32 and bf16 kernels).
///
/// The product was summed from zero (one chain per element); the bias and residual are added
/// once at the end, in torch's order `residual + (Σ + bias)`: accumulating onto a large residual
/// would round every term at the residual's magnitude.
///
/// # Safety
/// `out` addresses an `[m, n]` row-major buffer with `m ≥ c1`, and no other thread touches
/// this region meanwhile.
pub(super) unsafe fn finish_rows(
    isa: Isa,
    out: SendPtr,
    n: usize,
    (c0, c1): (usize, usize),
    (col0, col1): (usize, usize),
    ep: &Epilogue,
) {
    if ep.bias.is_none() && ep.residual.is_none() && ep.act == Act::None {
        return;
    }
    // SAFETY: rows c0..c1, columns col0..col1 of `out` belong to the caller (its contract).
    let mut rows = unsafe { super::rows::BlockRows::new(out.0, n) };
    super::rows::finish_block(
        isa,
        &mut rows,
        (c0, c1),
        (col0, col1),
        (ep.residual, ep.bias),
        ep.act,
    );
}

/// Portable tile: `rows × cols` outputs, each a sequential FMA chain over `kc`. `b` walks the
/// panel's k-block: column `j` of step `kk` at `b[(j / 16)·h1 + kk·step + j % 16]`
/// ([`PanelLayout`]).
///
/// # Safety
/// `c` addresses `rows` rows of `cols` elements with row stride `ldc`.
#[allow(clippy::too_many_arguments)]
unsafe fn tile_scalar(
    rows: usize,
    kc: usize,
    a: &[f32],
    lda: usize,
    (b, h1, step): (&[f32], usize, usize),
    c: *mut f32,
    ldc: usize,
    cols: usize,
    load: bool,
) {
    for r in 0..rows {
        let ar = &a[r * lda..r * lda + kc];
        for j in 0..cols {
            // SAFETY: (r, j) is inside the tile the caller guarantees.
            let cp = unsafe { c.add(r * ldc + j) };
            // SAFETY: as above.
            let mut acc = if load { unsafe { *cp } } else { 0.0 };
            for (kk, av) in ar.iter().enumerate() {
                acc = av.mul_add(b[(j / 16) * h1 + kk * step + j % 16], acc);
            }
            // SAFETY: as above.
            unsafe { *cp = acc };
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use super::TileEpilogue;

    /// AVX-512 tile of up to 12 rows × 32 columns (`b` walked as in [`super::tile_scalar`]).
    ///
    /// # Safety
    /// The CPU supports AVX-512F; as [`super::tile_scalar`] otherwise.
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn tile_avx512(
        rows: usize,
        kc: usize,
        a: &[f32],
        lda: usize,
        (b, h1, step): (&[f32], usize, usize),
        c: *mut f32,
        ldc: usize,
        cols: usize,
        (load, ep): (bool, Option<TileEpilogue>),
    ) {
        if let Some(e) = &ep {
            debug_assert!(e.bias.is_none_or(|b| b.len() >= cols));
        }
        let b = (b.as_ptr(), h1, step);
        // SAFETY: forwarded; each instantiation reads `rows` rows of `a` and writes `rows` rows.
        unsafe {
            macro_rules! go {
                ($($r:literal),*) => {
                    match rows {
                        $($r => match ep {
                            // The epilogue as its own instantiation, as on AVX2.
                            Some(e) => kernel512::<$r, true>(kc, a.as_ptr(), lda, b, c, ldc, cols, (load, e)),
                            None => kernel512::<$r, false>(kc, a.as_ptr(), lda, b, c, ldc, cols, (load, TileEpilogue::NONE)),
                        },)*
                        _ => unreachable!("tile rows {rows}"),
                    }
                };
            }
            go!(1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12)
        }
    }

    #[target_feature(enable = "avx512f,avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn kernel512<const R: usize, const E: bool>(
        kc: usize,
        a: *const f32,
        lda: usize,
        (b, h1, step): (*const f32, usize, usize),
        c: *mut f32,
        ldc: usize,
        cols: usize,
        (load, ep): (bool, TileEpilogue),
    ) {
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
        // Fixed 12-slot arrays indexed only by literals (the macro below unrolls the rows), so
        // the accumulators live in registers; rows ≥ R are dead code after monomorphization.
        let mut acc0 = [_mm512_setzero_ps(); 12];
        let mut acc1 = [_mm512_setzero_ps(); 12];
        // SAFETY: the caller guarantees the tile's rows/columns and kc·NR panel values.
        unsafe {
            if load {
                for r in 0..R {
                    acc0[r] = _mm512_maskz_loadu_ps(m0, c.add(r * ldc));
                    acc1[r] = _mm512_maskz_loadu_ps(m1, c.add(r * ldc + 16));
                }
            }
            // Rows 0, 3, 6, 9 as base pointers, the others one or two strides past one of them
            // (x86 base + index·{1,2} addressing: no address arithmetic per broadcast).
            let mut p0 = a;
            let mut p3 = if R > 3 { a.add(3 * lda) } else { a };
            let mut p6 = if R > 6 { a.add(6 * lda) } else { a };
            let mut p9 = if R > 9 { a.add(9 * lda) } else { a };
            let mut bp = b;
            for _ in 0..kc {
                let b0 = _mm512_loadu_ps(bp);
                let b1 = _mm512_loadu_ps(bp.add(h1));
                macro_rules! row {
                    ($r:literal, $p:ident, $o:literal) => {
                        if $r < R {
                            let av = _mm512_set1_ps(*$p.add($o * lda));
                            acc0[$r] = _mm512_fmadd_ps(av, b0, acc0[$r]);
                            acc1[$r] = _mm512_fmadd_ps(av, b1, acc1[$r]);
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
                bp = bp.add(step);
            }
            // `E` false: the plain kernel, `ep` unused.
            if E {
                ep.apply_avx512::<R>((&mut acc0, &mut acc1), (m0, m1), ldc);
            }
            for r in 0..R {
                _mm512_mask_storeu_ps(c.add(r * ldc), m0, acc0[r]);
                _mm512_mask_storeu_ps(c.add(r * ldc + 16), m1, acc1[r]);
            }
        }
    }

    /// AVX2 tile of up to 6 rows × the 16 columns of one half-panel (`half` 0: columns 0–15 of
    /// the panel, 1: 16–31; `cols` counts the panel's columns).
    ///
    /// # Safety
    /// The CPU supports AVX2 + FMA; as [`super::tile_scalar`] otherwise.
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn tile_avx2(
        (rows, half): (usize, usize),
        kc: usize,
        a: &[f32],
        lda: usize,
        (b, h1, step): (&[f32], usize, usize),
        c: *mut f32,
        ldc: usize,
        cols: usize,
        (load, ep): (bool, Option<TileEpilogue>),
    ) {
        let hc = cols.saturating_sub(16 * half).min(16);
        if hc == 0 {
            return;
        }
        if let Some(e) = &ep {
            debug_assert!(e.bias.is_none_or(|b| b.len() >= hc));
            debug_assert!(e.residual.is_none(), "the AVX2 tiles add no residual");
        }
        // SAFETY: forwarded, shifted to the half's columns.
        unsafe {
            let (bp, cp) = (b.as_ptr().add(h1 * half), c.add(16 * half));
            macro_rules! go {
                ($($r:literal),*) => {
                    match rows {
                        $($r => match ep {
                            // The epilogue as its own instantiation: the plain kernel's code is
                            // exactly the one without it (a runtime option slowed it 2–4 %).
                            Some(e) => kernel256::<$r, true>(kc, a.as_ptr(), lda, (bp, step), cp, ldc, hc, (load, e)),
                            None => kernel256::<$r, false>(kc, a.as_ptr(), lda, (bp, step), cp, ldc, hc, (load, TileEpilogue::NONE)),
                        },)*
                        _ => unreachable!("tile rows {rows}"),
                    }
                };
            }
            go!(1, 2, 3, 4, 5, 6)
        }
    }

    /// Columns `0..cols` (≤ 16) at `p` as two vectors, zero past `cols`.
    ///
    /// # Safety
    /// `p` addresses `cols` readable f32; the CPU supports AVX2.
    #[inline(always)]
    unsafe fn load16(p: *const f32, cols: usize) -> (__m256, __m256) {
        // SAFETY: the caller's contract; a partial tile goes through a zero-padded copy.
        unsafe {
            if cols == 16 {
                (_mm256_loadu_ps(p), _mm256_loadu_ps(p.add(8)))
            } else {
                let mut tmp = [0f32; 16];
                std::ptr::copy_nonoverlapping(p, tmp.as_mut_ptr(), cols);
                (_mm256_loadu_ps(tmp.as_ptr()), _mm256_loadu_ps(tmp.as_ptr().add(8)))
            }
        }
    }

    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn kernel256<const R: usize, const E: bool>(
        kc: usize,
        a: *const f32,
        lda: usize,
        (b, step): (*const f32, usize),
        c: *mut f32,
        ldc: usize,
        cols: usize,
        (load, ep): (bool, TileEpilogue),
    ) {
        let mut acc0 = [_mm256_setzero_ps(); 6];
        let mut acc1 = [_mm256_setzero_ps(); 6];
        let mut tmp = [0f32; 16];
        // SAFETY: the caller guarantees the tile's rows/columns and kc·NR panel values; partial
        // column tiles go through `tmp`.
        unsafe {
            if load {
                for r in 0..R {
                    if cols == 16 {
                        acc0[r] = _mm256_loadu_ps(c.add(r * ldc));
                        acc1[r] = _mm256_loadu_ps(c.add(r * ldc + 8));
                    } else {
                        tmp = [0f32; 16];
                        std::ptr::copy_nonoverlapping(c.add(r * ldc), tmp.as_mut_ptr(), cols);
                        acc0[r] = _mm256_loadu_ps(tmp.as_ptr());
                        acc1[r] = _mm256_loadu_ps(tmp.as_ptr().add(8));
                    }
                }
            }
            let mut p0 = a;
            let mut p3 = if R > 3 { a.add(3 * lda) } else { a };
            let mut bp = b;
            for _ in 0..kc {
                let b0 = _mm256_loadu_ps(bp);
                let b1 = _mm256_loadu_ps(bp.add(8));
                macro_rules! row {
                    ($r:literal, $p:ident, $o:literal) => {
                        if $r < R {
                            let av = _mm256_set1_ps(*$p.add($o * lda));
                            acc0[$r] = _mm256_fmadd_ps(av, b0, acc0[$r]);
                            acc1[$r] = _mm256_fmadd_ps(av, b1, acc1[$r]);
                        }
                    };
                }
                row!(0, p0, 0);
                row!(1, p0, 1);
                row!(2, p0, 2);
                row!(3, p3, 0);
                row!(4, p3, 1);
                row!(5, p3, 2);
                p0 = p0.add(1);
                p3 = p3.add(1);
                bp = bp.add(step);
            }
            // `E` false: the plain kernel, `ep` unused (its own instantiation: a runtime test in
            // every call slowed the plain products 2–4 %).
            if E {
                let bias = ep.bias.map(|bv| load16(bv.as_ptr(), cols));
                let zero = _mm256_setzero_ps();
                for r in 0..R {
                    let (mut v0, mut v1) = (acc0[r], acc1[r]);
                    if let Some((b0, b1)) = bias {
                        v0 = _mm256_add_ps(v0, b0);
                        v1 = _mm256_add_ps(v1, b1);
                    }
                    if ep.relu {
                        // NaN stays NaN and −0.0 stays −0.0, as `relu_avx2`.
                        v0 = _mm256_max_ps(zero, v0);
                        v1 = _mm256_max_ps(zero, v1);
                    }
                    acc0[r] = v0;
                    acc1[r] = v1;
                }
            }
            for r in 0..R {
                if cols == 16 {
                    _mm256_storeu_ps(c.add(r * ldc), acc0[r]);
                    _mm256_storeu_ps(c.add(r * ldc + 8), acc1[r]);
                } else {
                    _mm256_storeu_ps(tmp.as_mut_ptr(), acc0[r]);
                    _mm256_storeu_ps(tmp.as_mut_ptr().add(8), acc1[r]);
                    std::ptr::copy_nonoverlapping(tmp.as_ptr(), c.add(r * ldc), cols);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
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

    /// Sequential FMA chains, the exact semantics every variant must reproduce.
    fn reference(x: &[f32], m: usize, w: &[f32], n: usize, k: usize, init: &[f32]) -> Vec<f32> {
        let mut out = init.to_vec();
        for i in 0..m {
            for j in 0..n {
                let mut acc = out[i * n + j];
                for kk in 0..k {
                    acc = x[i * k + kk].mul_add(w[j * k + kk], acc);
                }
                out[i * n + j] = acc;
            }
        }
        out
    }

    const LAYOUTS: [PanelLayout; 2] = [PanelLayout::Interleaved, PanelLayout::Halves];

    #[test]
    fn pack_roundtrip_and_columns() {
        let (n, k) = (37, 5);
        let w = data(n * k, 1);
        for layout in LAYOUTS {
            let p = PackedMatrix::from_rows_in(&w, n, k, layout);
            assert_eq!(p.layout(), layout);
            assert_eq!(p.to_rows(), w, "{layout:?}");
            let cols = p.columns_to_rows(1, 3);
            for i in 0..n {
                assert_eq!(&cols[i * 3..i * 3 + 3], &w[i * k + 1..i * k + 4], "{layout:?}");
            }
            assert_eq!(p.data().as_ptr().align_offset(64), 0);
        }
        // The two layouts hold the same values in a different order (so a kernel reading
        // one as the other would be caught by the product tests below).
        let a = PackedMatrix::from_rows_in(&w, n, k, PanelLayout::Interleaved);
        let b = PackedMatrix::from_rows_in(&w, n, k, PanelLayout::Halves);
        assert_ne!(a.data(), b.data());
        assert_eq!(
            PackedMatrix::from_rows(&w, n, k).layout(),
            PanelLayout::for_isa(best())
        );
    }

    #[test]
    fn every_isa_is_bitwise_the_sequential_fma_chain() {
        for &(m, n, k) in &[
            (1, 1, 1),
            (13, 33, 7),
            (25, 70, 300),
            (257, 64, 40),
            // two row blocks (192 + 13), two k-blocks of 512 on AVX2
            (205, 40, 520),
            (5, 32, 513),
            // three k-blocks of 512, partial second half-panel
            (7, 57, 1100),
            // two k-blocks of 4096 (AVX-512), the second 4 deep
            (14, 40, 4100),
            (40, 100, 0),
            (0, 8, 8),
        ] {
            let x = data(m * k, 2);
            let w = data(n * k, 3);
            let init = data(m * n, 4);
            let want_acc = reference(&x, m, &w, n, k, &init);
            let want = reference(&x, m, &w, n, k, &vec![0.0; m * n]);
            for layout in LAYOUTS {
                let p = PackedMatrix::from_rows_in(&w, n, k, layout);
                for isa in Isa::all_supported() {
                    let case = format!("{isa:?} {layout:?} m={m} n={n} k={k}");
                    let mut out = init.clone();
                    matmul(isa, &x, m, &p, &mut out, true);
                    assert_eq!(out, want_acc, "accumulate {case}");
                    let mut out = vec![f32::NAN; m * n];
                    matmul(isa, &x, m, &p, &mut out, false);
                    assert_eq!(out, want, "{case}");
                }
            }
        }
    }

    /// Every combination of bias, residual and activation, over shapes with partial row tiles,
    /// partial column halves and several k-blocks: the same bits as the chain followed by the
    /// elementwise steps.
    #[test]
    fn every_epilogue_combination_is_the_chain_then_the_elementwise_steps() {
        // k < 64: a residual in a pass; k ≥ 64: in the AVX-512 tiles (past 2¹⁷ outputs too
        // on a caller's block, `parallel: false`: `residual_in_a_pass_past_the_cached_size`).
        epilogue_combinations(&[(29, 70, 45), (13, 40, 300), (7, 9, 513)]);
    }

    /// A residual of 420 × 330 (past the 2¹⁷ outputs of [`residual_cached`]): in a pass on the
    /// whole product, in the AVX-512 tiles on a caller's block; the same bits either way.
    #[test]
    fn residual_in_a_pass_past_the_cached_size() {
        assert!(!residual_cached(true, (420, 330, 64)) && residual_cached(false, (420, 330, 64)));
        epilogue_combinations(&[(420, 330, 64)]);
    }

    fn epilogue_combinations(shapes: &[(usize, usize, usize)]) {
        for &(m, n, k) in shapes {
            let x = data(m * k, 11);
            let w = data(n * k, 12);
            let bias = data(n, 13);
            let res = data(m * n, 14);
            let raw = reference(&x, m, &w, n, k, &vec![0.0; m * n]);
            for (isa, layout) in Isa::all_supported()
                .into_iter()
                .flat_map(|isa| LAYOUTS.map(|l| (isa, l)))
            {
                let p = PackedMatrix::from_rows_in(&w, n, k, layout);
                for (b, r) in [(false, false), (true, false), (false, true), (true, true)] {
                    for act in [Act::None, Act::Relu, Act::Gelu] {
                        let mut want: Vec<f32> = (0..m * n)
                            .map(|i| match (b, r) {
                                (true, true) => res[i] + (raw[i] + bias[i % n]),
                                (true, false) => raw[i] + bias[i % n],
                                (false, true) => raw[i] + res[i],
                                (false, false) => raw[i],
                            })
                            .collect();
                        match act {
                            Act::None => {}
                            Act::Relu => super::super::rows::relu_inplace(isa, &mut want),
                            Act::Gelu => super::super::rows::gelu_inplace(isa, &mut want),
                        }
                        let ep = Epilogue {
                            accumulate: false,
                            bias: b.then_some(&bias[..]),
                            residual: r.then_some(&res[..]),
                            act,
                        };
                        for parallel in [true, false] {
                            let mut out = vec![f32::NAN; m * n];
                            matmul_fused_on((isa, parallel), (&x, m), &p, &mut out, &ep);
                            assert_eq!(
                                out,
                                want,
                                "{isa:?} {layout:?} {m}×{n}×{k} bias {b} residual {r} {act:?} \
                                 parallel {parallel}"
                            );
                        }
                    }
                }
            }
        }
    }

    /// NaN and infinities through the bias and residual, then ReLU: the same bits on every ISA
    /// (NaN kept, −∞ to 0) as the elementwise steps, with the epilogue in a pass (a residual) or
    /// in the tiles (AVX2, no residual).
    #[test]
    fn epilogue_keeps_nan_and_infinities_bitwise() {
        // k = 33: a residual is added in a pass; k = 70: in the AVX-512 tiles' registers.
        for k in [33, 70] {
            epilogue_specials_at_depth(k);
        }
    }

    fn epilogue_specials_at_depth(k: usize) {
        let (m, n) = (8, 20);
        let x = data(m * k, 15);
        let w = data(n * k, 16);
        let mut bias = data(n, 17);
        bias[0] = f32::NAN;
        bias[1] = f32::NEG_INFINITY;
        bias[2] = f32::INFINITY;
        let mut res = data(m * n, 18);
        res[3] = f32::NAN;
        res[n + 4] = f32::NEG_INFINITY;
        let p = PackedMatrix::from_rows(&w, n, k);
        let raw = reference(&x, m, &w, n, k, &vec![0.0; m * n]);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for isa in Isa::all_supported() {
            // (bias, residual): without a residual AVX2 applies the bias and ReLU in the tiles;
            // AVX-512 also a residual when k ≥ 64.
            for (with_bias, with_res) in [(false, true), (true, true), (true, false)] {
                let mut want: Vec<f32> = (0..m * n)
                    .map(|i| match (with_bias, with_res) {
                        (true, true) => res[i] + (raw[i] + bias[i % n]),
                        (false, _) => raw[i] + res[i],
                        (true, false) => raw[i] + bias[i % n],
                    })
                    .collect();
                super::super::rows::relu_inplace(isa, &mut want);
                let ep = Epilogue {
                    accumulate: false,
                    bias: with_bias.then_some(&bias[..]),
                    residual: with_res.then_some(&res[..]),
                    act: Act::Relu,
                };
                let mut out = vec![0f32; m * n];
                matmul_fused(isa, &x, m, &p, &mut out, &ep);
                let case = format!("{isa:?} k {k} bias {with_bias} residual {with_res}");
                assert_eq!(bits(&out), bits(&want), "{case}");
                // The NaN bias column stays NaN through the ReLU and the −∞ one becomes 0; the
                // NaN residual element stays NaN.
                if with_bias {
                    assert!(out[0].is_nan() && out[n].is_nan(), "{case}");
                }
                if with_res {
                    assert!(out[3].is_nan(), "{case}");
                } else {
                    assert_eq!(out[1], 0.0, "{case}");
                }
            }
        }
    }

    /// k = 0: the product is empty, so the output is the initial values alone.
    #[test]
    fn empty_product_gives_the_bias() {
        let (m, n) = (29, 70);
        let bias = data(n, 7);
        let p0 = PackedMatrix::from_rows(&[], n, 0);
        let mut out = vec![f32::NAN; m * n];
        let ep = Epilogue {
            bias: Some(&bias),
            ..Epilogue::default()
        };
        matmul_fused(best(), &[], m, &p0, &mut out, &ep);
        let bias_only: Vec<f32> = (0..m * n).map(|i| bias[i % n]).collect();
        assert_eq!(out, bias_only);
    }

    fn best() -> Isa {
        super::super::simd::best_isa()
    }

    #[test]
    fn split_covers_every_task_shape() {
        assert_eq!(split(2, 12, 22), (2, 1));
        assert_eq!(split(2, 3, 22), (1, 2));
        assert_eq!(split(2, 1, 1), (1, 1));
        assert_eq!(split(2, 9, 1), (2, 1));
    }
}
