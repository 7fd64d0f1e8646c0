//! The fast path: the `K` epochs of one genome in lockstep, as [`LANES`]
//! SIMD lanes.
//!
//! [`run_lanes`] plays up to [`LANES`] epochs side by side with one
//! [`LaneController`]: each step it reads every live lane's sensors, runs the
//! controller once over all lanes, and moves every live lane. The controller
//! state is laid out `[unit][lane]` (`[f32; LANES]` per unit), so each weight
//! is broadcast over the lanes and the inner loops are plain element-wise
//! loops over 16 `f32`: one AVX-512 register, two AVX2 or four SSE
//! registers.
//!
//! **Bitwise equal to the reference.** Per lane, every controller does
//! exactly the operations of its scalar version ([`crate::controller`]'s
//! documented order: each `*` and `+` rounded separately, no FMA, no
//! reassociation; the same [`tanh`]), and sensors, kinematics and the
//! epoch's bookkeeping are the scalar functions of [`crate::epoch::run_epoch`]
//! called per lane. So [`evaluate_lockstep`] gives the same
//! [`EpochOutcome`]s, bit for bit, as [`crate::eval::evaluate_controller`]
//! (tested over many genomes and epochs for every controller kind). The
//! kernels are compiled three times (baseline x86-64, AVX2, AVX-512F, never
//! with FMA) and picked at run time; the results do not depend on which.
//!
//! A lane whose robot is frozen keeps being computed by the vector kernels
//! (its outputs are ignored) until every lane is frozen; the remaining steps
//! then only repeat the bookkeeping at the frozen positions, as the
//! reference does. Epoch counts that are not a multiple of [`LANES`] run the
//! last group with idle lanes.

use crate::controller::esn::{EsnSpec, Reservoir};
use crate::controller::mlp::MlpSpec;
use crate::controller::neat::{NeatController, NeatSpec};
use crate::controller::tanh::tanh;
use crate::controller::{
    build, dense_f32, f32_gene, ControllerContext, ControllerError, ControllerSpec, N_SENSORS,
    N_WHEELS,
};
use crate::epoch::{EpochOutcome, PreparedEpoch};
use crate::eval::GenomeEval;
use crate::fitness::mean_fitness;
use crate::genome::Genome;
use crate::math::sin_cos;
use crate::neat_net::{steepened_sigmoid, NeatNetworkDesc};
use crate::robot::{command, start_pose, step_sc, Pose, StepOutcome};
use crate::sensors::read_fast;
use crate::spec::{ExperimentSpec, RobotSpec};

/// Epochs run side by side (the paper's `K = 16`).
pub const LANES: usize = 16;

/// One `f32` per lane.
pub type Lanes = [f32; LANES];

/// [`Lanes`] on a 64-byte boundary, for the state vectors read back in the
/// hot loops: a 16-lane load from an address that is not a multiple of 64
/// straddles two cache lines, and a `Vec<Lanes>` is only 4-byte aligned.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C, align(64))]
struct Aligned(Lanes);

impl Aligned {
    /// Every lane `0`.
    const ZERO: Aligned = Aligned([0.0; LANES]);
}

/// A controller stepping [`LANES`] independent copies of itself (one per
/// epoch) at once.
pub trait LaneController {
    /// Every lane back to its start-of-epoch state.
    fn reset(&mut self);
    /// One step of every lane: `sensors[k][l]` is reading `k` of lane `l`,
    /// `wheels[o][l]` its wheel command `o`. `live[l]` is false for lanes
    /// whose output will be ignored (a kernel may compute them anyway).
    fn step(
        &mut self,
        sensors: &[Lanes; N_SENSORS],
        live: &[bool; LANES],
        wheels: &mut [Lanes; N_WHEELS],
    );
    /// The instruction set the epoch loop around this controller is
    /// compiled for (results do not depend on it).
    fn isa(&self) -> Isa;
}

/// Which instruction set the kernels use (results are the same for all).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Isa {
    /// Baseline x86-64 (SSE2) or another architecture's default.
    Baseline,
    /// x86-64 AVX2 (without FMA).
    Avx2,
    /// x86-64 AVX-512F (without FMA).
    Avx512,
}

impl Isa {
    /// The best available on this CPU.
    pub fn detect() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return Isa::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                return Isa::Avx2;
            }
        }
        Isa::Baseline
    }

    /// Every instruction set this CPU can run the kernels with, baseline
    /// first (what the bitwise-across-ISAs tests loop over).
    pub fn available() -> Vec<Isa> {
        let mut v = vec![Isa::Baseline];
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                v.push(Isa::Avx2);
            }
            if std::arch::is_x86_feature_detected!("avx512f") {
                v.push(Isa::Avx512);
            }
        }
        v
    }
}

/// Run `body` compiled for `isa` (the body must be `#[inline(always)]` code
/// so that it is compiled inside the target-feature function).
macro_rules! dispatch {
    ($isa:expr, $body:expr) => {{
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx512f")]
            unsafe fn avx512<F: FnOnce()>(f: F) {
                f()
            }
            #[target_feature(enable = "avx2")]
            unsafe fn avx2<F: FnOnce()>(f: F) {
                f()
            }
            match $isa {
                // SAFETY: `Isa::detect` returned these only when the CPU has
                // the feature.
                Isa::Avx512 => unsafe { avx512($body) },
                Isa::Avx2 => unsafe { avx2($body) },
                Isa::Baseline => ($body)(),
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = $isa;
            ($body)()
        }
    }};
}

/// Call `body(args..)` compiled for `isa`: named `#[target_feature]`
/// functions around `body`, which must be `#[inline(always)]` so that it is
/// compiled into each of them. For bodies too large for `dispatch!`'s
/// closure: a closure that outgrows the inliner is not inlined into its
/// target-feature wrapper and runs compiled for the baseline (the lockstep
/// loop once did, at a quarter of a table1 run's speed; the pooled loop and
/// CMA-ES's matrix product had the same trap). The arguments are named
/// variables with their types: `isa_call!(isa, body(x: &T, y: U) -> Out)`.
#[macro_export]
macro_rules! isa_call {
    ($isa:expr, $body:ident($($arg:ident: $ty:ty),* $(,)?) -> $out:ty) => {{
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx512f")]
            unsafe fn avx512($($arg: $ty),*) -> $out {
                $body($($arg),*)
            }
            #[target_feature(enable = "avx2")]
            unsafe fn avx2($($arg: $ty),*) -> $out {
                $body($($arg),*)
            }
            match $isa {
                // SAFETY: `Isa::detect` returns these only when the CPU has
                // the feature.
                $crate::lockstep::Isa::Avx512 => unsafe { avx512($($arg),*) },
                $crate::lockstep::Isa::Avx2 => unsafe { avx2($($arg),*) },
                $crate::lockstep::Isa::Baseline => $body($($arg),*),
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = $isa;
            $body($($arg),*)
        }
    }};
}

/// `acc[l] += w * x[l]` for every lane (separately rounded, no FMA).
#[inline(always)]
fn axpy(acc: &mut Lanes, w: f32, x: &Lanes) {
    axpy_first::<LANES>(acc, w, x);
}

/// [`axpy`] on the first `WIDTH` lanes only (the others untouched).
#[inline(always)]
fn axpy_first<const WIDTH: usize>(acc: &mut Lanes, w: f32, x: &Lanes) {
    for l in 0..WIDTH {
        acc[l] += w * x[l];
    }
}

/// `$body` for `$r` = 0, 1, .. up to 7 while `$r < $n`, written out: with
/// a constant `$n` the compiler keeps each `$r` as a constant index, so
/// that accumulators indexed by it stay in registers (as a loop, LLVM
/// vectorised the eight rows of the AVX-512 build across their addresses,
/// with gathers and scatters).
macro_rules! unrolled_upto_8 {
    ($r:ident < $n:expr, $body:block) => {
        unrolled_upto_8!(@ $r, $n, $body, 0 1 2 3 4 5 6 7)
    };
    (@ $r:ident, $n:expr, $body:block, $($k:literal)*) => {
        $( if $k < $n { let $r: usize = $k; $body } )*
    };
}

/// [`axpy_first`] for each of `R` accumulators, `w[r0 + r]` the weight of
/// accumulator `r`, written out ([`unrolled_upto_8`]).
#[inline(always)]
fn axpy_rows<const R: usize, const WIDTH: usize>(
    acc: &mut [Lanes; R],
    w: &[f32; ROWS],
    r0: usize,
    x: &Lanes,
) {
    unrolled_upto_8!(r < R, {
        axpy_first::<WIDTH>(&mut acc[r], w[r0 + r], x);
    });
}

/// `acc[r][l] += p[r][l]` for every row and the first `WIDTH` lanes,
/// written out like [`axpy_rows`].
#[inline(always)]
fn add_rows<const R: usize, const WIDTH: usize>(acc: &mut [Lanes; R], p: [&Lanes; R]) {
    unrolled_upto_8!(r < R, {
        for l in 0..WIDTH {
            acc[r][l] += p[r][l];
        }
    });
}

/// `tanh` of every lane.
#[inline(always)]
fn tanh_lanes(a: &Lanes) -> Lanes {
    tanh_first::<LANES>(a)
}

/// `tanh` of the first `WIDTH` lanes (the others `0`).
#[inline(always)]
fn tanh_first<const WIDTH: usize>(a: &Lanes) -> Lanes {
    let mut out = [0.0f32; LANES];
    for l in 0..WIDTH {
        out[l] = tanh(a[l]);
    }
    out
}

/// Reservoir rows laid out together in a [`RowGroup`].
const ROWS: usize = 8;

impl Isa {
    /// `f32`s in one of the instruction set's vector registers.
    const fn f32s_per_register(self) -> usize {
        match self {
            Isa::Avx512 => 16,
            Isa::Avx2 => 8,
            Isa::Baseline => 4,
        }
    }
}

/// Reservoir rows a pass of [`EsnState::update`] sums together, and lanes a
/// pass of [`EsnState::readout`] covers, for `isa` and the first `width`
/// lanes stepped ([`LANES`], or fewer at the end of a pooled batch): eight
/// accumulator registers either way (at most [`ROWS`] rows). Eight
/// independent additions hide the latency of each (two adders, 3-4
/// cycles), and eight leave room for the operands in
/// a file of sixteen registers: with AVX2, eight rows of sixteen lanes were
/// sixteen `ymm` accumulators, the whole file, and the loops spilled them
/// to the stack. How the work is split changes no operation on a lane.
const fn passes(isa: Isa, width: usize) -> (usize, usize) {
    let per_register = isa.f32s_per_register();
    let rows = 8 * per_register / width;
    (
        if rows < ROWS { rows } else { ROWS },
        if per_register < width {
            per_register
        } else {
            width
        },
    )
}

/// A group of [`ROWS`] reservoir rows, interleaved: entry `e` of every row
/// side by side, rows shorter than the group's longest padded with `0 *
/// x[0]`. A padding term adds `±0` to an accumulator that cannot be `-0`
/// (it starts at `+0` and a round-to-nearest sum is `-0` only when both
/// terms are), so it changes no bit: the arithmetic per row is the
/// reference's.
#[derive(Debug, Clone, PartialEq)]
struct RowGroup {
    /// Reservoir row of each slot; `u32::MAX` for an unused slot.
    rows: [u32; ROWS],
    /// `W_in` of the rows, input-major.
    w_in: [[f32; ROWS]; N_SENSORS],
    /// Entries `start..end` of `cols` / `vals`.
    start: u32,
    end: u32,
}

/// The run-wide, genome-independent part of a lane ESN: `W` and `W_in` in
/// groups of `ROWS` rows (rows sorted by their number of non-zeros so that
/// a group's rows have nearly the same length; each row's non-zeros in
/// ascending column order, `f32` rounding of the canonical values). Built
/// once per batch.
#[derive(Debug, Clone, PartialEq)]
pub struct EsnTables {
    n: usize,
    direct_links: bool,
    groups: Vec<RowGroup>,
    cols: Vec<[u32; ROWS]>,
    vals: Vec<[f32; ROWS]>,
    /// `a` when every `f32` value of `W` is `±a` (the paper's reservoirs
    /// are): then `signed` replaces `cols` and `vals`.
    magnitude: Option<f32>,
    /// Entry `e` of each row as an index into `[a·x, -(a·x), 0]` (`j`,
    /// `N + j`, `2N` for padding). IEEE rounding is symmetric, so
    /// `(-a)·x_j` is bitwise `-(a·x_j)`: adding the looked-up product is
    /// the reference's `acc + w·x_j` exactly, with one multiplication per
    /// column and step instead of one per non-zero.
    signed: Vec<[u32; ROWS]>,
}

impl EsnTables {
    /// Validate `reservoir` against `spec` and lay it out.
    pub fn new(spec: &EsnSpec, reservoir: &Reservoir) -> Result<Self, ControllerError> {
        spec.validate()?;
        reservoir.validate(spec)?;
        let n = spec.n;
        // Entries are validated strictly sorted by (row, column).
        let mut by_row: Vec<Vec<(u32, f32)>> = vec![Vec::new(); n];
        for &(i, j, v) in &reservoir.w {
            by_row[i as usize].push((j, v as f32));
        }
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by_key(|&i| (std::cmp::Reverse(by_row[i].len()), i));
        let (mut groups, mut cols, mut vals) = (Vec::new(), Vec::new(), Vec::new());
        for chunk in order.chunks(ROWS) {
            let mut rows = [u32::MAX; ROWS];
            let mut w_in = [[0.0f32; ROWS]; N_SENSORS];
            for (r, &i) in chunk.iter().enumerate() {
                rows[r] = i as u32;
                for (k, w) in w_in.iter_mut().enumerate() {
                    w[r] = reservoir.w_in[i * N_SENSORS + k] as f32;
                }
            }
            let len = chunk.iter().map(|&i| by_row[i].len()).max().unwrap_or(0);
            let start = cols.len() as u32;
            for e in 0..len {
                let mut c = [0u32; ROWS];
                let mut v = [0.0f32; ROWS];
                for (r, &i) in chunk.iter().enumerate() {
                    if let Some(&(j, w)) = by_row[i].get(e) {
                        (c[r], v[r]) = (j, w);
                    }
                }
                cols.push(c);
                vals.push(v);
            }
            groups.push(RowGroup {
                rows,
                w_in,
                start,
                end: cols.len() as u32,
            });
        }
        let first = reservoir.w.first().map(|&(_, _, v)| (v as f32).abs());
        let magnitude = first.filter(|&a| {
            reservoir
                .w
                .iter()
                .all(|&(_, _, v)| (v as f32).abs().to_bits() == a.to_bits())
        });
        let mut signed = Vec::new();
        if magnitude.is_some() {
            for g in &groups {
                for e in g.start as usize..g.end as usize {
                    signed.push(std::array::from_fn(|r| {
                        let row = g.rows[r];
                        let len = by_row.get(row as usize).map_or(0, Vec::len);
                        if e - (g.start as usize) < len {
                            let (c, v) = (cols[e][r], vals[e][r]);
                            if v.is_sign_negative() {
                                n as u32 + c
                            } else {
                                c
                            }
                        } else {
                            2 * n as u32
                        }
                    }));
                }
            }
        }
        Ok(Self {
            n,
            direct_links: spec.direct_links,
            groups,
            cols,
            vals,
            magnitude,
            signed,
        })
    }
}

/// The reservoir's state over [`LANES`] lanes, and its update: shared by
/// [`EsnLanes`] (one genome) and [`EsnPool`] (a genome per lane; the update
/// does not depend on the genome).
#[derive(Debug, Clone)]
struct EsnState<'a> {
    t: &'a EsnTables,
    /// What the loops are compiled for: it sets how they split their work
    /// ([`passes`]).
    isa: Isa,
    /// `x(t)`, [`EsnState::padded`] rows (rows `N..` stay zero).
    x: Vec<Aligned>,
    /// `x(t)` being made, when `W`'s values are not all `±a` (else empty:
    /// `x` is updated in place).
    next: Vec<Aligned>,
    /// `[a·x, -(a·x), 0]` when `W`'s values are `±a` (else empty).
    ax: Vec<Aligned>,
}

impl<'a> EsnState<'a> {
    fn new(t: &'a EsnTables, isa: Isa) -> Self {
        let n = t.n;
        let padded = Self::padded(n);
        debug_assert!(t.cols.iter().flatten().all(|&c| (c as usize) < n));
        Self {
            t,
            isa,
            x: vec![Aligned::ZERO; padded],
            next: match t.magnitude {
                Some(_) => Vec::new(),
                None => vec![Aligned::ZERO; padded],
            },
            ax: match t.magnitude {
                Some(_) => vec![Aligned::ZERO; 2 * n + 1],
                None => Vec::new(),
            },
        }
    }

    /// `N` rounded up to a multiple of eight: the readout runs over padded
    /// rows that stay zero, with zero weights (a padding term adds `+0` to
    /// a partial sum that cannot be `-0`, see [`RowGroup`], so the
    /// arithmetic is unchanged and needs no remainder loop).
    fn padded(n: usize) -> usize {
        n.div_ceil(8) * 8
    }

    /// `x ← tanh(W_in s + W x)` in the first `WIDTH` lanes (the others'
    /// state is left meaningless: lanes with no epoch to play).
    #[inline(always)]
    fn update<const WIDTH: usize>(&mut self, sensors: &[Lanes; N_SENSORS]) {
        match passes(self.isa, WIDTH).0 {
            8 => self.update_by::<8, WIDTH>(sensors),
            4 => self.update_by::<4, WIDTH>(sensors),
            _ => self.update_by::<2, WIDTH>(sensors),
        }
    }

    /// [`Self::update`], summing `R` rows of a [`RowGroup`] at a time.
    #[inline(always)]
    fn update_by<const R: usize, const WIDTH: usize>(&mut self, sensors: &[Lanes; N_SENSORS]) {
        const { assert!(ROWS.is_multiple_of(R)) };
        let t = self.t;
        // With AVX-512's 32 registers, each pass takes the `tanh`s of its
        // sums while they are still in registers (and the divider works
        // beside the next pass's additions): 5-11% off a still ESN-100
        // evaluation on a Zen 5. AVX2 and the baseline take them in a pass
        // of their own, below. Either way each row gets the same `tanh` of
        // the same sum: bitwise the same.
        let in_registers = self.isa == Isa::Avx512;
        if let Some(a) = t.magnitude {
            let n = t.n;
            let (pos, neg) = self.ax.split_at_mut(n);
            for ((p, m), x) in pos.iter_mut().zip(neg.iter_mut()).zip(&self.x[..n]) {
                let mut ax = [0.0f32; LANES];
                let mut minus = [0.0f32; LANES];
                for l in 0..WIDTH {
                    ax[l] = a * x.0[l];
                    minus[l] = -ax[l];
                }
                // Whole-vector stores: the loads that follow read them
                // back 64 bytes at a time.
                (p.0, m.0) = (ax, minus);
            }
        }
        for g in &t.groups {
            for pass in 0..ROWS / R {
                let r0 = pass * R;
                if g.rows[r0] == u32::MAX {
                    // A group's rows fill its slots in order: none left.
                    break;
                }
                let mut acc = self.sums::<R, WIDTH>(g, r0, sensors);
                if in_registers {
                    for a in &mut acc {
                        *a = tanh_first::<WIDTH>(a);
                    }
                }
                // An unused slot's sum is dropped.
                let out = self.sums_out();
                for (&row, a) in g.rows[r0..r0 + R].iter().zip(&acc) {
                    if let Some(out) = out.get_mut(row as usize) {
                        *out = Aligned(*a);
                    }
                }
            }
        }
        if !in_registers {
            // `tanh` row by row in a pass of its own: beside eight rows'
            // sums it spilled AVX2's sixteen registers, and beside the
            // four rows of today's passes it is still 6-10% slower on a
            // Zen 3 (docs/performance.md); rows are independent, so the
            // CPU still overlaps them.
            for v in &mut self.sums_out()[..t.n] {
                v.0 = tanh_first::<WIDTH>(&v.0);
            }
        }
        if !self.next.is_empty() {
            std::mem::swap(&mut self.x, &mut self.next);
        }
    }

    /// Where [`Self::update`] writes `x(t)`: in place when `W`'s values are
    /// `±a` (once `ax` is made the sums no longer read `x(t-1)`; one state
    /// buffer fewer in the cache, no swap), else `next`, since a general
    /// `W`'s sums read `x(t-1)` throughout.
    #[inline(always)]
    fn sums_out(&mut self) -> &mut Vec<Aligned> {
        if self.next.is_empty() {
            &mut self.x
        } else {
            &mut self.next
        }
    }

    /// `W_in s + W x` of rows `r0..r0 + R` of `g`, before their `tanh`.
    #[inline(always)]
    fn sums<const R: usize, const WIDTH: usize>(
        &self,
        g: &RowGroup,
        r0: usize,
        sensors: &[Lanes; N_SENSORS],
    ) -> [Lanes; R] {
        let t = self.t;
        let mut acc = [[0.0f32; LANES]; R];
        for (w, s) in g.w_in.iter().zip(sensors) {
            axpy_rows::<R, WIDTH>(&mut acc, w, r0, s);
        }
        let (lo, hi) = (g.start as usize, g.end as usize);
        if t.magnitude.is_some() {
            let ax = self.ax.as_slice();
            for c in &t.signed[lo..hi] {
                // SAFETY: `signed` holds indices below `2N + 1` (columns
                // are validated below `N` by `EsnTables::new`, which built
                // it), and `ax` has `2N + 1` rows whenever `magnitude` is
                // set (`EsnState::new`); `t` is borrowed immutably for
                // `self`'s lifetime.
                let ps: [&Lanes; R] =
                    std::array::from_fn(|r| unsafe { &ax.get_unchecked(c[r0 + r] as usize).0 });
                add_rows::<R, WIDTH>(&mut acc, ps);
            }
        } else {
            let x = self.x.as_slice();
            for (c, v) in t.cols[lo..hi].iter().zip(&t.vals[lo..hi]) {
                unrolled_upto_8!(r < R, {
                    // SAFETY: every column is below `N` (validated by
                    // `EsnTables::new`, which built `cols`), and `x` holds
                    // at least `N` rows (`EsnState::new`).
                    let xc = unsafe { &x.get_unchecked(c[r0 + r] as usize).0 };
                    axpy_first::<WIDTH>(&mut acc[r], v[r0 + r], xc);
                });
            }
        }
        acc
    }

    /// `p[j % 8] += w_j x_j` in `j` order, eight at a time, then the
    /// documented tree sum; `w` holds the [`EsnState::padded`] weights of
    /// one output (one `f32` for every lane, or one per lane).
    #[inline(always)]
    fn readout<W: LaneWeight, const WIDTH: usize>(&self, w: &[W]) -> Lanes {
        match passes(self.isa, WIDTH).1 {
            16 => self.readout_by::<W, 16, WIDTH>(w),
            8 => self.readout_by::<W, 8, WIDTH>(w),
            _ => self.readout_by::<W, 4, WIDTH>(w),
        }
    }

    /// [`Self::readout`], `H` lanes at a time, the first `WIDTH` lanes
    /// (the others `0`).
    #[inline(always)]
    fn readout_by<W: LaneWeight, const H: usize, const WIDTH: usize>(&self, w: &[W]) -> Lanes {
        // `passes` gives `H <= WIDTH`, `WIDTH` a multiple of `H` (a larger
        // `H`, instantiated by `readout`'s match but never called, would
        // also compute lanes beyond `WIDTH`, still within `LANES`).
        const { assert!(LANES.is_multiple_of(H) && WIDTH <= LANES) };
        let mut acc = [0.0f32; LANES];
        for l0 in (0..WIDTH).step_by(H) {
            let mut p = [[0.0f32; H]; 8];
            for (w, x) in w.chunks_exact(8).zip(self.x.chunks_exact(8)) {
                // Constant row indices, so that `p` stays in registers.
                macro_rules! rows {
                    ($($r:literal)*) => { $(
                        for l in 0..H {
                            p[$r][l] += w[$r].lane(l0 + l) * x[$r].0[l0 + l];
                        }
                    )* };
                }
                rows!(0 1 2 3 4 5 6 7);
            }
            for l in 0..H {
                acc[l0 + l] = ((p[0][l] + p[1][l]) + (p[2][l] + p[3][l]))
                    + ((p[4][l] + p[5][l]) + (p[6][l] + p[7][l]));
            }
        }
        acc
    }
}

/// A readout weight as a lane vector.
trait LaneWeight {
    /// The weight of lane `l`.
    fn lane(&self, l: usize) -> f32;
}

impl LaneWeight for f32 {
    #[inline(always)]
    fn lane(&self, _l: usize) -> f32 {
        *self
    }
}

impl LaneWeight for Aligned {
    #[inline(always)]
    fn lane(&self, l: usize) -> f32 {
        self.0[l]
    }
}

/// The readout part of an ESN genome, checked and laid out: each output's
/// `N` weights padded with zeros to [`EsnState::padded`], and the optional
/// direct links and biases.
#[derive(Debug, Clone)]
struct EsnReadout {
    w_out: Vec<f32>,
    direct: Option<([f32; N_WHEELS * N_SENSORS], [f32; N_WHEELS])>,
}

impl EsnReadout {
    fn new(t: &EsnTables, genome: &[f64]) -> Result<Self, ControllerError> {
        let n = t.n;
        let expected = N_WHEELS * n
            + if t.direct_links {
                crate::controller::esn::DIRECT_LINK_GENES
            } else {
                0
            };
        if genome.len() != expected {
            return Err(ControllerError::WrongLength {
                controller: "esn",
                got: genome.len(),
                expected,
            });
        }
        // Converted and checked gene by gene, in the genome's order (the
        // first bad gene is the one named), straight into the padded rows:
        // no intermediate vector, built for every genome of every task.
        let padded = EsnState::padded(n);
        let mut w_out = vec![0.0f32; N_WHEELS * padded];
        for (o, w) in w_out.chunks_exact_mut(padded).enumerate() {
            for (i, wi) in w[..n].iter_mut().enumerate() {
                let index = o * n + i;
                *wi = f32_gene(index, genome[index])?;
            }
        }
        let direct = if t.direct_links {
            let base = N_WHEELS * n;
            let gene = |k: usize| f32_gene(base + k, genome[base + k]);
            let mut wd = [0.0f32; N_WHEELS * N_SENSORS];
            for (k, w) in wd.iter_mut().enumerate() {
                *w = gene(k)?;
            }
            let bias = [gene(N_WHEELS * N_SENSORS)?, gene(N_WHEELS * N_SENSORS + 1)?];
            Some((wd, bias))
        } else {
            None
        };
        Ok(Self { w_out, direct })
    }
}

/// An ESN over [`LANES`] epochs: same arithmetic per lane as
/// [`crate::controller::esn::Esn`].
#[derive(Debug, Clone)]
pub struct EsnLanes<'a> {
    state: EsnState<'a>,
    readout: EsnReadout,
}

impl<'a> EsnLanes<'a> {
    /// Build from the tables and a readout genome (layout of
    /// [`crate::controller::esn`]), checking its length and values.
    pub fn new(t: &'a EsnTables, genome: &[f64], isa: Isa) -> Result<Self, ControllerError> {
        Ok(Self {
            state: EsnState::new(t, isa),
            readout: EsnReadout::new(t, genome)?,
        })
    }

    #[inline(always)]
    fn step_body(&mut self, sensors: &[Lanes; N_SENSORS], wheels: &mut [Lanes; N_WHEELS]) {
        self.state.update::<LANES>(sensors);
        self.readout.wheels(&self.state, sensors, wheels);
    }
}

impl EsnReadout {
    /// The wheel commands of `state` (updated with `sensors`) through this
    /// readout, the same for every lane.
    #[inline(always)]
    fn wheels(
        &self,
        state: &EsnState,
        sensors: &[Lanes; N_SENSORS],
        wheels: &mut [Lanes; N_WHEELS],
    ) {
        let padded = state.x.len();
        for (o, (wheel, w_out)) in wheels
            .iter_mut()
            .zip(self.w_out.chunks_exact(padded))
            .enumerate()
        {
            let mut acc = state.readout::<_, LANES>(w_out);
            if let Some((wd, b)) = &self.direct {
                for (w, s) in wd[o * N_SENSORS..(o + 1) * N_SENSORS].iter().zip(sensors) {
                    axpy(&mut acc, *w, s);
                }
                for a in acc.iter_mut() {
                    *a += b[o];
                }
            }
            *wheel = tanh_lanes(&acc);
        }
    }
}

impl LaneController for EsnLanes<'_> {
    fn reset(&mut self) {
        self.state.x.iter_mut().for_each(|v| *v = Aligned::ZERO);
    }

    fn step(
        &mut self,
        sensors: &[Lanes; N_SENSORS],
        _live: &[bool; LANES],
        wheels: &mut [Lanes; N_WHEELS],
    ) {
        /// [`EsnLanes::step_body`] as a named function for [`isa_call!`]:
        /// with the reservoir update's three splits ([`passes`]) inlined
        /// into it, [`dispatch!`]'s closure outgrew the inliner and ran
        /// compiled for the baseline.
        #[inline(always)]
        fn body(
            esn: &mut EsnLanes<'_>,
            sensors: &[Lanes; N_SENSORS],
            wheels: &mut [Lanes; N_WHEELS],
        ) {
            esn.step_body(sensors, wheels)
        }
        let (isa, esn) = (self.state.isa, self);
        isa_call!(isa, body(
            esn: &mut EsnLanes<'_>,
            sensors: &[Lanes; N_SENSORS],
            wheels: &mut [Lanes; N_WHEELS],
        ) -> ())
    }

    fn isa(&self) -> Isa {
        self.state.isa
    }
}

/// An ESN whose lanes may hold different genomes of one batch (the
/// reservoir update does not depend on the genome; the readout takes one
/// weight per lane): same arithmetic per lane as [`EsnLanes`], so that a
/// lane whose epoch ends early (its robot froze) takes another (genome,
/// epoch) of the batch ([`TaskQueue`]'s next) instead of idling to the end
/// of the group. Once the batch's tasks run out and at most [`NARROW`]
/// (then [`NARROWEST`]) lanes are busy, the busy lanes move to the first
/// ones and the steps cover only those: in a whole `master run` a fifth of
/// the vector steps have eight busy lanes or fewer, a twentieth only one.
#[derive(Debug, Clone)]
struct EsnPool<'a> {
    state: EsnState<'a>,
    /// Readout weights, output-major: `w[o · padded + j]`, one per lane.
    w: Vec<Aligned>,
    /// Direct links `wd[o · 8 + k]` and biases, one per lane (if any).
    wd: Vec<Aligned>,
    b: [Aligned; N_WHEELS],
}

impl<'a> EsnPool<'a> {
    fn new(t: &'a EsnTables, isa: Isa) -> Self {
        let padded = EsnState::padded(t.n);
        Self {
            state: EsnState::new(t, isa),
            w: vec![Aligned::ZERO; N_WHEELS * padded],
            wd: vec![
                Aligned::ZERO;
                if t.direct_links {
                    N_WHEELS * N_SENSORS
                } else {
                    0
                }
            ],
            b: [Aligned::ZERO; N_WHEELS],
        }
    }

    /// Lane `l` starts an epoch of `readout`'s genome: its readout weights,
    /// and its reservoir state back to `x(0) = 0`.
    fn load(&mut self, l: usize, readout: &EsnReadout) {
        for (w, v) in self.w.iter_mut().zip(&readout.w_out) {
            w.0[l] = *v;
        }
        if let Some((wd, b)) = &readout.direct {
            for (w, v) in self.wd.iter_mut().zip(wd) {
                w.0[l] = *v;
            }
            for (w, v) in self.b.iter_mut().zip(b) {
                w.0[l] = *v;
            }
        }
        for x in &mut self.state.x {
            x.0[l] = 0.0;
        }
    }

    /// Lane `to` takes over lane `from`'s epoch: its state and readout
    /// (lane `from` is left to idle).
    fn move_lane(&mut self, from: usize, to: usize) {
        let lanes = self
            .state
            .x
            .iter_mut()
            .chain(&mut self.w)
            .chain(&mut self.wd);
        for v in lanes.chain(&mut self.b) {
            v.0[to] = v.0[from];
        }
    }

    /// One step of the first `WIDTH` lanes (the others idle, their outputs
    /// meaningless); `uniform`: the readout of the genome every lane plays,
    /// if all [`LANES`] play the same one (its weights, broadcast, are the
    /// lanes' weights: the same products and sums).
    #[inline(always)]
    fn step_body<const WIDTH: usize>(
        &mut self,
        sensors: &[Lanes; N_SENSORS],
        wheels: &mut [Lanes; N_WHEELS],
        uniform: Option<&EsnReadout>,
    ) {
        self.state.update::<WIDTH>(sensors);
        let padded = self.state.x.len();
        if let Some(r) = uniform.filter(|_| WIDTH == LANES) {
            return r.wheels(&self.state, sensors, wheels);
        }
        let direct = !self.wd.is_empty();
        for (o, (wheel, w_out)) in wheels
            .iter_mut()
            .zip(self.w.chunks_exact(padded))
            .enumerate()
        {
            let mut acc = self.state.readout::<_, WIDTH>(w_out);
            if direct {
                for (w, s) in self.wd[o * N_SENSORS..(o + 1) * N_SENSORS]
                    .iter()
                    .zip(sensors)
                {
                    for l in 0..WIDTH {
                        acc[l] += w.0[l] * s[l];
                    }
                }
                for (a, b) in acc[..WIDTH].iter_mut().zip(&self.b[o].0) {
                    *a += b;
                }
            }
            *wheel = tanh_first::<WIDTH>(&acc);
        }
    }
}

/// A lane of the pool: which (genome, epoch) it plays, the next step, and
/// the epoch's bookkeeping.
#[derive(Debug, Clone, Copy)]
struct PoolSlot {
    /// `genome · K + epoch`: the task's place in the batch's outcomes.
    task: usize,
    /// The genome and the epoch (kept: a division per lane and step is
    /// not free).
    genome: usize,
    epoch: usize,
    t: u32,
    s: LaneState,
}

/// The order in which [`pooled_body`]'s lanes take a batch's (genome,
/// epoch) tasks: longest predicted first, so that the tasks left for the
/// end of the batch, when lanes run out of work and idle, are short ones.
/// An epoch's predicted length is the number of steps its last finished
/// task ran (`T` until one has finished): the genomes of a batch are a
/// generation's, alike, and an epoch's maze and noise are the same for
/// all of them. Ties go to the lowest (genome, epoch), so that a batch
/// starts with its first genome's epochs. The order changes which lane
/// plays a task and when, never a task's arithmetic or its outcome.
#[derive(Debug)]
struct TaskQueue {
    /// Per epoch, the next genome whose task on it has not started.
    next_genome: Vec<usize>,
    /// Per epoch, its predicted length in steps.
    predicted: Vec<u32>,
    genomes: usize,
}

impl TaskQueue {
    fn new(genomes: usize, epochs: usize, steps: u32) -> Self {
        Self {
            next_genome: vec![0; epochs],
            predicted: vec![steps; epochs],
            genomes,
        }
    }

    /// The next task, `(genome, epoch)`, if any is left.
    #[inline(never)]
    fn pop(&mut self) -> Option<(usize, usize)> {
        let mut best: Option<(usize, u32, usize)> = None;
        for (e, (&g, &len)) in self.next_genome.iter().zip(&self.predicted).enumerate() {
            if g >= self.genomes {
                continue;
            }
            let better = match best {
                None => true,
                Some((_, blen, bg)) => len > blen || (len == blen && g < bg),
            };
            if better {
                best = Some((e, len, g));
            }
        }
        let (e, _, g) = best?;
        self.next_genome[e] += 1;
        Some((g, e))
    }

    /// A task on `epoch` ended after `steps` steps.
    fn finished(&mut self, epoch: usize, steps: u32) {
        self.predicted[epoch] = steps;
    }
}

/// Every genome of `readouts` through all `prepared` epochs, the lanes
/// shared by the whole batch: the outcomes (in genome, then epoch order)
/// are bitwise those of [`evaluate_lockstep`] on each genome. Always
/// inlined, so that [`run_pooled`]'s wrappers compile it for their
/// instruction set.
#[inline(always)]
fn pooled_body(
    spec: &ExperimentSpec,
    prepared: &[PreparedEpoch],
    pool: &mut EsnPool,
    readouts: &[EsnReadout],
) -> Vec<EpochOutcome> {
    let robot = &spec.robot;
    let (radius, range) = (robot.radius, spec.sensors.range);
    let steps = spec.epoch.steps;
    let k = prepared.len();
    let tasks = readouts.len() * k;
    let mut outcomes: Vec<Option<EpochOutcome>> = vec![None; tasks];
    let mut queue = TaskQueue::new(readouts.len(), k, steps);
    let begin = |pool: &mut EsnPool, queue: &mut TaskQueue, l: usize| -> Option<PoolSlot> {
        let (genome, epoch) = queue.pop()?;
        let task = genome * k + epoch;
        pool.load(l, &readouts[genome]);
        Some(PoolSlot {
            task,
            genome,
            epoch,
            t: 1,
            s: LaneState::start(&prepared[epoch]),
        })
    };
    let mut slots: [Option<PoolSlot>; LANES] = [None; LANES];
    for (l, slot) in slots.iter_mut().enumerate() {
        *slot = begin(pool, &mut queue, l);
    }
    let mut sensors = [[0.0f32; LANES]; N_SENSORS];
    let mut wheels = [[0.0f32; LANES]; N_WHEELS];
    let mut one = [0.0f32; N_SENSORS];
    // The lanes `0..width` that the ESN steps (every busy lane is among
    // them).
    let mut width = LANES;
    while slots.iter().any(Option::is_some) {
        for (l, slot) in slots.iter().enumerate() {
            if let Some(p) = slot {
                p.s.sense(&prepared[p.epoch], p.t, radius, range, &mut one);
                for (kk, v) in one.iter().enumerate() {
                    sensors[kk][l] = *v;
                }
            }
        }
        let first = slots[0].map(|p| p.genome);
        let uniform = first.filter(|&g| slots.iter().all(|s| s.is_some_and(|p| p.genome == g)));
        let uniform = uniform.map(|g| &readouts[g]);
        match width {
            LANES => pool.step_body::<LANES>(&sensors, &mut wheels, uniform),
            NARROW => pool.step_body::<NARROW>(&sensors, &mut wheels, uniform),
            _ => pool.step_body::<NARROWEST>(&sensors, &mut wheels, uniform),
        }
        for l in 0..LANES {
            let Some(p) = slots[l].as_mut() else {
                continue;
            };
            let e = &prepared[p.epoch];
            let moved = p.s.advance(e, robot, p.t, [wheels[0][l], wheels[1][l]]);
            p.s.record(e, p.t);
            if moved && p.t < steps {
                p.t += 1;
                continue;
            }
            // Frozen (the pose stays) or at `T`: the rest of the epoch's
            // bookkeeping, as the group's loop would do it, and the lane
            // takes the next task.
            for t in p.t + 1..=steps {
                p.s.record(e, t);
            }
            outcomes[p.task] = Some(p.s.outcome(e, steps));
            queue.finished(p.epoch, p.t);
            slots[l] = begin(pool, &mut queue, l);
        }
        // Once the tasks run out, lanes idle; when few enough are busy,
        // they move into the first lanes and the steps run narrower.
        if width > NARROWEST {
            let busy = slots.iter().filter(|s| s.is_some()).count();
            let narrower = [NARROWEST, NARROW].into_iter().find(|&w| busy <= w);
            if let Some(w) = narrower.filter(|&w| w < width) {
                // At most `w` busy lanes: lanes `0..w` have a free one for
                // each busy lane beyond.
                let mut to = 0;
                for l in w..width {
                    if slots[l].is_some() {
                        while slots[to].is_some() {
                            to += 1;
                        }
                        slots[to] = slots[l].take();
                        pool.move_lane(l, to);
                    }
                }
                width = w;
            }
        }
    }
    outcomes
        .into_iter()
        .map(|o| o.expect("every task ran to its end"))
        .collect()
}

/// Lanes [`pooled_body`] steps once at most this many are busy: half of
/// them, and a quarter (one AVX2 register, then one SSE register per
/// quantity; each lane's arithmetic is the same at any width).
const NARROW: usize = LANES / 2;
const NARROWEST: usize = LANES / 4;

/// [`pooled_body`] compiled for the controller's instruction set.
fn run_pooled(
    spec: &ExperimentSpec,
    prepared: &[PreparedEpoch],
    pool: &mut EsnPool,
    readouts: &[EsnReadout],
    isa: Isa,
) -> Vec<EpochOutcome> {
    isa_call!(isa, pooled_body(
        spec: &ExperimentSpec,
        prepared: &[PreparedEpoch],
        pool: &mut EsnPool,
        readouts: &[EsnReadout],
    ) -> Vec<EpochOutcome>)
}

/// A batch of ESN genomes through all `prepared` epochs with the lanes
/// shared by the batch (see `EsnPool`): bitwise the results of
/// [`evaluate_lockstep`] on each genome, without the lanes that idle once
/// their robot froze. `None` if the experiment's controller is not an ESN
/// (the caller then runs [`evaluate_lockstep`] per genome); a bad genome is
/// refused as [`build_lanes`] refuses it, with its index.
pub fn evaluate_esn_batch(
    spec: &ExperimentSpec,
    ctx: &ControllerContext,
    lane_ctx: &LaneContext,
    prepared: &[PreparedEpoch],
    genomes: &[Genome],
    isa: Isa,
) -> Option<Result<Vec<GenomeEval>, (usize, ControllerError)>> {
    let (ControllerSpec::Esn(_), LaneContext::Esn(t)) = (&spec.controller, lane_ctx) else {
        return None;
    };
    if spec.epoch.steps == 0 || prepared.is_empty() {
        return None;
    }
    let readouts =
        crate::eval::try_collect_exact(genomes.iter().enumerate().map(|(i, g)| match g {
            Genome::Dense(v) => EsnReadout::new(t, v).map_err(|e| (i, e)),
            other => {
                let what = "the ESN's genome must be a dense vector";
                Err(wrong_genome((i, other), spec, ctx, lane_ctx, isa, what))
            }
        }));
    let readouts = match readouts {
        Ok(r) => r,
        Err(e) => return Some(Err(e)),
    };
    let mut pool = EsnPool::new(t, isa);
    let outcomes = run_pooled(spec, prepared, &mut pool, &readouts, isa);
    Some(Ok(outcomes
        .chunks_exact(prepared.len())
        .map(|o| GenomeEval {
            outcomes: o.to_vec(),
            fitness: mean_fitness(spec.fitness.kind, o),
        })
        .collect()))
}

/// The MLP over [`LANES`] epochs: same arithmetic per lane as
/// [`crate::controller::mlp::Mlp`].
#[derive(Debug, Clone)]
pub struct MlpLanes {
    hidden: usize,
    w1: Vec<[f32; N_SENSORS]>,
    b1: Vec<f32>,
    w2: Vec<f32>,
    b2: [f32; N_WHEELS],
    y: Vec<Lanes>,
    isa: Isa,
}

impl MlpLanes {
    /// Build from a genome (layout of [`crate::controller::mlp`]).
    pub fn new(spec: &MlpSpec, genome: &[f64], isa: Isa) -> Result<Self, ControllerError> {
        spec.validate()?;
        let expected = spec.genome_len();
        if genome.len() != expected {
            return Err(ControllerError::WrongLength {
                controller: "mlp",
                got: genome.len(),
                expected,
            });
        }
        let g = dense_f32(genome)?;
        let h = spec.hidden;
        let (w1, rest) = g.split_at(N_SENSORS * h);
        let (b1, rest) = rest.split_at(h);
        let (w2, b2) = rest.split_at(N_WHEELS * h);
        Ok(Self {
            hidden: h,
            w1: w1
                .chunks_exact(N_SENSORS)
                .map(|r| std::array::from_fn(|k| r[k]))
                .collect(),
            b1: b1.to_vec(),
            w2: w2.to_vec(),
            b2: [b2[0], b2[1]],
            y: vec![[0.0; LANES]; h],
            isa,
        })
    }

    #[inline(always)]
    fn step_body(&mut self, sensors: &[Lanes; N_SENSORS], wheels: &mut [Lanes; N_WHEELS]) {
        for ((y, row), b) in self.y.iter_mut().zip(&self.w1).zip(&self.b1) {
            let mut z = [0.0f32; LANES];
            for (w, s) in row.iter().zip(sensors) {
                axpy(&mut z, *w, s);
            }
            for v in z.iter_mut() {
                *v += b;
            }
            *y = tanh_lanes(&z);
        }
        for ((out, row), b) in wheels
            .iter_mut()
            .zip(self.w2.chunks_exact(self.hidden))
            .zip(&self.b2)
        {
            let mut u = [0.0f32; LANES];
            for (w, y) in row.iter().zip(&self.y) {
                axpy(&mut u, *w, y);
            }
            for v in u.iter_mut() {
                *v += b;
            }
            *out = tanh_lanes(&u);
        }
    }
}

impl LaneController for MlpLanes {
    fn reset(&mut self) {}

    fn step(
        &mut self,
        sensors: &[Lanes; N_SENSORS],
        _live: &[bool; LANES],
        wheels: &mut [Lanes; N_WHEELS],
    ) {
        let isa = self.isa;
        dispatch!(isa, || self.step_body(sensors, wheels));
    }

    fn isa(&self) -> Isa {
        self.isa
    }
}

/// [`steepened_sigmoid`] of every lane.
#[inline(always)]
fn sigmoid_lanes(a: &Lanes) -> Lanes {
    let mut out = [0.0f32; LANES];
    for l in 0..LANES {
        out[l] = steepened_sigmoid(a[l]);
    }
    out
}

/// A NEAT network over [`LANES`] epochs: same arithmetic per lane as
/// [`NeatController`] (node values `[node][lane]`, each link one
/// broadcast multiply-add over the lanes, in the scalar order).
#[derive(Debug, Clone)]
pub struct NeatLanes {
    inputs: Vec<u32>,
    bias: Option<u32>,
    outputs: Vec<u32>,
    order: Vec<u32>,
    incoming: Vec<u32>,
    sources: Vec<u32>,
    weights: Vec<f32>,
    values: Vec<Lanes>,
    isa: Isa,
}

impl NeatLanes {
    /// The lane form of `controller`'s network.
    pub fn new(controller: &NeatController, isa: Isa) -> Self {
        let p = controller.network().plan();
        Self {
            inputs: p.inputs.to_vec(),
            bias: p.bias,
            outputs: p.outputs.to_vec(),
            order: p.order.to_vec(),
            incoming: p.incoming.to_vec(),
            sources: p.sources.to_vec(),
            weights: p.weights.to_vec(),
            values: vec![[0.0; LANES]; p.nodes],
            isa,
        }
    }

    #[inline(always)]
    fn step_body(&mut self, sensors: &[Lanes; N_SENSORS], wheels: &mut [Lanes; N_WHEELS]) {
        self.set_inputs(sensors);
        for k in 0..self.order.len() {
            self.node(k);
        }
        self.wheels(wheels);
    }

    /// The input nodes take the sensors, the bias node `1`.
    #[inline(always)]
    fn set_inputs(&mut self, sensors: &[Lanes; N_SENSORS]) {
        for (&node, s) in self.inputs.iter().zip(sensors) {
            self.values[node as usize] = *s;
        }
        if let Some(b) = self.bias {
            self.values[b as usize] = [1.0; LANES];
        }
    }

    /// The `k`-th node of the update order.
    #[inline(always)]
    fn node(&mut self, k: usize) {
        let node = self.order[k];
        let (lo, hi) = (self.incoming[k] as usize, self.incoming[k + 1] as usize);
        let mut z = [0.0f32; LANES];
        for (&src, &w) in self.sources[lo..hi].iter().zip(&self.weights[lo..hi]) {
            axpy(&mut z, w, &self.values[src as usize]);
        }
        self.values[node as usize] = sigmoid_lanes(&z);
    }

    /// The wheel commands `2y - 1` of the output nodes.
    #[inline(always)]
    fn wheels(&self, wheels: &mut [Lanes; N_WHEELS]) {
        for (wheel, &node) in wheels.iter_mut().zip(&self.outputs) {
            let y = &self.values[node as usize];
            for l in 0..LANES {
                wheel[l] = 2.0 * y[l] - 1.0;
            }
        }
    }
}

/// The steps of `M` NEAT networks at once, node by node in turn: a network
/// is one chain of dependent `tanh`s (each node waits for the nodes it
/// reads), and independent chains overlap in the CPU. Each network's
/// arithmetic is its own [`NeatLanes::step_body`]'s, in the same order; the
/// network of a group with no live lane is not stepped, and a network that
/// runs out of nodes drops out while the longer ones go on.
#[inline(always)]
fn neat_step_many<const M: usize>(
    nets: &mut [&mut NeatLanes; M],
    groups: &mut [Group<'_>; M],
    live: [bool; M],
) {
    let mut len = [0usize; M];
    for j in 0..M {
        if live[j] {
            nets[j].set_inputs(&groups[j].sensors);
            len[j] = nets[j].order.len();
        }
    }
    let all = len.iter().copied().min().unwrap_or(0);
    let longest = len.iter().copied().max().unwrap_or(0);
    for k in 0..all {
        for net in nets.iter_mut() {
            net.node(k);
        }
    }
    // The longer networks' remaining nodes, still in turn.
    for k in all..longest {
        for (net, &n) in nets.iter_mut().zip(&len) {
            if k < n {
                net.node(k);
            }
        }
    }
    for j in 0..M {
        if live[j] {
            nets[j].wheels(&mut groups[j].wheels);
        }
    }
}

impl LaneController for NeatLanes {
    fn reset(&mut self) {
        self.values.iter_mut().for_each(|v| *v = [0.0; LANES]);
    }

    fn step(
        &mut self,
        sensors: &[Lanes; N_SENSORS],
        _live: &[bool; LANES],
        wheels: &mut [Lanes; N_WHEELS],
    ) {
        let isa = self.isa;
        dispatch!(isa, || self.step_body(sensors, wheels));
    }

    fn isa(&self) -> Isa {
        self.isa
    }
}

/// What a batch shares across its genomes for the lane controllers (the
/// ESN's tables), built once.
#[derive(Debug, Clone, PartialEq)]
pub enum LaneContext {
    /// MLP and NEAT.
    None,
    /// The ESN's reservoir laid out for the lanes.
    Esn(EsnTables),
}

impl LaneContext {
    /// Validate `ctx` against `spec` and lay it out.
    pub fn new(spec: &ControllerSpec, ctx: &ControllerContext) -> Result<Self, ControllerError> {
        ctx.validate(spec)?;
        match (spec, ctx) {
            (ControllerSpec::Esn(e), ControllerContext::Esn(r)) => {
                Ok(LaneContext::Esn(EsnTables::new(e, r)?))
            }
            _ => Ok(LaneContext::None),
        }
    }
}

/// The lane controller of `genome`: the vector kernels of the ESN, the MLP
/// and NEAT networks. Validates the genome as
/// [`crate::controller::build`] does (same errors).
pub fn build_lanes<'a>(
    spec: &ControllerSpec,
    ctx: &ControllerContext,
    lane_ctx: &'a LaneContext,
    genome: &Genome,
    isa: Isa,
) -> Result<Box<dyn LaneController + Send + 'a>, ControllerError> {
    match (spec, lane_ctx, genome) {
        (ControllerSpec::Esn(_), LaneContext::Esn(t), Genome::Dense(g)) => {
            Ok(Box::new(EsnLanes::new(t, g, isa)?))
        }
        (ControllerSpec::Mlp(m), _, Genome::Dense(g)) => Ok(Box::new(MlpLanes::new(m, g, isa)?)),
        (ControllerSpec::Neat(n), _, Genome::Neat(desc)) => {
            Ok(Box::new(neat_lanes(spec, n, ctx, desc, isa)?))
        }
        // Every mismatch: `build` names the error.
        _ => match build(spec, ctx, genome) {
            Err(e) => Err(e),
            Ok(_) => Err(ControllerError::ContextMismatch(format!(
                "the {} controller's lane context does not match its controller context",
                spec.kind_name()
            ))),
        },
    }
}

/// The lane form of NEAT genome `desc` (`n` is `spec`'s NEAT part), with
/// [`crate::controller::build`]'s checks.
fn neat_lanes(
    spec: &ControllerSpec,
    n: &NeatSpec,
    ctx: &ControllerContext,
    desc: &NeatNetworkDesc,
    isa: Isa,
) -> Result<NeatLanes, ControllerError> {
    ctx.validate(spec)?;
    Ok(NeatLanes::new(&NeatController::new(n, desc)?, isa))
}

/// Genome `index` is of the wrong kind for a batch path of `spec`: the
/// error [`build_lanes`] gives for it, or a context mismatch naming `what`.
fn wrong_genome(
    (index, genome): (usize, &Genome),
    spec: &ExperimentSpec,
    ctx: &ControllerContext,
    lane_ctx: &LaneContext,
    isa: Isa,
    what: &str,
) -> (usize, ControllerError) {
    let e = match build_lanes(&spec.controller, ctx, lane_ctx, genome, isa) {
        Err(e) => e,
        Ok(_) => ControllerError::ContextMismatch(what.into()),
    };
    (index, e)
}

/// Per-lane bookkeeping of an epoch (the same as [`crate::epoch::run_epoch`]).
#[derive(Debug, Clone, Copy)]
struct LaneState {
    pose: Pose,
    /// `sin_cos(pose.theta)`, carried over from the step that set it.
    sc: (f64, f64),
    min_t: f64,
    min_z: f64,
    sum_t: f64,
    reached_at: Option<u32>,
    entered_other: bool,
    collided_at: Option<u32>,
}

impl LaneState {
    /// At the start of epoch `e`.
    fn start(e: &PreparedEpoch) -> Self {
        let pose = start_pose(&e.maze, e.noise.start);
        LaneState {
            pose,
            sc: sin_cos(pose.theta),
            min_t: f64::INFINITY,
            min_z: f64::INFINITY,
            sum_t: 0.0,
            reached_at: None,
            entered_other: false,
            collided_at: None,
        }
    }

    /// The sensor readings of step `t` (1-based).
    #[inline(always)]
    fn sense(
        &self,
        e: &PreparedEpoch,
        t: u32,
        radius: f64,
        range: f64,
        out: &mut [f32; N_SENSORS],
    ) {
        let i = (t - 1) as usize;
        read_fast(
            &e.maze,
            &self.pose,
            self.sc,
            radius,
            range,
            &e.noise.sensor[i],
            out,
        );
    }

    /// Move by the wheel commands of step `t`; `false` (and the pose kept)
    /// on a collision or on leaving the maze, which freezes the robot.
    #[inline(always)]
    fn advance(&mut self, e: &PreparedEpoch, robot: &RobotSpec, t: u32, wheels: [f32; 2]) -> bool {
        let i = (t - 1) as usize;
        let cmd = [command(wheels[0]), command(wheels[1])];
        match step_sc(&e.maze, robot, self.pose, self.sc, cmd, e.noise.motor[i]) {
            (StepOutcome::Moved(p), sc) => {
                self.pose = p;
                self.sc = sc.unwrap_or_else(|| sin_cos(p.theta));
                true
            }
            (StepOutcome::Collided | StepOutcome::LeftMaze, _) => {
                self.collided_at = Some(t);
                false
            }
        }
    }

    /// The bookkeeping of step `t` at the current pose.
    #[inline(always)]
    fn record(&mut self, e: &PreparedEpoch, t: u32) {
        let maze = &e.maze;
        let p = self.pose.pos();
        let d2t = maze.d2_u(p, maze.target);
        let d2z = maze.d2_u(p, maze.entry);
        self.min_t = self.min_t.min(d2t);
        self.min_z = self.min_z.min(d2z);
        self.sum_t += d2t;
        if self.reached_at.is_none() {
            if maze.in_target_region(p) {
                self.reached_at = Some(t);
            } else if maze
                .entered_branch(p)
                .is_some_and(|b| b != maze.target_index)
            {
                self.entered_other = true;
            }
        }
    }

    /// The outcome after all `steps`.
    fn outcome(&self, e: &PreparedEpoch, steps: u32) -> EpochOutcome {
        EpochOutcome {
            min_d2_target: self.min_t,
            min_d2_entry: self.min_z,
            mean_d2_target: self.sum_t / f64::from(steps),
            reached_at: self.reached_at,
            stayed: e.maze.in_target_region(self.pose.pos()),
            direct: self.reached_at.is_some() && !self.entered_other,
            collided_at: self.collided_at,
        }
    }
}

/// Play `controller` (reset first) through `epochs` (at most [`LANES`]),
/// side by side. Same outcomes as [`crate::epoch::run_epoch`] on each epoch.
/// Returns the number of robot-steps actually simulated (steps before a
/// freeze) beside the outcomes.
///
/// `epochs` must have been prepared with `spec` (see
/// [`PreparedEpoch::check_steps`]).
pub fn run_lanes(
    spec: &ExperimentSpec,
    epochs: &[PreparedEpoch],
    controller: &mut dyn LaneController,
) -> (Vec<EpochOutcome>, u64) {
    let isa = controller.isa();
    isa_call!(isa, run_lanes_body(
        spec: &ExperimentSpec,
        epochs: &[PreparedEpoch],
        controller: &mut dyn LaneController,
    ) -> (Vec<EpochOutcome>, u64))
}

/// Up to [`LANES`] epochs side by side: their robots, which are still
/// live, and the lanes' sensor readings and wheel commands.
struct Group<'e> {
    epochs: &'e [PreparedEpoch],
    st: Vec<LaneState>,
    live: [bool; LANES],
    n_live: usize,
    sensors: [Lanes; N_SENSORS],
    wheels: [Lanes; N_WHEELS],
    simulated: u64,
}

impl<'e> Group<'e> {
    fn new(epochs: &'e [PreparedEpoch]) -> Self {
        assert!(epochs.len() <= LANES, "at most {LANES} epochs per group");
        let k = epochs.len();
        let mut live = [false; LANES];
        live[..k].iter_mut().for_each(|v| *v = true);
        Group {
            epochs,
            st: epochs.iter().map(LaneState::start).collect(),
            live,
            n_live: k,
            sensors: [[0.0f32; LANES]; N_SENSORS],
            wheels: [[0.0f32; LANES]; N_WHEELS],
            simulated: 0,
        }
    }

    /// Every live lane's sensor readings of step `t`.
    #[inline(always)]
    fn sense(&mut self, t: u32, radius: f64, range: f64) {
        let mut one = [0.0f32; N_SENSORS];
        for (l, (s, e)) in self.st.iter().zip(self.epochs).enumerate() {
            if self.live[l] {
                s.sense(e, t, radius, range, &mut one);
                for (kk, v) in one.iter().enumerate() {
                    self.sensors[kk][l] = *v;
                }
            }
        }
    }

    /// Every live lane moves by its wheel commands of step `t` (or
    /// freezes).
    #[inline(always)]
    fn advance(&mut self, robot: &RobotSpec, t: u32) {
        for (l, (s, e)) in self.st.iter_mut().zip(self.epochs).enumerate() {
            if !self.live[l] {
                continue;
            }
            self.simulated += 1;
            if !s.advance(e, robot, t, [self.wheels[0][l], self.wheels[1][l]]) {
                self.live[l] = false;
                self.n_live -= 1;
            }
        }
    }

    /// The bookkeeping of step `t`, every lane.
    #[inline(always)]
    fn record(&mut self, t: u32) {
        for (s, e) in self.st.iter_mut().zip(self.epochs) {
            s.record(e, t);
        }
    }

    fn outcomes(&self, steps: u32) -> Vec<EpochOutcome> {
        self.st
            .iter()
            .zip(self.epochs)
            .map(|(s, e)| s.outcome(e, steps))
            .collect()
    }
}

#[inline(always)]
fn run_lanes_body(
    spec: &ExperimentSpec,
    epochs: &[PreparedEpoch],
    controller: &mut dyn LaneController,
) -> (Vec<EpochOutcome>, u64) {
    let robot = &spec.robot;
    let (radius, range) = (robot.radius, spec.sensors.range);
    let steps = spec.epoch.steps;
    let mut g = Group::new(epochs);
    controller.reset();
    for t in 1..=steps {
        if g.n_live > 0 {
            g.sense(t, radius, range);
            controller.step(&g.sensors, &g.live, &mut g.wheels);
            g.advance(robot, t);
        }
        g.record(t);
    }
    (g.outcomes(steps), g.simulated)
}

/// `M` groups of epochs, each with its own NEAT network, side by side: the
/// outcomes are bitwise those of [`run_lanes`] on each (the same per-lane
/// operations; only the networks' node updates alternate).
#[inline(always)]
fn run_neat_many_body<const M: usize>(
    spec: &ExperimentSpec,
    epochs: [&[PreparedEpoch]; M],
    mut nets: [&mut NeatLanes; M],
) -> [Vec<EpochOutcome>; M] {
    let robot = &spec.robot;
    let (radius, range) = (robot.radius, spec.sensors.range);
    let steps = spec.epoch.steps;
    let mut groups = epochs.map(Group::new);
    for net in nets.iter_mut() {
        net.reset();
    }
    for t in 1..=steps {
        let live: [bool; M] = std::array::from_fn(|j| groups[j].n_live > 0);
        for (g, &l) in groups.iter_mut().zip(&live) {
            if l {
                g.sense(t, radius, range);
            }
        }
        if live.contains(&true) {
            neat_step_many(&mut nets, &mut groups, live);
        }
        for (g, &l) in groups.iter_mut().zip(&live) {
            if l {
                g.advance(robot, t);
            }
        }
        for g in groups.iter_mut() {
            g.record(t);
        }
    }
    groups.each_ref().map(|g| g.outcomes(steps))
}

/// Two NEAT networks side by side ([`run_neat_many_body`], `M` inferred
/// from the array types), compiled for `isa`.
fn run_neat_two(
    spec: &ExperimentSpec,
    epochs: [&[PreparedEpoch]; 2],
    nets: [&mut NeatLanes; 2],
    isa: Isa,
) -> [Vec<EpochOutcome>; 2] {
    isa_call!(isa, run_neat_many_body(
        spec: &ExperimentSpec,
        epochs: [&[PreparedEpoch]; 2],
        nets: [&mut NeatLanes; 2],
    ) -> [Vec<EpochOutcome>; 2])
}

/// Four NEAT networks side by side ([`run_neat_many_body`]), compiled for
/// `isa`.
fn run_neat_four(
    spec: &ExperimentSpec,
    epochs: [&[PreparedEpoch]; 4],
    nets: [&mut NeatLanes; 4],
    isa: Isa,
) -> [Vec<EpochOutcome>; 4] {
    isa_call!(isa, run_neat_many_body(
        spec: &ExperimentSpec,
        epochs: [&[PreparedEpoch]; 4],
        nets: [&mut NeatLanes; 4],
    ) -> [Vec<EpochOutcome>; 4])
}

/// How many NEAT networks [`evaluate_neat_batch`] runs side by side on
/// `isa`: four where AVX-512's 32 registers hold four networks' `tanh`
/// chains, two where AVX2's 16 would spill them.
pub fn neat_networks_at_once(isa: Isa) -> usize {
    match isa {
        Isa::Avx512 => 4,
        Isa::Avx2 | Isa::Baseline => 2,
    }
}

/// Every NEAT genome of `genomes` through all `prepared` epochs,
/// [`neat_networks_at_once`] (genome, group of [`LANES`] epochs) at a time
/// (`run_neat_four`, `run_neat_two`): the
/// results are bitwise [`evaluate_lockstep`]'s on each genome. `None` when
/// the experiment's controller is not NEAT or there are no epochs (the
/// caller then runs [`evaluate_lockstep`] per genome); a genome that does
/// not build fails with its index.
pub fn evaluate_neat_batch(
    spec: &ExperimentSpec,
    ctx: &ControllerContext,
    lane_ctx: &LaneContext,
    prepared: &[PreparedEpoch],
    genomes: &[Genome],
    isa: Isa,
) -> Option<Result<Vec<GenomeEval>, (usize, ControllerError)>> {
    let at_once = neat_networks_at_once(isa);
    evaluate_neat_batch_with(spec, ctx, lane_ctx, prepared, genomes, isa, at_once)
}

/// [`evaluate_neat_batch`] with `at_once` networks side by side (4, 2, or 1
/// for one group at a time; other values run as the largest of these not
/// above them, and 0 as 1): the results are the same bits for every value,
/// only the speed differs (what the benches compare).
pub fn evaluate_neat_batch_with(
    spec: &ExperimentSpec,
    ctx: &ControllerContext,
    lane_ctx: &LaneContext,
    prepared: &[PreparedEpoch],
    genomes: &[Genome],
    isa: Isa,
    at_once: usize,
) -> Option<Result<Vec<GenomeEval>, (usize, ControllerError)>> {
    let ControllerSpec::Neat(n) = &spec.controller else {
        return None;
    };
    if prepared.is_empty() {
        return None;
    }
    let built = crate::eval::try_collect_exact(genomes.iter().enumerate().map(|(i, g)| match g {
        Genome::Neat(desc) => neat_lanes(&spec.controller, n, ctx, desc, isa).map_err(|e| (i, e)),
        other => {
            let what = "a NEAT genome must be a network";
            Err(wrong_genome((i, other), spec, ctx, lane_ctx, isa, what))
        }
    }));
    let nets = match built {
        Ok(n) => n,
        Err(e) => return Some(Err(e)),
    };
    // One task per (genome, group); a genome with several groups plays
    // each on its own copy of its network (every group starts from reset).
    let groups: Vec<&[PreparedEpoch]> = prepared.chunks(LANES).collect();
    let mut tasks: Vec<(usize, usize, NeatLanes)> = Vec::with_capacity(nets.len() * groups.len());
    for (gi, net) in nets.into_iter().enumerate() {
        for c in 1..groups.len() {
            tasks.push((gi, c, net.clone()));
        }
        tasks.push((gi, 0, net));
    }
    let mut results: Vec<Vec<Vec<EpochOutcome>>> =
        vec![vec![Vec::new(); groups.len()]; genomes.len()];
    // Four at a time while four are left (if `at_once` allows), then two,
    // then one.
    let mut rest = tasks.as_mut_slice();
    while !rest.is_empty() {
        let take = match (at_once, rest.len()) {
            (4.., 4..) => 4,
            (2.., 2..) => 2,
            _ => 1,
        };
        let (now, later) = rest.split_at_mut(take);
        rest = later;
        match now {
            [(ga, ca, a), (gb, cb, b), (gc, cc, c), (gd, cd, d)] => {
                let epochs = [groups[*ca], groups[*cb], groups[*cc], groups[*cd]];
                let [oa, ob, oc, od] = run_neat_four(spec, epochs, [a, b, c, d], isa);
                results[*ga][*ca] = oa;
                results[*gb][*cb] = ob;
                results[*gc][*cc] = oc;
                results[*gd][*cd] = od;
            }
            [(ga, ca, a), (gb, cb, b)] => {
                let [oa, ob] = run_neat_two(spec, [groups[*ca], groups[*cb]], [a, b], isa);
                results[*ga][*ca] = oa;
                results[*gb][*cb] = ob;
            }
            [(g, c, a)] => results[*g][*c] = run_lanes(spec, groups[*c], a).0,
            _ => unreachable!("takes of four, two or one"),
        }
    }
    Some(Ok(results
        .into_iter()
        .map(|groups| {
            let outcomes: Vec<EpochOutcome> = groups.into_iter().flatten().collect();
            let fitness = mean_fitness(spec.fitness.kind, &outcomes);
            GenomeEval { outcomes, fitness }
        })
        .collect()))
}

/// One genome's lane controller through all `prepared` epochs, [`LANES`] at a
/// time, in order: the lockstep equivalent of
/// [`crate::eval::evaluate_controller`] (bitwise the same result).
pub fn evaluate_lockstep(
    spec: &ExperimentSpec,
    prepared: &[PreparedEpoch],
    controller: &mut dyn LaneController,
) -> GenomeEval {
    let mut outcomes = Vec::with_capacity(prepared.len());
    for group in prepared.chunks(LANES) {
        outcomes.extend(run_lanes(spec, group, controller).0);
    }
    let fitness = mean_fitness(spec.fitness.kind, &outcomes);
    GenomeEval { outcomes, fitness }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::neat::random_desc;
    use crate::epoch::epochs;
    use crate::eval::evaluate_controller;
    use crate::seeds::{rng, uniform};
    use crate::Experiment;

    /// Random genomes; every third one damped (weights / 50) so that its
    /// robots move slowly and some epochs run to `T` without a freeze.
    fn genomes(spec: &ControllerSpec, count: usize, scale: f64) -> Vec<Genome> {
        (0..count)
            .map(|i| {
                let scale = if i % 3 == 0 { scale / 50.0 } else { scale };
                match spec.genome_len() {
                    Some(n) => {
                        let mut r = rng(7, "lockstep-test", 0, i as u64);
                        Genome::Dense((0..n).map(|_| uniform(&mut r, -scale, scale)).collect())
                    }
                    None => {
                        let mut d = random_desc(50, 5, i as u64);
                        d.links.iter_mut().for_each(|l| l.weight *= scale);
                        Genome::Neat(d)
                    }
                }
            })
            .collect()
    }

    /// Lockstep outcomes equal the reference bit for bit (`f64::to_bits` on
    /// every distance, and every step count) for each instruction set the
    /// CPU has.
    fn assert_bitwise(controller: ControllerSpec, n_genomes: usize, scale: f64, k: u32) {
        let mut spec = ExperimentSpec {
            controller,
            ..ExperimentSpec::default()
        };
        spec.epoch.epochs = k;
        assert_bitwise_in(&Experiment::new(spec, 11).unwrap(), n_genomes, scale);
    }

    /// [`assert_bitwise`] in a given experiment.
    fn assert_bitwise_in(exp: &Experiment, n_genomes: usize, scale: f64) {
        let spec = exp.spec();
        let lane_ctx = LaneContext::new(&spec.controller, exp.context()).unwrap();
        let isas = Isa::available();
        let mut frozen_and_not = (0, 0);
        for (gi, g) in genomes(&spec.controller, n_genomes, scale)
            .iter()
            .enumerate()
        {
            let descs = epochs(
                spec,
                11,
                "lockstep-test",
                gi as u64,
                spec.epoch.epochs as usize,
            );
            let prepared = PreparedEpoch::all(spec, &descs).unwrap();
            let mut reference = build(&spec.controller, exp.context(), g).unwrap();
            let want = evaluate_controller(spec, &prepared, reference.as_mut());
            for &isa in &isas {
                let mut lanes =
                    build_lanes(&spec.controller, exp.context(), &lane_ctx, g, isa).unwrap();
                let got = evaluate_lockstep(spec, &prepared, lanes.as_mut());
                assert_eq!(got.outcomes.len(), want.outcomes.len());
                for (e, (a, b)) in got.outcomes.iter().zip(&want.outcomes).enumerate() {
                    let bits = |o: &EpochOutcome| {
                        (
                            o.min_d2_target.to_bits(),
                            o.min_d2_entry.to_bits(),
                            o.mean_d2_target.to_bits(),
                            o.reached_at,
                            o.stayed,
                            o.direct,
                            o.collided_at,
                        )
                    };
                    assert_eq!(bits(a), bits(b), "genome {gi}, epoch {e}, {isa:?}");
                }
                assert_eq!(got.fitness.to_bits(), want.fitness.to_bits());
            }
            for o in &want.outcomes {
                if o.collided_at.is_some() {
                    frozen_and_not.0 += 1;
                } else {
                    frozen_and_not.1 += 1;
                }
            }
        }
        // The comparison covered both frozen and free-running epochs.
        assert!(
            frozen_and_not.0 > 0 && frozen_and_not.1 > 0,
            "{frozen_and_not:?}"
        );
    }

    #[test]
    fn lockstep_esn_is_bitwise_the_reference() {
        assert_bitwise(ControllerSpec::default(), 24, 0.5, 16);
    }

    #[test]
    fn lockstep_esn_direct_links_and_partial_groups_are_bitwise_the_reference() {
        let c = ControllerSpec::Esn(EsnSpec {
            n: 50,
            direct_links: true,
            ..EsnSpec::default()
        });
        // 21 epochs: one full group and one of 5 lanes.
        assert_bitwise(c, 8, 0.5, 21);
    }

    /// Every split of the reservoir update (8, 4 or 2 rows a pass) and of
    /// the readout (16, 8 or 4 lanes a pass) gives the same bits, for `±a`
    /// and general reservoirs: each instruction set's split is checked on
    /// any CPU, not only on one that has the instruction set. So do the
    /// narrow steps of the pooled lanes' end of a batch (the first 8 or 4
    /// lanes only), on those lanes.
    #[test]
    fn every_split_and_width_of_the_esn_update_and_readout_gives_the_same_bits() {
        use rand::{Rng, SeedableRng};
        let exp = Experiment::new(ExperimentSpec::default(), 11).unwrap();
        let ControllerSpec::Esn(esn) = exp.spec().controller.clone() else {
            unreachable!("the default controller is the ESN")
        };
        let ControllerContext::Esn(r) = exp.context() else {
            unreachable!("an ESN experiment has a reservoir")
        };
        let mut general = r.clone();
        for (k, e) in general.w.iter_mut().enumerate() {
            e.2 *= 1.0 + 0.25 * (k % 3) as f64;
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for reservoir in [r, &general] {
            let t = EsnTables::new(&esn, reservoir).unwrap();
            let mut s = [0, 1, 2, 3, 4].map(|_| EsnState::new(&t, Isa::Baseline));
            let w: Vec<f32> = (0..s[0].x.len())
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            for step in 0..60 {
                let sensors: [Lanes; N_SENSORS] = std::array::from_fn(|_| {
                    std::array::from_fn(|_| {
                        if rng.random_bool(0.3) {
                            0.0
                        } else {
                            rng.random_range(0.0..1.0)
                        }
                    })
                });
                s[0].update_by::<8, LANES>(&sensors);
                s[1].update_by::<4, LANES>(&sensors);
                s[2].update_by::<2, LANES>(&sensors);
                s[3].update_by::<8, NARROW>(&sensors);
                s[4].update_by::<4, NARROWEST>(&sensors);
                let bits = |st: &EsnState, width: usize| -> Vec<u32> {
                    let first = |v: &Aligned| v.0.map(f32::to_bits)[..width].to_vec();
                    st.x.iter().flat_map(first).collect()
                };
                let all = bits(&s[0], LANES);
                assert_eq!(all, bits(&s[1], LANES), "step {step}, 4 rows a pass");
                assert_eq!(all, bits(&s[2], LANES), "step {step}, 2 rows a pass");
                let narrow = bits(&s[0], NARROW);
                assert_eq!(narrow, bits(&s[3], NARROW), "step {step}, 8 lanes");
                let narrowest = bits(&s[0], NARROWEST);
                assert_eq!(narrowest, bits(&s[4], NARROWEST), "step {step}, 4 lanes");
                let out = [
                    s[0].readout_by::<f32, 16, LANES>(&w),
                    s[0].readout_by::<f32, 8, LANES>(&w),
                    s[0].readout_by::<f32, 4, LANES>(&w),
                    s[3].readout_by::<f32, 8, NARROW>(&w),
                    s[4].readout_by::<f32, 4, NARROWEST>(&w),
                ]
                .map(|o| o.map(f32::to_bits));
                assert_eq!(out[0], out[1], "step {step}, 8 lanes a pass");
                assert_eq!(out[0], out[2], "step {step}, 4 lanes a pass");
                assert_eq!(out[0][..NARROW], out[3][..NARROW], "step {step}, 8 lanes");
                assert_eq!(
                    out[0][..NARROWEST],
                    out[4][..NARROWEST],
                    "step {step}, 4 lanes"
                );
            }
            // The state moved away from zero (the comparison is not of zeros).
            assert!(s[0].x.iter().any(|v| v.0.iter().any(|&x| x.abs() > 0.1)));
        }
    }

    #[test]
    fn lockstep_esn_takes_the_products_once_per_column_only_for_plus_minus_a_reservoirs() {
        let exp = Experiment::new(ExperimentSpec::default(), 11).unwrap();
        let ControllerSpec::Esn(esn) = exp.spec().controller.clone() else {
            unreachable!("the default controller is the ESN")
        };
        let tables = |exp: &Experiment| {
            let ControllerContext::Esn(r) = exp.context() else {
                unreachable!("an ESN experiment has a reservoir")
            };
            EsnTables::new(&esn, r).unwrap()
        };
        let t = tables(&exp);
        let a = t.magnitude.expect("the paper's reservoir is ±a");
        assert!(a > 0.0 && t.signed.len() == t.cols.len());
        // A reservoir whose values are not all ±a takes the general path,
        // and both paths are bitwise the reference.
        let parts = exp.into_parts();
        let ControllerContext::Esn(mut r) = parts.context else {
            unreachable!("an ESN experiment has a reservoir")
        };
        for (k, e) in r.w.iter_mut().enumerate() {
            e.2 *= 1.0 + 0.25 * (k % 3) as f64;
        }
        let varied = Experiment::from_parts(parts.spec, ControllerContext::Esn(r)).unwrap();
        let t = tables(&varied);
        assert!(t.magnitude.is_none() && t.signed.is_empty());
        assert_bitwise_in(&varied, 8, 0.5);
    }

    /// The pooled batch gives every genome bitwise the reference's result
    /// (lanes refilled mid-group with other genomes' epochs), for each
    /// instruction set; `k` epochs per genome.
    fn assert_pooled_bitwise(esn: EsnSpec, n_genomes: usize, k: u32) {
        let mut spec = ExperimentSpec {
            controller: ControllerSpec::Esn(esn),
            ..ExperimentSpec::default()
        };
        spec.epoch.epochs = k;
        let exp = Experiment::new(spec, 11).unwrap();
        let spec = exp.spec();
        let descs = epochs(spec, 11, "pooled-test", 0, k as usize);
        let prepared = PreparedEpoch::all(spec, &descs).unwrap();
        let gs = genomes(&spec.controller, n_genomes, 0.5);
        assert_batch_bitwise(&exp, &prepared, &gs, |isa| {
            evaluate_esn_batch(spec, exp.context(), exp.lane_context(), &prepared, &gs, isa)
                .expect("an ESN experiment")
                .unwrap()
        });
    }

    /// A batch path's results (`batch`, for each instruction set) are
    /// bitwise the reference's for every genome and epoch; the batch mixes
    /// frozen and full epochs.
    fn assert_batch_bitwise(
        exp: &Experiment,
        prepared: &[PreparedEpoch],
        gs: &[Genome],
        batch: impl Fn(Isa) -> Vec<GenomeEval>,
    ) {
        let spec = exp.spec();
        let want: Vec<GenomeEval> = gs
            .iter()
            .map(|g| {
                let mut c = build(&spec.controller, exp.context(), g).unwrap();
                evaluate_controller(spec, prepared, c.as_mut())
            })
            .collect();
        let frozen = want
            .iter()
            .flat_map(|w| &w.outcomes)
            .filter(|o| o.collided_at.is_some())
            .count();
        assert!(
            frozen > 0 && frozen < want.len() * prepared.len(),
            "the batch must mix frozen and full epochs ({frozen})"
        );
        for isa in Isa::available() {
            let got = batch(isa);
            assert_eq!(got.len(), want.len());
            for (gi, (a, b)) in got.iter().zip(&want).enumerate() {
                assert_eq!(a.outcomes.len(), b.outcomes.len());
                assert_eq!(
                    a.fitness.to_bits(),
                    b.fitness.to_bits(),
                    "genome {gi}, {isa:?}"
                );
                for (e, (x, y)) in a.outcomes.iter().zip(&b.outcomes).enumerate() {
                    assert_eq!(
                        format!("{x:?}"),
                        format!("{y:?}"),
                        "genome {gi}, epoch {e}, {isa:?}"
                    );
                    assert_eq!(x.mean_d2_target.to_bits(), y.mean_d2_target.to_bits());
                    assert_eq!(x.min_d2_target.to_bits(), y.min_d2_target.to_bits());
                    assert_eq!(x.min_d2_entry.to_bits(), y.min_d2_entry.to_bits());
                }
            }
        }
    }

    #[test]
    fn pooled_esn_batch_is_bitwise_the_reference_for_every_genome() {
        assert_pooled_bitwise(EsnSpec::default(), 12, 16);
    }

    #[test]
    fn pooled_esn_batch_with_direct_links_and_odd_epoch_counts_is_bitwise_the_reference() {
        let esn = EsnSpec {
            n: 50,
            direct_links: true,
            ..EsnSpec::default()
        };
        assert_pooled_bitwise(esn.clone(), 5, 21);
        assert_pooled_bitwise(esn, 3, 7);
    }

    #[test]
    fn task_queue_gives_every_task_once_first_genome_first() {
        let mut q = TaskQueue::new(3, 4, 200);
        let mut got = Vec::new();
        while let Some(t) = q.pop() {
            got.push(t);
        }
        // Without finished tasks every prediction is `T`: genome-major.
        let want: Vec<(usize, usize)> = (0..3).flat_map(|g| (0..4).map(move |e| (g, e))).collect();
        assert_eq!(got, want);
    }

    #[test]
    fn task_queue_starts_the_longest_predicted_epochs_first() {
        let mut q = TaskQueue::new(3, 4, 200);
        for _ in 0..4 {
            q.pop();
        }
        // Genome 0's epochs ran 50, 200, 10 and 120 steps.
        for (e, len) in [(0, 50), (1, 200), (2, 10), (3, 120)] {
            q.finished(e, len);
        }
        let mut got = Vec::new();
        while let Some(t) = q.pop() {
            got.push(t);
        }
        assert_eq!(
            got,
            [
                (1, 1),
                (2, 1),
                (1, 3),
                (2, 3),
                (1, 0),
                (2, 0),
                (1, 2),
                (2, 2)
            ]
        );
    }

    #[test]
    fn pooled_esn_batch_refuses_a_bad_genome_with_its_index() {
        let exp = Experiment::new(ExperimentSpec::default(), 3).unwrap();
        let spec = exp.spec();
        let descs = epochs(spec, 3, "pooled-test", 0, 16);
        let prepared = PreparedEpoch::all(spec, &descs).unwrap();
        // A gene in the first wheel's row, one in the second's (the rows
        // are checked as they are filled), a second bad gene after the first.
        for bad_genes in [
            vec![(7, f64::NAN)],
            vec![(150, 1e300)],
            vec![(30, f64::NEG_INFINITY), (160, f64::NAN)],
        ] {
            let mut bad = vec![0.0; 200];
            for &(i, v) in &bad_genes {
                bad[i] = v;
            }
            let gs = [
                Genome::Dense(vec![0.0; 200]),
                Genome::Dense(bad.clone()),
                Genome::Dense(vec![0.0; 3]),
            ];
            let err = evaluate_esn_batch(
                spec,
                exp.context(),
                exp.lane_context(),
                &prepared,
                &gs,
                Isa::detect(),
            )
            .expect("an ESN experiment")
            .unwrap_err();
            let want = build(&spec.controller, exp.context(), &Genome::Dense(bad))
                .err()
                .unwrap();
            assert_eq!(format!("{err:?}"), format!("{:?}", (1, want)));
            assert!(
                format!("{err:?}").contains(&format!("index: {}", bad_genes[0].0)),
                "{err:?}"
            );
        }
        let neat = Experiment::new(
            ExperimentSpec {
                controller: ControllerSpec::Neat(NeatSpec::default()),
                ..ExperimentSpec::default()
            },
            3,
        )
        .unwrap();
        assert!(evaluate_esn_batch(
            neat.spec(),
            neat.context(),
            neat.lane_context(),
            &prepared,
            &[Genome::Dense(vec![0.0; 200])],
            Isa::detect()
        )
        .is_none());
    }

    #[test]
    fn lockstep_mlp_is_bitwise_the_reference() {
        assert_bitwise(ControllerSpec::Mlp(MlpSpec::default()), 24, 1.0, 16);
    }

    #[test]
    fn lockstep_neat_is_bitwise_the_reference() {
        assert_bitwise(ControllerSpec::Neat(NeatSpec::default()), 8, 1.0, 16);
    }

    /// NEAT batches, one, two and four networks at a time, give every
    /// genome bitwise the reference's result: 7 genomes (a four, a two and
    /// one alone), and epoch counts that make several groups per genome
    /// (one genome's own groups side by side) or a partial group.
    fn assert_neat_batch_bitwise(n_genomes: usize, k: u32) {
        let mut spec = ExperimentSpec {
            controller: ControllerSpec::Neat(NeatSpec::default()),
            ..ExperimentSpec::default()
        };
        spec.epoch.epochs = k;
        let exp = Experiment::new(spec, 11).unwrap();
        let spec = exp.spec();
        let descs = epochs(spec, 11, "neat-batch-test", 0, k as usize);
        let prepared = PreparedEpoch::all(spec, &descs).unwrap();
        // Networks of different sizes (one of a pair runs out of nodes
        // first); every third one's output links weigh 0, so that its
        // robots keep still and its epochs run to `T`.
        let gs: Vec<Genome> = (0..n_genomes)
            .map(|i| {
                let mut d = random_desc(5 + 9 * ((5 * i + 1) % 4), 4, i as u64);
                if i % 3 == 0 {
                    for l in d.links.iter_mut().filter(|l| l.to == 9 || l.to == 10) {
                        l.weight = 0.0;
                    }
                }
                Genome::Neat(d)
            })
            .collect();
        for at_once in [1, 2, 4] {
            assert_batch_bitwise(&exp, &prepared, &gs, |isa| {
                let (ctx, lane_ctx) = (exp.context(), exp.lane_context());
                evaluate_neat_batch_with(spec, ctx, lane_ctx, &prepared, &gs, isa, at_once)
                    .expect("a NEAT experiment")
                    .unwrap()
            });
        }
    }

    #[test]
    fn neat_batch_four_two_and_one_at_a_time_is_bitwise_the_reference() {
        assert_neat_batch_bitwise(7, 16);
    }

    #[test]
    fn neat_batch_with_several_and_partial_groups_is_bitwise_the_reference() {
        assert_neat_batch_bitwise(5, 21);
        assert_neat_batch_bitwise(4, 40);
    }

    #[test]
    fn neat_batch_refuses_a_bad_genome_with_its_index() {
        let exp = Experiment::new(
            ExperimentSpec {
                controller: ControllerSpec::Neat(NeatSpec::default()),
                ..ExperimentSpec::default()
            },
            3,
        )
        .unwrap();
        let spec = exp.spec();
        let descs = epochs(spec, 3, "neat-batch-test", 0, 16);
        let prepared = PreparedEpoch::all(spec, &descs).unwrap();
        let good = Genome::Neat(random_desc(5, 2, 1));
        let mut broken = random_desc(5, 2, 2);
        broken.links[0].weight = f64::NAN;
        let gs = [good.clone(), good, Genome::Neat(broken.clone())];
        let err = evaluate_neat_batch(
            spec,
            exp.context(),
            exp.lane_context(),
            &prepared,
            &gs,
            Isa::detect(),
        )
        .expect("a NEAT experiment")
        .unwrap_err();
        let want = build(&spec.controller, exp.context(), &Genome::Neat(broken))
            .err()
            .expect("a NaN weight is refused");
        assert_eq!(format!("{err:?}"), format!("{:?}", (2, want)));
        // A genome of the wrong kind: `build`'s error for it, with its index.
        let dense = Genome::Dense(vec![0.0; 3]);
        let err = evaluate_neat_batch(
            spec,
            exp.context(),
            exp.lane_context(),
            &prepared,
            &[gs[0].clone(), dense.clone()],
            Isa::detect(),
        )
        .expect("a NEAT experiment")
        .unwrap_err();
        let want = build(&spec.controller, exp.context(), &dense)
            .err()
            .expect("a dense genome is refused");
        assert_eq!(format!("{err:?}"), format!("{:?}", (1, want)));
        // No epochs, or not NEAT: not this path.
        assert!(evaluate_neat_batch(
            spec,
            exp.context(),
            exp.lane_context(),
            &[],
            &gs,
            Isa::detect()
        )
        .is_none());
        let esn = Experiment::new(ExperimentSpec::default(), 3).unwrap();
        assert!(evaluate_neat_batch(
            esn.spec(),
            esn.context(),
            esn.lane_context(),
            &prepared,
            &gs[..1],
            Isa::detect()
        )
        .is_none());
    }

    #[test]
    fn lockstep_build_refuses_bad_genomes_like_build() {
        let exp = Experiment::new(ExperimentSpec::default(), 3).unwrap();
        let spec = exp.spec();
        let lane_ctx = LaneContext::new(&spec.controller, exp.context()).unwrap();
        let mut g = vec![0.0; 200];
        g[5] = f64::INFINITY;
        for bad in [Genome::Dense(vec![0.0; 7]), Genome::Dense(g)] {
            let want = build(&spec.controller, exp.context(), &bad).err();
            let got = build_lanes(
                &spec.controller,
                exp.context(),
                &lane_ctx,
                &bad,
                Isa::detect(),
            )
            .err();
            assert!(want.is_some());
            assert_eq!(got, want);
        }
    }
}
