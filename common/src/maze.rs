//! The Tolman maze (SPEC §1): an avenue with `n_b` dead-end branches
//! hanging south of it, walls as zero-thickness `f64` segments.
//!
//! All coordinates of a built [`Maze`] are in metres (`x` east, `y` north,
//! origin at the avenue's south-west corner); the spec's lengths in maze
//! units `u` are converted once, here.

use serde::{Deserialize, Serialize};

use crate::spec::{MazeKind, MazeSpec};

/// A point or vector in the plane, metres.
pub type Vec2 = [f64; 2];

/// A wall: the segment from `a` to `b`, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    /// One end.
    pub a: Vec2,
    /// The other end.
    pub b: Vec2,
}

impl Segment {
    /// The segment `a`-`b`.
    pub const fn new(a: Vec2, b: Vec2) -> Self {
        Self { a, b }
    }
}

/// An axis-aligned rectangle `[x0, x1] × [y0, y1]`, metres, bounds included.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Rect {
    pub x0: f64,
    pub x1: f64,
    pub y0: f64,
    pub y1: f64,
}

impl Rect {
    /// Whether `p` lies in the rectangle (bounds included).
    #[inline]
    pub fn contains(&self, p: Vec2) -> bool {
        p[0] >= self.x0 && p[0] <= self.x1 && p[1] >= self.y0 && p[1] <= self.y1
    }
}

/// One maze, ready to simulate. Metres throughout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Maze {
    /// `d`, u.
    pub d: f64,
    /// `d'`, u.
    pub d_prime: f64,
    /// Metres per maze unit.
    pub unit: f64,
    /// Corridor width `w`, m.
    pub width: f64,
    /// Branch length `L`, m.
    pub branch_length: f64,
    /// West edges `b_i` of the branches, m (index 0 is branch 1).
    pub branch_x: Vec<f64>,
    /// 0-based index of the target branch.
    pub target_index: usize,
    /// East end of the avenue `x_end`, m.
    pub x_end: f64,
    /// Whether a wall closes the east end (the fixed maze).
    pub east_closed: bool,
    /// All walls.
    pub walls: Vec<Segment>,
    /// Each wall's bounding box (same order as `walls`), for broad phases.
    pub wall_boxes: Vec<Rect>,
    /// Broad-phase index of the walls by `x` (an accelerator only: without
    /// it, or outside it, queries scan every wall). Not serialised.
    #[serde(skip)]
    pub grid: WallGrid,
    /// The target `x* = (b_t + w/2, -L + w/2)`, m.
    pub target: Vec2,
    /// The target-branch entry `z* = (b_t + w/2, w/2)`, m.
    pub entry: Vec2,
    /// The region that counts as reached: `b_t ≤ x ≤ b_t + w`,
    /// `-L ≤ y ≤ -L/2`, m.
    pub target_region: Rect,
}

impl Maze {
    /// The maze of `spec` with the given `d` and `d'` (u). The east end is
    /// closed when `spec.kind` is [`MazeKind::Fixed`]. `spec` must be valid
    /// and `d`, `d'` finite and positive (see [`crate::epoch::EpochDesc`]).
    pub fn new(spec: &MazeSpec, d: f64, d_prime: f64) -> Self {
        Self::with_east_end(spec, d, d_prime, Self::closed_east(spec))
    }

    /// Whether [`Self::new`] closes the east end: for a fixed-maze spec.
    pub fn closed_east(spec: &MazeSpec) -> bool {
        spec.kind == MazeKind::Fixed
    }

    /// The fixed maze of SPEC §1: `d = fixed_d`, `d' = fixed_d_prime`, east
    /// end closed.
    pub fn fixed(spec: &MazeSpec) -> Self {
        Self::with_east_end(spec, spec.fixed_d, spec.fixed_d_prime, true)
    }

    /// Geometry with an explicit east end.
    pub fn with_east_end(spec: &MazeSpec, d: f64, d_prime: f64, east_closed: bool) -> Self {
        // Placeholders: `rebuild` sets every field.
        let mut maze = Self {
            d,
            d_prime,
            unit: 0.0,
            width: 0.0,
            branch_length: 0.0,
            branch_x: Vec::new(),
            target_index: 0,
            x_end: 0.0,
            east_closed,
            walls: Vec::new(),
            wall_boxes: Vec::new(),
            grid: WallGrid::default(),
            target: [0.0; 2],
            entry: [0.0; 2],
            target_region: Rect::default(),
        };
        maze.rebuild(spec, d, d_prime, east_closed);
        maze
    }

    /// Make this maze [`Self::with_east_end`]`(spec, d, d_prime,
    /// east_closed)` in place, reusing its vectors (an epoch's maze is
    /// rebuilt at every generation), without a wall grid (see
    /// [`Self::build_grid`]).
    pub fn rebuild(&mut self, spec: &MazeSpec, d: f64, d_prime: f64, east_closed: bool) {
        let u = spec.unit;
        let w = spec.width * u;
        let l = spec.branch_length * u;
        let n = spec.branches;
        let mut branch_x = std::mem::take(&mut self.branch_x);
        branch_x.clear();
        branch_x.extend((0..n).map(|i| (d + i as f64 * (spec.width + d_prime)) * u));
        let x_end = branch_x[n - 1] + w + spec.tail * u;

        let mut walls = std::mem::take(&mut self.walls);
        walls.clear();
        walls.reserve(4 * n + 4);
        // West wall, north wall.
        walls.push(Segment::new([0.0, 0.0], [0.0, w]));
        walls.push(Segment::new([0.0, w], [x_end, w]));
        // South wall pieces between the openings.
        let mut x = 0.0;
        for &b in &branch_x {
            walls.push(Segment::new([x, 0.0], [b, 0.0]));
            x = b + w;
        }
        if x_end > x {
            walls.push(Segment::new([x, 0.0], [x_end, 0.0]));
        }
        // Branches: west, east, south (dead end).
        for &b in &branch_x {
            walls.push(Segment::new([b, 0.0], [b, -l]));
            walls.push(Segment::new([b + w, 0.0], [b + w, -l]));
            walls.push(Segment::new([b, -l], [b + w, -l]));
        }
        if east_closed {
            walls.push(Segment::new([x_end, 0.0], [x_end, w]));
        }

        let mut wall_boxes = std::mem::take(&mut self.wall_boxes);
        wall_boxes.clear();
        wall_boxes.extend(walls.iter().map(|s| Rect {
            x0: s.a[0].min(s.b[0]),
            x1: s.a[0].max(s.b[0]),
            y0: s.a[1].min(s.b[1]),
            y1: s.a[1].max(s.b[1]),
        }));
        let target_index = spec.target_branch - 1;
        let bt = branch_x[target_index];
        let mut grid = std::mem::take(&mut self.grid);
        grid.clear();
        *self = Self {
            d,
            d_prime,
            unit: u,
            width: w,
            branch_length: l,
            branch_x,
            target_index,
            x_end,
            east_closed,
            walls,
            wall_boxes,
            grid,
            target: [bt + 0.5 * w, -l + 0.5 * w],
            entry: [bt + 0.5 * w, 0.5 * w],
            target_region: Rect {
                x0: bt,
                x1: bt + w,
                y0: -l,
                y1: -0.5 * l,
            },
        };
    }

    /// The robot's nominal start `(w/2, w/2)`, m.
    pub fn start(&self) -> Vec2 {
        [0.5 * self.width, 0.5 * self.width]
    }

    /// Whether the robot's centre `p` is in the target-branch region
    /// (SPEC §4 "reached").
    #[inline]
    pub fn in_target_region(&self, p: Vec2) -> bool {
        self.target_region.contains(p)
    }

    /// The 0-based branch that `p` has *entered* (centre inside the branch's
    /// x-range and at least `w/2` below the avenue, SPEC §4), if any.
    pub fn entered_branch(&self, p: Vec2) -> Option<usize> {
        if p[1] > -0.5 * self.width {
            return None;
        }
        self.branch_x
            .iter()
            .position(|&b| p[0] >= b && p[0] <= b + self.width)
    }

    /// Whether a centre at `p` has left the maze through its open east end.
    #[inline]
    pub fn beyond_east_end(&self, p: Vec2) -> bool {
        !self.east_closed && p[0] > self.x_end
    }

    /// Squared distance from `p` (m) to `q` (m), in u².
    #[inline]
    pub fn d2_u(&self, p: Vec2, q: Vec2) -> f64 {
        let dx = p[0] - q[0];
        let dy = p[1] - q[1];
        (dx * dx + dy * dy) / (self.unit * self.unit)
    }

    /// Build the broad-phase index: cells of `w` along `x`, each listing the
    /// walls within `margin` m of it (choose `margin` to cover the sensors'
    /// reach and a step's sweep; larger queries fall back to a full scan).
    pub fn build_grid(&mut self, margin: f64) {
        self.grid.rebuild(
            &self.walls,
            &self.wall_boxes,
            -margin,
            self.x_end + margin,
            self.width,
            margin,
        );
    }

    /// The walls (indices into `walls`) that may meet the x-range
    /// `[x0, x1]`: a superset, from the grid when it covers the range.
    #[inline]
    pub fn candidates(&self, x0: f64, x1: f64) -> Candidates<'_> {
        match self.grid.lookup(x0, x1) {
            Some(list) => Candidates::List(list.iter()),
            None => Candidates::All(0..self.walls.len() as u16),
        }
    }

    /// The walls that may meet the x-range `[x0, x1]` (a superset, as
    /// [`Self::candidates`]), split by orientation for the vectorised ray
    /// caster; `None` when no grid was built.
    #[inline]
    pub fn axis_walls(&self, x0: f64, x1: f64) -> Option<AxisWalls<'_>> {
        let g = &self.grid;
        g.axis_walls(g.cell(x0, x1).unwrap_or(g.cells.len()))
    }

    /// The boxes of the walls that may meet the x-range `[x0, x1]` (a
    /// superset, as [`Self::candidates`]) in chunks; `None` when no grid
    /// was built.
    #[inline]
    pub fn box_chunks(&self, x0: f64, x1: f64) -> Option<&[BoxChunk]> {
        let g = &self.grid;
        g.box_chunks(g.cell(x0, x1).unwrap_or(g.cells.len()))
    }

    /// Bounding box of all walls, m.
    pub fn bounds(&self) -> Rect {
        Rect {
            x0: 0.0,
            x1: self.x_end,
            y0: -self.branch_length,
            y1: self.width,
        }
    }
}

/// A set of walls split by orientation, each with its bounding box: what
/// [`crate::sensors::read_fast`] casts its rays on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisWalls<'a> {
    /// Horizontal walls (`a.y == b.y`): their `y`, m, and box.
    pub h: &'a [(f64, Rect)],
    /// Vertical walls (`a.x == b.x`, `a.y != b.y`): their `x`, m, and box.
    pub v: &'a [(f64, Rect)],
    /// Whether some wall of the set is neither.
    pub other: bool,
}

/// Where one set of [`AxisWalls`] lies in the grid's shared arrays.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct AxisRange {
    h: (u32, u32),
    v: (u32, u32),
    other: bool,
}

/// Append the walls `idx` to `h` / `v` by orientation.
fn split_axis(
    walls: &[Segment],
    boxes: &[Rect],
    idx: impl Iterator<Item = usize>,
    h: &mut Vec<(f64, Rect)>,
    v: &mut Vec<(f64, Rect)>,
) -> AxisRange {
    let (h0, v0) = (h.len() as u32, v.len() as u32);
    let mut other = false;
    for i in idx {
        let (w, b) = (&walls[i], boxes[i]);
        if w.a[1] == w.b[1] {
            h.push((w.a[1], b));
        } else if w.a[0] == w.b[0] {
            v.push((w.a[0], b));
        } else {
            other = true;
        }
    }
    AxisRange {
        h: (h0, h.len() as u32),
        v: (v0, v.len() as u32),
        other,
    }
}

/// A 1-D grid of wall lists along `x`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct WallGrid {
    x0: f64,
    cell: f64,
    /// `1 / cell` (a cell is found by multiplying; [`Self::cell`] then
    /// checks the range against the cell it found, so the rounding of the
    /// product can pick a neighbour, never a wrong list).
    inv_cell: f64,
    margin: f64,
    /// (start, end) into `idx` for each cell.
    cells: Vec<(u32, u32)>,
    idx: Vec<u16>,
    /// Each cell's walls by orientation, then every wall's (for queries
    /// the grid does not cover), as ranges of `axis_h` / `axis_v`.
    axis: Vec<AxisRange>,
    axis_h: Vec<(f64, Rect)>,
    axis_v: Vec<(f64, Rect)>,
    /// Each cell's wall boxes as [`BoxChunk`]s, then every wall's, as
    /// ranges of `chunks` (same layout as `axis`).
    chunk_ranges: Vec<(u32, u32)>,
    chunks: Vec<BoxChunk>,
}

/// Up to [`BoxChunk::N`] walls' boxes, one array per bound, for a broad
/// phase that tests them all at once; unused entries hold an empty box
/// (`x0 = +inf`, `x1 = -inf`, ...), which no comparison lets through.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C, align(64))]
pub struct BoxChunk {
    pub x0: [f64; BoxChunk::N],
    pub x1: [f64; BoxChunk::N],
    pub y0: [f64; BoxChunk::N],
    pub y1: [f64; BoxChunk::N],
    /// The walls' indices into [`Maze::walls`].
    pub wall: [u16; BoxChunk::N],
}

impl BoxChunk {
    /// Walls per chunk.
    pub const N: usize = 8;

    const EMPTY: BoxChunk = BoxChunk {
        x0: [f64::INFINITY; Self::N],
        x1: [f64::NEG_INFINITY; Self::N],
        y0: [f64::INFINITY; Self::N],
        y1: [f64::NEG_INFINITY; Self::N],
        wall: [0; Self::N],
    };
}

/// Append the boxes of walls `idx` to `out` as chunks; their range in `out`.
fn chunk_boxes(
    boxes: &[Rect],
    idx: impl Iterator<Item = usize>,
    out: &mut Vec<BoxChunk>,
) -> (u32, u32) {
    let start = out.len() as u32;
    for (k, i) in idx.enumerate() {
        let j = k % BoxChunk::N;
        if j == 0 {
            out.push(BoxChunk::EMPTY);
        }
        let (c, b) = (out.last_mut().expect("pushed"), &boxes[i]);
        (c.x0[j], c.x1[j], c.y0[j], c.y1[j]) = (b.x0, b.x1, b.y0, b.y1);
        c.wall[j] = i as u16;
    }
    (start, out.len() as u32)
}

impl WallGrid {
    /// No grid (every query scans all walls), keeping the vectors' memory.
    fn clear(&mut self) {
        self.x0 = 0.0;
        self.cell = 0.0;
        self.inv_cell = 0.0;
        self.margin = 0.0;
        self.cells.clear();
        self.chunk_ranges.clear();
        self.idx.clear();
        self.axis.clear();
        self.axis_h.clear();
        self.axis_v.clear();
        self.chunks.clear();
    }

    /// The grid of `walls` over `[x0, x1]` in cells of `cell` m, in place,
    /// in the memory of the grid it replaces (an epoch's maze builds its
    /// grid when it is prepared, once per epoch and generation); each
    /// vector is reserved once, to its final length.
    fn rebuild(
        &mut self,
        walls: &[Segment],
        boxes: &[Rect],
        x0: f64,
        x1: f64,
        cell: f64,
        margin: f64,
    ) {
        self.clear();
        if !(cell > 0.0 && margin >= 0.0 && x1 > x0) || boxes.len() > u16::MAX as usize {
            return;
        }
        let n = (((x1 - x0) / cell).ceil() as usize).clamp(1, 1 << 20);
        let mut cells = std::mem::take(&mut self.cells);
        cells.reserve(n);
        let mut idx = std::mem::take(&mut self.idx);
        idx.reserve(n.saturating_mul(boxes.len()).min(1 << 16));
        for c in 0..n {
            let cx0 = x0 + c as f64 * cell - margin;
            let cx1 = x0 + (c + 1) as f64 * cell + margin;
            let start = idx.len() as u32;
            for (i, b) in boxes.iter().enumerate() {
                if b.x1 >= cx0 && b.x0 <= cx1 {
                    idx.push(i as u16);
                }
            }
            cells.push((start, idx.len() as u32));
        }
        let listed = idx.len() + walls.len();
        let (mut axis_h, mut axis_v) = (
            std::mem::take(&mut self.axis_h),
            std::mem::take(&mut self.axis_v),
        );
        axis_h.reserve(listed);
        axis_v.reserve(listed);
        // Each cell's entry and then every wall's: one allocation (a
        // `collect` and a `push` would regrow it every time).
        let mut axis = std::mem::take(&mut self.axis);
        axis.reserve(n + 1);
        axis.extend(cells.iter().map(|&(s, e)| {
            let list = idx[s as usize..e as usize].iter().map(|&i| usize::from(i));
            split_axis(walls, boxes, list, &mut axis_h, &mut axis_v)
        }));
        axis.push(split_axis(
            walls,
            boxes,
            0..walls.len(),
            &mut axis_h,
            &mut axis_v,
        ));
        let n_chunks = cells
            .iter()
            .map(|&(s, e)| (e - s) as usize)
            .chain([boxes.len()])
            .map(|k| k.div_ceil(BoxChunk::N))
            .sum();
        let mut chunks = std::mem::take(&mut self.chunks);
        chunks.reserve(n_chunks);
        let mut chunk_ranges = std::mem::take(&mut self.chunk_ranges);
        chunk_ranges.reserve(n + 1);
        chunk_ranges.extend(cells.iter().map(|&(s, e)| {
            let list = idx[s as usize..e as usize].iter().map(|&i| usize::from(i));
            chunk_boxes(boxes, list, &mut chunks)
        }));
        chunk_ranges.push(chunk_boxes(boxes, 0..boxes.len(), &mut chunks));
        *self = Self {
            x0,
            cell,
            inv_cell: 1.0 / cell,
            margin,
            cells,
            idx,
            axis,
            axis_h,
            axis_v,
            chunk_ranges,
            chunks,
        };
    }

    /// Cell `c`'s wall boxes in chunks (`c == cells.len()`: every wall's).
    #[inline]
    fn box_chunks(&self, c: usize) -> Option<&[BoxChunk]> {
        let &(s, e) = self.chunk_ranges.get(c)?;
        Some(&self.chunks[s as usize..e as usize])
    }

    /// Cell `c`'s walls by orientation (`c == cells.len()`: every wall).
    fn axis_walls(&self, c: usize) -> Option<AxisWalls<'_>> {
        let r = self.axis.get(c)?;
        Some(AxisWalls {
            h: &self.axis_h[r.h.0 as usize..r.h.1 as usize],
            v: &self.axis_v[r.v.0 as usize..r.v.1 as usize],
            other: r.other,
        })
    }

    /// The list of the cell holding the middle of `[a, b]`, if that cell
    /// with its margin covers the whole range.
    #[inline]
    fn lookup(&self, a: f64, b: f64) -> Option<&[u16]> {
        let c = self.cell(a, b)?;
        let (s, e) = self.cells[c];
        Some(&self.idx[s as usize..e as usize])
    }

    /// The cell holding the middle of `[a, b]`, if that cell with its margin
    /// covers the whole range.
    #[inline]
    fn cell(&self, a: f64, b: f64) -> Option<usize> {
        if self.cells.is_empty() {
            return None;
        }
        let f = (0.5 * (a + b) - self.x0) * self.inv_cell;
        if !(f >= 0.0 && f < self.cells.len() as f64) {
            return None;
        }
        let c = f as usize;
        let cx0 = self.x0 + c as f64 * self.cell - self.margin;
        let cx1 = self.x0 + (c + 1) as f64 * self.cell + self.margin;
        if a < cx0 || b > cx1 {
            return None;
        }
        Some(c)
    }
}

/// Wall indices from [`Maze::candidates`].
pub enum Candidates<'a> {
    /// From the grid.
    List(std::slice::Iter<'a, u16>),
    /// Every wall.
    All(std::ops::Range<u16>),
}

impl Iterator for Candidates<'_> {
    type Item = usize;
    #[inline]
    fn next(&mut self) -> Option<usize> {
        match self {
            Candidates::List(it) => it.next().map(|&i| i as usize),
            Candidates::All(r) => r.next().map(usize::from),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_maze_rebuilt_in_place_equals_a_new_one_grid_and_all() {
        let spec = MazeSpec::default();
        let margin = 0.08;
        let mut m = Maze::with_east_end(&spec, 3.0, 2.0, false);
        m.build_grid(margin);
        for (d, dp, closed) in [(1.5, 4.0, true), (5.0, 1.0, false), (3.0, 2.0, false)] {
            let mut want = Maze::with_east_end(&spec, d, dp, closed);
            m.rebuild(&spec, d, dp, closed);
            assert_eq!(m, want, "rebuilt without a grid, as new");
            want.build_grid(margin);
            m.build_grid(margin);
            assert_eq!(m, want, "d = {d}, d' = {dp}, closed = {closed}");
        }
        // A grid that cannot be built leaves none, in place as new.
        m.build_grid(-1.0);
        let fresh = Maze::with_east_end(&spec, 3.0, 2.0, false);
        assert_eq!(m.grid, fresh.grid);
    }

    #[test]
    fn grid_candidates_cover_every_wall_in_range() {
        // Every wall whose box meets a query range is among the candidates,
        // with or without the grid, for many ranges.
        let mut m = Maze::new(&MazeSpec::default(), 7.3, 0.4);
        let all: Vec<Vec<usize>> = (0..500)
            .map(|k| {
                let a = -0.2 + k as f64 * 0.005;
                let b = a + 0.15;
                let mut v: Vec<usize> = m.candidates(a, b).collect();
                v.sort();
                v
            })
            .collect();
        m.build_grid(0.08);
        for (k, want_superset) in all.iter().enumerate() {
            let a = -0.2 + k as f64 * 0.005;
            let b = a + 0.15;
            let got: Vec<usize> = m.candidates(a, b).collect();
            for &i in want_superset {
                let wb = m.wall_boxes[i];
                if wb.x1 >= a && wb.x0 <= b {
                    assert!(got.contains(&i), "wall {i} missing for [{a}, {b}]");
                }
            }
        }
        // The grid does prune: in the middle of the avenue only a few walls.
        assert!(m.candidates(0.5, 0.6).count() <= 4);
    }

    #[test]
    fn box_chunks_hold_exactly_the_candidates_boxes() {
        // For a range the grid covers, a range it does not and a maze
        // without a grid: the chunks' walls are the candidates, each with
        // its own box, and every unused entry is an empty box.
        let spec = MazeSpec::default();
        let mut m = Maze::new(&spec, 10.0, 1.0);
        assert!(m.box_chunks(0.5, 0.6).is_none(), "no grid yet");
        m.build_grid(0.08);
        for (a, b) in [(0.5, 0.6), (1.42, 1.5), (-0.05, 0.05), (0.0, 2.0)] {
            let mut want: Vec<usize> = m.candidates(a, b).collect();
            let mut got = Vec::new();
            let chunks = m.box_chunks(a, b).expect("a grid");
            for c in chunks {
                for k in 0..BoxChunk::N {
                    if c.x0[k] == f64::INFINITY {
                        assert_eq!(
                            (c.x1[k], c.y0[k], c.y1[k]),
                            (f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY)
                        );
                        continue;
                    }
                    let i = usize::from(c.wall[k]);
                    let wb = m.wall_boxes[i];
                    assert_eq!(
                        (c.x0[k], c.x1[k], c.y0[k], c.y1[k]),
                        (wb.x0, wb.x1, wb.y0, wb.y1)
                    );
                    got.push(i);
                }
            }
            assert_eq!(chunks.len(), want.len().div_ceil(BoxChunk::N), "[{a}, {b}]");
            want.sort();
            got.sort();
            assert_eq!(got, want, "[{a}, {b}]");
        }
        assert_eq!(
            m.box_chunks(0.0, 2.0).map(|c| c.len()),
            Some(m.walls.len().div_ceil(BoxChunk::N))
        );
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn default_geometry_by_hand() {
        // d = 10, d' = 1, w = 1, L = 2.5, tail 2, u = 0.1 m:
        // b_i = 10, 12, 14, 16, 18 u; x_end = 18 + 1 + 2 = 21 u.
        let spec = MazeSpec::default();
        let m = Maze::new(&spec, 10.0, 1.0);
        let want = [1.0, 1.2, 1.4, 1.6, 1.8];
        for (b, w) in m.branch_x.iter().zip(want) {
            assert!(close(*b, w), "{b} vs {w}");
        }
        assert!(close(m.x_end, 2.1));
        assert!(close(m.target[0], 1.45) && close(m.target[1], -0.2));
        assert!(close(m.entry[0], 1.45) && close(m.entry[1], 0.05));
        let r = m.target_region;
        assert!(close(r.x0, 1.4) && close(r.x1, 1.5));
        assert!(close(r.y0, -0.25) && close(r.y1, -0.125));
        // west + north + 6 south pieces + 3 x 5 branch walls, east open.
        assert_eq!(m.walls.len(), 2 + 6 + 15);
        assert!(!m.east_closed);
        // The south wall has a gap exactly at each opening.
        let south: Vec<_> = m
            .walls
            .iter()
            .filter(|s| s.a[1] == 0.0 && s.b[1] == 0.0)
            .collect();
        assert_eq!(south.len(), 6);
        assert!(close(south[0].a[0], 0.0) && close(south[0].b[0], 1.0));
        assert!(close(south[1].a[0], 1.1) && close(south[1].b[0], 1.2));
        assert!(close(south[5].a[0], 1.9) && close(south[5].b[0], 2.1));
    }

    #[test]
    fn fixed_maze_closes_the_east_end() {
        let spec = MazeSpec::default();
        let m = Maze::fixed(&spec);
        assert_eq!((m.d, m.d_prime), (10.0, 1.0));
        assert!(m.east_closed);
        let east = m.walls.last().unwrap();
        assert!(close(east.a[0], 2.1) && close(east.b[0], 2.1));
        assert!(close(east.a[1], 0.0) && close(east.b[1], 0.1));
        assert!(!m.beyond_east_end([3.0, 0.05]));
        let open = Maze::new(&spec, 10.0, 1.0);
        assert!(open.beyond_east_end([2.1001, 0.05]));
        assert!(!open.beyond_east_end([2.1, 0.05]));
    }

    #[test]
    fn regions_by_hand() {
        let m = Maze::new(&MazeSpec::default(), 5.0, 1.0 / 3.0);
        // b_3 = 5 + 2 * (4/3) = 7.6667 u.
        let b3 = (5.0 + 2.0 * (1.0 + 1.0 / 3.0)) * 0.1;
        assert!(close(m.branch_x[2], b3));
        assert!(m.in_target_region([b3 + 0.05, -0.2]));
        assert!(m.in_target_region([b3, -0.125]));
        assert!(!m.in_target_region([b3 + 0.05, -0.12]));
        assert!(!m.in_target_region([b3 - 0.001, -0.2]));
        assert_eq!(m.entered_branch([b3 + 0.05, -0.05]), Some(2));
        assert_eq!(m.entered_branch([b3 + 0.05, -0.049]), None);
        assert_eq!(m.entered_branch([0.5 + 0.05, -0.2]), Some(0));
        assert_eq!(m.entered_branch([0.2, -0.2]), None);
        // u² distances
        assert!(close(m.d2_u([0.0, 0.0], [0.3, 0.4]), 25.0));
    }
}
