//! The narrow-band signed distance to a union of spheres, computed straight into OpenVDB-shaped
//! leaf buffers (8³ voxels, x-major) with rayon, touching only the leaves the band needs.
//!
//! For the union U of balls of radius r around the particles, the signed distance d_U is exact
//! outside U: d_U(y) = min_i |y − p_i| − r. Inside U no single sphere gives it, but every outside
//! voxel y is the centre of an empty ball of radius d_U(y) (it holds no point of U), so for x inside,
//! the depth −d_U(x), the distance to the complement, is at most |x − y| − d_U(y) for every outside
//! y, with equality for y on the surface normal through x's closest boundary point. The depth is
//! taken as the least of these bounds: over the outside voxels of a window around x for the inside
//! voxels next to an outside one, where the surface is, and by propagation deeper in (each inside
//! voxel takes the best of its 26 neighbours' balls, one voxel layer per Jacobi pass: the ball form
//! of the vector distance transform, Danielsson 1980, "Euclidean distance mapping", CGIP 14). Every
//! bound is an upper bound, met where the window holds a voxel on the normal; a ball of radius ρ
//! whose centre lies δ off the normal is off by about δ² / (2 (depth + ρ)), a small fraction of a
//! voxel with the balls of the outer band.
//!
//! The result is the level set φ = d_U + `offset` (positive `offset` erodes), stored where
//! |φ| < half width × voxel and marked active there; every other voxel of a stored leaf holds
//! ± half width by its sign. Work per leaf of 8³ voxels:
//! 1. the particles are binned in cells the size of a leaf;
//! 2. every leaf within reach of a cell is tested for coverage (which voxels lie within r of a
//!    particle: a scatter of r-balls, cheap);
//! 3. only leaves with an uncovered voxel (the surface leaves) get the exact outside distance (a
//!    scatter of balls of r + the outer band), and only they and the covered leaves within the inner
//!    band of them take part in the inside passes; deeper leaves are never visited beyond step 2.
//!
//! Every pass is a gather over leaves writing only its own leaf, so the result does not depend on
//! the thread count or the schedule.

use glam::Vec3;
use rayon::prelude::*;

/// Voxels per leaf edge (OpenVDB's `LeafNode<float, 3>`).
pub const LEAF_DIM: i32 = 8;
/// Voxels per leaf.
pub const LEAF_VOXELS: usize = 512;

/// One leaf of the band: voxel (x, y, z) of the leaf (each 0..8) at offset 64 x + 8 y + z, as in
/// OpenVDB; bit n of `active` (word n / 64) marks offset n active.
#[derive(Debug, Clone, PartialEq)]
pub struct BandLeaf {
    /// Index coordinates of the leaf's voxel (0, 0, 0), multiples of 8.
    pub origin: [i32; 3],
    /// Signed distance per voxel, m.
    pub values: Box<[f32; LEAF_VOXELS]>,
    /// Active mask.
    pub active: [u64; 8],
}

/// What to rasterise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SphereBand {
    /// Voxel edge, m: index (i, j, k) sits at (i, j, k) × voxel_size.
    pub voxel_size: f64,
    /// Sphere radius, m.
    pub particle_radius: f64,
    /// Band half width, voxels.
    pub half_width_voxels: f64,
    /// Added to the signed distance, m (positive erodes the union).
    pub offset: f64,
}

/// Offset of local voxel (x, y, z) in a leaf.
#[inline]
fn offset_of(x: usize, y: usize, z: usize) -> usize {
    (x << 6) | (y << 3) | z
}

/// A leaf coordinate (leaf index along each axis) packed into one sortable key, 21 bits per axis.
fn key(c: [i32; 3]) -> u64 {
    let m = |v: i32| (i64::from(v) + (1 << 20)) as u64 & 0x1f_ffff;
    (m(c[0]) << 42) | (m(c[1]) << 21) | m(c[2])
}

/// Leaf coordinates whose keys fit ([`key`]): ±2^20 leaves per axis.
fn key_fits(c: [i32; 3]) -> bool {
    c.iter().all(|&v| (-(1 << 20)..(1 << 20)).contains(&v))
}

/// The particles in index space (voxel units), sorted by leaf-sized cell.
struct Cells {
    /// Sorted unique cell keys.
    keys: Vec<u64>,
    /// Cell coordinates, as `keys`.
    coords: Vec<[i32; 3]>,
    /// Start of each cell's run in `points`, plus the end.
    starts: Vec<u32>,
    /// Particle centres, voxel units, grouped by cell.
    points: Vec<Vec3>,
}

impl Cells {
    fn new(positions: &[Vec3], inverse_voxel: f32) -> Self {
        let mut binned: Vec<(u64, u32, [i32; 3])> = positions
            .par_iter()
            .enumerate()
            .filter_map(|(i, &p)| {
                let q = p * inverse_voxel;
                if !q.is_finite() {
                    return None;
                }
                let c = (q / LEAF_DIM as f32).floor();
                let c = [c.x as i32, c.y as i32, c.z as i32];
                key_fits(c).then(|| (key(c), i as u32, c))
            })
            .collect();
        binned.par_sort_unstable_by_key(|&(k, i, _)| (k, i));
        let points = binned.par_iter().map(|&(_, i, _)| positions[i as usize] * inverse_voxel).collect();
        let (mut keys, mut coords, mut starts) = (Vec::new(), Vec::new(), Vec::new());
        for (n, &(k, _, c)) in binned.iter().enumerate() {
            if keys.last() != Some(&k) {
                keys.push(k);
                coords.push(c);
                starts.push(n as u32);
            }
        }
        starts.push(binned.len() as u32);
        Self { keys, coords, starts, points }
    }

    /// The particles of the cell at `c` (empty if none).
    fn cell(&self, c: [i32; 3]) -> &[Vec3] {
        if !key_fits(c) {
            return &[];
        }
        match self.keys.binary_search(&key(c)) {
            Ok(n) => &self.points[self.starts[n] as usize..self.starts[n + 1] as usize],
            Err(_) => &[],
        }
    }

    /// Calls `f` with the particles of every cell within `reach` cells of `c`, in a fixed order.
    fn for_each_near(&self, c: [i32; 3], reach: i32, mut f: impl FnMut(&[Vec3])) {
        for dx in -reach..=reach {
            for dy in -reach..=reach {
                for dz in -reach..=reach {
                    let points = self.cell([c[0] + dx, c[1] + dy, c[2] + dz]);
                    if !points.is_empty() {
                        f(points);
                    }
                }
            }
        }
    }
}

/// The voxel box of a leaf that a ball can touch: the ball's centre in leaf-local voxel units
/// and, per axis, the voxel range [⌈c − r⌉, ⌊c + r⌋] clamped to the leaf; `None` if it misses.
struct BallBox {
    local: Vec3,
    low: [usize; 3],
    high: [usize; 3],
}

impl BallBox {
    #[inline]
    fn of(origin: [i32; 3], centre: Vec3, radius: f32) -> Option<Self> {
        // By truncation: without SSE4.1, `ceil` and `floor` are calls.
        #[inline]
        fn lower(a: f32) -> usize {
            if a <= 0.0 {
                0
            } else {
                let t = a as usize;
                t + usize::from((t as f32) < a)
            }
        }
        #[inline]
        fn upper(b: f32) -> Option<usize> {
            (b >= 0.0).then(|| (b as usize).min(LEAF_DIM as usize - 1))
        }
        let local = centre - Vec3::new(origin[0] as f32, origin[1] as f32, origin[2] as f32);
        let high = [upper(local.x + radius)?, upper(local.y + radius)?, upper(local.z + radius)?];
        let low = [lower(local.x - radius), lower(local.y - radius), lower(local.z - radius)];
        (0..3).all(|a| low[a] <= high[a]).then_some(Self { local, low, high })
    }

    /// Calls `f(x, y, squared distance in the xy-plane)` for each z-row of the box that passes
    /// within `radius` of the centre.
    #[inline]
    fn for_each_row(&self, radius: f32, mut f: impl FnMut(usize, usize, f32)) {
        let r2 = radius * radius;
        for x in self.low[0]..=self.high[0] {
            let dx = x as f32 - self.local.x;
            let dx2 = dx * dx;
            for y in self.low[1]..=self.high[1] {
                let dy = y as f32 - self.local.y;
                let dxy2 = dx2 + dy * dy;
                if dxy2 < r2 {
                    f(x, y, dxy2);
                }
            }
        }
    }
}

/// The voxels of the leaf at `origin` within `radius` (voxel units) of `centre`: calls
/// `f(offset, squared distance)` for each.
#[inline]
fn for_each_voxel_in_ball(origin: [i32; 3], centre: Vec3, radius: f32, mut f: impl FnMut(usize, f32)) {
    let Some(ball) = BallBox::of(origin, centre, radius) else {
        return;
    };
    let r2 = radius * radius;
    ball.for_each_row(radius, |x, y, dxy2| {
        for z in ball.low[2]..=ball.high[2] {
            let dz = z as f32 - ball.local.z;
            let d2 = dxy2 + dz * dz;
            if d2 < r2 {
                f(offset_of(x, y, z), d2);
            }
        }
    });
}

/// `nearest[v]` ← min(`nearest[v]`, |v − `centre`|²) for the voxels of the leaf at `origin` within
/// `radius`, and for others of their z-rows (whole rows of 8, which vectorise): those get values of
/// at least `radius`², which the caller treats as beyond reach.
#[inline]
fn nearest_in_rows(origin: [i32; 3], centre: Vec3, radius: f32, nearest: &mut [f32; LEAF_VOXELS]) {
    let Some(ball) = BallBox::of(origin, centre, radius) else {
        return;
    };
    let dz2: [f32; 8] = std::array::from_fn(|z| (z as f32 - ball.local.z) * (z as f32 - ball.local.z));
    ball.for_each_row(radius, |x, y, dxy2| {
        let row = &mut nearest[offset_of(x, y, 0)..][..8];
        for (n, &d) in row.iter_mut().zip(&dz2) {
            *n = n.min(dxy2 + d);
        }
    });
}

/// d_U of each voxel of a leaf, voxels.
type LeafDistances = Box<[f32; LEAF_VOXELS]>;
/// The empty ball of each voxel of a leaf (centre xyz, radius w; voxel units).
type LeafBalls = Box<[glam::Vec4; LEAF_VOXELS]>;

/// A leaf taking part in the inside passes.
struct WorkLeaf {
    origin: [i32; 3],
    /// Voxels within r of a particle (inside U).
    covered: [u64; 8],
    /// d_U per voxel, voxels: exact outside (+∞ beyond the reach), the best bound inside (−∞
    /// while unknown).
    distance: LeafDistances,
    /// The empty ball (centre xyz, radius w; voxel units) the distance comes from, where finite.
    ball: LeafBalls,
}

#[inline]
fn bit(mask: &[u64; 8], n: usize) -> bool {
    mask[n >> 6] >> (n & 63) & 1 == 1
}

/// Index coordinates of voxel `v` of the leaf at `origin`, as a vector.
#[inline]
fn voxel_position(origin: [i32; 3], v: usize) -> Vec3 {
    Vec3::new((origin[0] + (v >> 6) as i32) as f32, (origin[1] + ((v >> 3) & 7) as i32) as f32, (origin[2] + (v & 7) as i32) as f32)
}

/// The band of the union of spheres around `positions` (m): see the module docs. Where
/// `lower_bound(x)` (x in m) gives a value, the level set there is at least that value: φ ← max(φ,
/// bound), the difference with a collider's solid whose signed distance is −bound
/// ([`super::clip`]); it is asked only for voxels of the leaves the band visits, with the band's
/// half width (m) as the reach beyond which it may answer `None`.
pub fn sphere_union_band(positions: &[Vec3], band: &SphereBand, lower_bound: &(dyn Fn(Vec3, f32) -> Option<f32> + Sync)) -> Vec<BandLeaf> {
    let inverse_voxel = (1.0 / band.voxel_size) as f32;
    let radius = (band.particle_radius / band.voxel_size) as f32;
    let half_width = band.half_width_voxels as f32;
    let offset = (band.offset / band.voxel_size) as f32;
    // The band in d_U (voxels): from −(half width + offset) inside to half width − offset outside.
    let outer = (half_width - offset).max(0.0);
    let inner = (half_width + offset).max(0.0);
    let reach = radius + outer;
    let cells = Cells::new(positions, inverse_voxel);
    if cells.points.is_empty() {
        return Vec::new();
    }
    let leaf = LEAF_DIM as f32;
    let cell_reach = (reach / leaf).ceil() as i32;
    let cover_reach = (radius / leaf).ceil() as i32;
    let inner_leaves = (inner / leaf).ceil().max(1.0) as i32;

    // Every leaf within reach of a particle's cell.
    let mut candidates: Vec<(u64, [i32; 3])> = cells
        .coords
        .par_iter()
        .flat_map_iter(|&c| {
            let span = -cell_reach..=cell_reach;
            span.clone().flat_map(move |dx| {
                let span = span.clone();
                span.clone().flat_map(move |dy| span.clone().map(move |dz| [c[0] + dx, c[1] + dy, c[2] + dz]))
            })
        })
        .filter(|&c| key_fits(c))
        .map(|c| (key(c), c))
        .collect();
    candidates.par_sort_unstable_by_key(|&(k, _)| k);
    candidates.dedup_by_key(|&mut (k, _)| k);

    // Coverage of every candidate leaf.
    let coverage: Vec<[u64; 8]> = candidates
        .par_iter()
        .map(|&(_, c)| {
            let origin = c.map(|v| v * LEAF_DIM);
            let mut covered = [0u64; 8];
            cells.for_each_near(c, cover_reach, |points| {
                if full_mask(&covered) {
                    return;
                }
                for &p in points {
                    for_each_voxel_in_ball(origin, p, radius, |n, _| covered[n >> 6] |= 1 << (n & 63));
                }
            });
            covered
        })
        .collect();
    let full = |n: usize| full_mask(&coverage[n]);
    let index_of = |c: [i32; 3]| if key_fits(c) { candidates.binary_search_by_key(&key(c), |&(k, _)| k).ok() } else { None };
    // Surface leaves have an uncovered voxel; a covered leaf within the inner band of one (or of
    // a leaf beyond reach, which is all outside) takes part in the inside passes too.
    let working: Vec<usize> = (0..candidates.len())
        .into_par_iter()
        .filter(|&n| {
            if !full(n) {
                return true;
            }
            let c = candidates[n].1;
            let r = inner_leaves;
            (-r..=r).any(|dx| {
                (-r..=r).any(|dy| (-r..=r).any(|dz| index_of([c[0] + dx, c[1] + dy, c[2] + dz]).is_none_or(|m| !full(m))))
            })
        })
        .collect();

    // Exact distance outside U; each outside voxel is its own empty ball.
    let mut work: Vec<WorkLeaf> = working
        .par_iter()
        .map(|&n| {
            let c = candidates[n].1;
            let origin = c.map(|v| v * LEAF_DIM);
            let covered = coverage[n];
            let mut distance = Box::new([f32::NEG_INFINITY; LEAF_VOXELS]);
            let mut ball = Box::new([glam::Vec4::ZERO; LEAF_VOXELS]);
            if !full(n) {
                let mut nearest = [f32::INFINITY; LEAF_VOXELS];
                cells.for_each_near(c, cell_reach, |points| {
                    for &p in points {
                        nearest_in_rows(origin, p, reach, &mut nearest);
                    }
                });
                let reach2 = reach * reach;
                for v in 0..LEAF_VOXELS {
                    if bit(&covered, v) {
                        continue;
                    }
                    let d = if nearest[v] < reach2 { nearest[v].sqrt() - radius } else { f32::INFINITY };
                    distance[v] = d;
                    ball[v] = voxel_position(origin, v).extend(d);
                }
            }
            WorkLeaf { origin, covered, distance, ball }
        })
        .collect();

    let neighbours = neighbour_table(&work);
    bound_from_window(&mut work, &neighbours, outer);
    propagate_inside(&mut work, &neighbours, inner);

    // φ = d_U + offset, voxel units → m.
    let voxel = band.voxel_size as f32;
    let background = half_width * voxel;
    work.into_par_iter()
        .filter_map(|w| {
            let mut values = Box::new([0.0f32; LEAF_VOXELS]);
            let mut active = [0u64; 8];
            for v in 0..LEAF_VOXELS {
                let mut phi = (w.distance[v] + offset).clamp(-half_width, half_width);
                if let Some(bound) = lower_bound(voxel_position(w.origin, v) * voxel, background) {
                    phi = phi.max(bound / voxel);
                }
                if phi.abs() < half_width {
                    values[v] = phi * voxel;
                    active[v >> 6] |= 1 << (v & 63);
                } else {
                    values[v] = background.copysign(phi);
                }
            }
            active.iter().any(|&a| a != 0).then_some(BandLeaf { origin: w.origin, values, active })
        })
        .collect()
}

/// Each leaf's 27 neighbours in `work` (sorted by leaf key; itself at 13), by slot (dx + 1) × 9 +
/// (dy + 1) × 3 + dz + 1.
fn neighbour_table(work: &[WorkLeaf]) -> Vec<[Option<u32>; 27]> {
    let keys: Vec<u64> = work.iter().map(|w| key(w.origin.map(|v| v.div_euclid(LEAF_DIM)))).collect();
    let find = |c: [i32; 3]| if key_fits(c) { keys.binary_search(&key(c)).ok() } else { None };
    work.par_iter()
        .map(|w| {
            let c = w.origin.map(|v| v.div_euclid(LEAF_DIM));
            let mut n = [None; 27];
            for (slot, entry) in n.iter_mut().enumerate() {
                let d = [slot as i32 / 9 - 1, (slot as i32 / 3) % 3 - 1, slot as i32 % 3 - 1];
                *entry = find([c[0] + d[0], c[1] + d[1], c[2] + d[2]]).map(|i| i as u32);
            }
            n
        })
        .collect()
}

/// A run of one z-row of a leaf block padded by a margin, lying in one of the leaf's 27
/// neighbours: `length` voxels from `block` in the padded block (index (x × e + y) × e + z with
/// e = 8 + 2 margin) are the neighbour at `slot`'s voxels from `offset` (a leaf's z runs are
/// contiguous, and a segment stays within one byte of its masks).
#[derive(Debug, Clone, Copy)]
struct Segment {
    block: usize,
    slot: usize,
    offset: usize,
    length: usize,
}

/// The segments of a leaf block padded by `margin` voxels (≤ 8) on every side, in block order.
fn padded_segments(margin: usize) -> Vec<Segment> {
    let edge = LEAF_DIM as usize + 2 * margin;
    let m = margin as i32;
    let dim = LEAF_DIM as usize;
    // Along z: (the neighbour's slot step, its first voxel, the length).
    let parts = [(0, dim - margin, margin), (1, 0, dim), (2, 0, margin)];
    let mut segments = Vec::with_capacity(3 * edge * edge);
    for x in 0..edge {
        let lx = x as i32 - m;
        for y in 0..edge {
            let ly = y as i32 - m;
            let slot = ((lx.div_euclid(LEAF_DIM) + 1) * 9 + (ly.div_euclid(LEAF_DIM) + 1) * 3) as usize;
            let row = offset_of(lx.rem_euclid(LEAF_DIM) as usize, ly.rem_euclid(LEAF_DIM) as usize, 0);
            let mut block = (x * edge + y) * edge;
            for (step, first, length) in parts {
                if length > 0 {
                    segments.push(Segment { block, slot: slot + step, offset: row + first, length });
                }
                block += length;
            }
        }
    }
    segments
}

/// The `length` bits of `mask` from `offset` (within one byte of it), lowest first.
#[inline]
fn mask_bits(mask: &[u64; 8], offset: usize, length: usize) -> u64 {
    (mask[offset >> 6] >> (offset & 63)) & ((1u64 << length) - 1)
}

/// One step of a window: the offset, its length and its stride in a padded array.
#[derive(Debug, Clone, Copy)]
struct Step {
    offset: Vec3,
    length: f32,
    stride: isize,
}

/// Offsets d ≠ 0 with |d| ≤ `radius`, nearest first, as steps in a padded array of edge `edge`.
fn window(radius: f32, edge: usize) -> Vec<Step> {
    let r = radius.floor() as i32;
    let e = edge as isize;
    let mut steps = Vec::new();
    for dx in -r..=r {
        for dy in -r..=r {
            for dz in -r..=r {
                let offset = Vec3::new(dx as f32, dy as f32, dz as f32);
                let length = offset.length();
                if length > 0.0 && length <= radius {
                    steps.push(Step { offset, length, stride: (dx as isize * e + dy as isize) * e + dz as isize });
                }
            }
        }
    }
    steps.sort_by(|a, b| a.length.total_cmp(&b.length).then(a.stride.cmp(&b.stride)));
    steps
}

/// The depth bound of the covered voxels next to an outside voxel (a 26-neighbour), from every
/// outside voxel's ball within the window that can improve it: |x − y| − d_U(y) over outside
/// voxels y with |x − y| ≤ √3 + `outer`.
fn bound_from_window(work: &mut [WorkLeaf], neighbours: &[[Option<u32>; 27]], outer: f32) {
    let margin = ((3f32.sqrt() + outer).ceil() as usize).min(LEAF_DIM as usize);
    let reach = (3f32.sqrt() + outer).min(margin as f32);
    let edge = LEAF_DIM as usize + 2 * margin;
    let segments = padded_segments(margin);
    let steps = window(reach, edge);
    let adjacent: Vec<isize> = steps.iter().filter(|s| s.length < 1.8).map(|s| s.stride).collect();
    let updates: Vec<Option<(LeafDistances, LeafBalls)>> = work
        .par_iter()
        .zip(neighbours)
        .map(|(w, around)| {
            if full_mask(&w.covered) && around.iter().flatten().all(|&n| full_mask(&work[n as usize].covered)) || w.covered == [0; 8] {
                return None;
            }
            let outside = outside_block(work, around, &segments, edge * edge * edge);
            let mut distance = w.distance.clone();
            let mut ball = w.ball.clone();
            for v in 0..LEAF_VOXELS {
                if !bit(&w.covered, v) {
                    continue;
                }
                let (x, y, z) = (v >> 6, (v >> 3) & 7, v & 7);
                let centre = ((x + margin) * edge + y + margin) * edge + z + margin;
                if !adjacent.iter().any(|&s| !outside[centre.wrapping_add_signed(s)].is_nan()) {
                    continue;
                }
                let mut best = (f32::INFINITY, glam::Vec4::ZERO);
                for step in &steps {
                    if step.length - outer >= best.0 {
                        break;
                    }
                    let d = outside[centre.wrapping_add_signed(step.stride)];
                    if step.length - d < best.0 {
                        best = (step.length - d, (voxel_position(w.origin, v) + step.offset).extend(d));
                    }
                }
                if best.0.is_finite() {
                    distance[v] = -best.0;
                    ball[v] = best.1;
                }
            }
            Some((distance, ball))
        })
        .collect();
    for (w, update) in work.iter_mut().zip(updates) {
        if let Some((distance, ball)) = update {
            w.distance = distance;
            w.ball = ball;
        }
    }
}

/// The outside distances d_U ≥ 0 of a leaf block padded as `segments` say, read from its 27
/// neighbours `around`; NaN where inside, unknown or without a leaf.
fn outside_block(work: &[WorkLeaf], around: &[Option<u32>; 27], segments: &[Segment], voxels: usize) -> Vec<f32> {
    let mut block = vec![f32::NAN; voxels];
    for s in segments {
        if let Some(leaf) = around[s.slot] {
            let source = &work[leaf as usize].distance[s.offset..][..s.length];
            for (out, &d) in block[s.block..][..s.length].iter_mut().zip(source) {
                if d.is_finite() && d >= 0.0 {
                    *out = d;
                }
            }
        }
    }
    block
}

#[inline]
fn full_mask(mask: &[u64; 8]) -> bool {
    mask.iter().all(|&w| w == u64::MAX)
}

/// Ball propagation into the covered voxels of `work` (Jacobi passes over the 26 neighbours): each
/// pass, a covered voxel next to a voxel whose ball changed in the pass before takes the best of
/// those balls if it improves its depth bound. Starting from every voxel with a ball, this is the
/// full Jacobi iteration (a ball once offered is never better later), without revisiting what
/// cannot change. Depths beyond `inner` + 1 voxel are not recorded, which ends the front past the
/// band.
fn propagate_inside(work: &mut [WorkLeaf], neighbours: &[[Option<u32>; 27]], inner: f32) {
    let edge = LEAF_DIM as usize + 2;
    let segments = padded_segments(1);
    let steps: Vec<isize> = window(1.8, edge).into_iter().map(|s| s.stride).collect();
    let limit = inner + 1.0;
    let mut changed: Vec<[u64; 8]> = work
        .par_iter()
        .map(|w| {
            let mut mask = [0u64; 8];
            for v in 0..LEAF_VOXELS {
                if w.distance[v].is_finite() {
                    mask[v >> 6] |= 1 << (v & 63);
                }
            }
            mask
        })
        .collect();
    loop {
        let updated: Vec<Vec<(u16, f32, glam::Vec4)>> = work
            .par_iter()
            .zip(neighbours)
            .map(|(w, around)| {
                if w.covered == [0; 8] || around.iter().flatten().all(|&n| changed[n as usize] == [0; 8]) {
                    return Vec::new();
                }
                let mut balls = [glam::Vec4::ZERO; PADDED_ONE];
                let mut fresh = [false; PADDED_ONE];
                for s in &segments {
                    let Some(leaf) = around[s.slot] else { continue };
                    let bits = mask_bits(&changed[leaf as usize], s.offset, s.length);
                    for k in (0..s.length).filter(|k| bits >> k & 1 == 1) {
                        balls[s.block + k] = work[leaf as usize].ball[s.offset + k];
                        fresh[s.block + k] = true;
                    }
                }
                let near_fresh = dilated(&fresh, edge);
                let mut improved = Vec::new();
                for v in 0..LEAF_VOXELS {
                    let (x, y, z) = (v >> 6, (v >> 3) & 7, v & 7);
                    let centre = ((x + 1) * edge + y + 1) * edge + z + 1;
                    if !bit(&w.covered, v) || !near_fresh[centre] {
                        continue;
                    }
                    let here = voxel_position(w.origin, v);
                    let mut best = (-w.distance[v]).min(limit);
                    let mut best_ball = None;
                    for &step in &steps {
                        let i = centre.wrapping_add_signed(step);
                        if fresh[i] {
                            let b = balls[i];
                            let depth = here.distance(b.truncate()) - b.w;
                            if depth < best {
                                best = depth;
                                best_ball = Some(b);
                            }
                        }
                    }
                    if let Some(b) = best_ball {
                        improved.push((v as u16, -best, b));
                    }
                }
                improved
            })
            .collect();
        changed.iter_mut().for_each(|c| *c = [0; 8]);
        let mut any = false;
        for ((w, improved), flag) in work.iter_mut().zip(updated).zip(changed.iter_mut()) {
            for (v, distance, ball) in improved {
                let v = usize::from(v);
                w.distance[v] = distance;
                w.ball[v] = ball;
                flag[v >> 6] |= 1 << (v & 63);
                any = true;
            }
        }
        if !any {
            break;
        }
    }
}

/// `mask` (a cube of edge `edge`, index (x × e + y) × e + z) dilated by one voxel towards its 26
/// neighbours: which voxels have a set voxel among their neighbours or are set themselves. Only
/// the voxels off the cube's faces are meaningful. Three passes of three reads instead of 27.
fn dilated(mask: &[bool; PADDED_ONE], edge: usize) -> [bool; PADDED_ONE] {
    let mut along_z = [false; PADDED_ONE];
    for i in 1..PADDED_ONE - 1 {
        along_z[i] = mask[i - 1] | mask[i] | mask[i + 1];
    }
    let mut along_y = [false; PADDED_ONE];
    for i in edge..PADDED_ONE - edge {
        along_y[i] = along_z[i - edge] | along_z[i] | along_z[i + edge];
    }
    let plane = edge * edge;
    let mut along_x = [false; PADDED_ONE];
    for i in plane..PADDED_ONE - plane {
        along_x[i] = along_y[i - plane] | along_y[i] | along_y[i + plane];
    }
    along_x
}

/// Voxels of a leaf padded by one voxel on every side.
const PADDED_ONE: usize = (LEAF_DIM as usize + 2) * (LEAF_DIM as usize + 2) * (LEAF_DIM as usize + 2);

#[cfg(test)]
mod tests {
    use super::*;

    fn value_at(leaves: &[BandLeaf], ijk: [i32; 3]) -> Option<(f32, bool)> {
        let origin = ijk.map(|v| v.div_euclid(LEAF_DIM) * LEAF_DIM);
        let leaf = leaves.iter().find(|l| l.origin == origin)?;
        let n = offset_of(
            (ijk[0] - origin[0]) as usize,
            (ijk[1] - origin[1]) as usize,
            (ijk[2] - origin[2]) as usize,
        );
        Some((leaf.values[n], bit(&leaf.active, n)))
    }

    #[test]
    fn one_sphere_is_its_exact_signed_distance_on_the_band() {
        // A single ball of radius 10 voxels: outside, d_U(x) = |x − p| − r exactly; inside, the
        // ball bounds are upper bounds on the depth, off by δ² / (2 (depth + ρ)) for a ball of
        // radius ρ up to the outer band (3 voxels) whose centre lies δ ≤ √3/2 voxel off the normal:
        // at most 0.375 / (2 · 3) ≈ 0.06 voxel for the voxels next to the surface (window), more
        // deeper in where the propagated balls are those of the shallower voxels (measured 0.061
        // next to the surface, 0.086 anywhere).
        let voxel = 0.01;
        let centre = Vec3::new(0.123, -0.051, 0.2);
        let band = SphereBand { voxel_size: voxel, particle_radius: 0.1, half_width_voxels: 3.0, offset: 0.0 };
        let leaves = sphere_union_band(&[centre], &band, &|_, _| None);
        let (mut outside, mut inside) = (0.0f32, 0.0f32);
        let mut inside_errors = Vec::new();
        for leaf in &leaves {
            for n in 0..LEAF_VOXELS {
                let x = voxel_position(leaf.origin, n) * voxel as f32;
                let exact = x.distance(centre) - 0.1;
                let active = bit(&leaf.active, n);
                // Active within the band, less the inside error allowed below.
                if exact.abs() < 0.0285 {
                    assert!(active, "{x}: {exact}");
                }
                if !active {
                    continue;
                }
                let error = (leaf.values[n] - exact) / voxel as f32;
                if exact >= 0.0 {
                    outside = outside.max(error.abs());
                } else {
                    // Upper bounds on the depth: never shallower than the truth.
                    assert!(error <= 1e-4, "{x}: {} vs {exact}", leaf.values[n]);
                    inside = inside.max(-error);
                    inside_errors.push((exact / voxel as f32, -error));
                }
            }
        }
        let near = inside_errors.iter().filter(|e| e.0 > -1.0).map(|e| e.1).fold(0.0, f32::max);
        eprintln!("outside worst {outside}, inside worst {inside} voxel, within 1 voxel of the surface {near}");
        assert!(outside < 1e-4, "{outside}");
        assert!(near < 0.07, "{near}");
        assert!(inside < 0.1, "{inside}");
    }

    #[test]
    fn the_offset_moves_the_zero_crossing_and_deep_leaves_are_left_out() {
        // A 24³ lattice block (spacing 2 voxels, radius 2 voxels): the union's top face stands
        // about 1.8 voxels above the top layer; eroding by one voxel moves every value by one
        // voxel, and the deep interior (more than the band below the faces) stores no leaf.
        let voxel = 0.005f32;
        let spacing = 2.0 * voxel;
        let mut points = Vec::new();
        for i in 0..24 {
            for j in 0..24 {
                for k in 0..24 {
                    points.push(Vec3::new(i as f32, j as f32, k as f32) * spacing);
                }
            }
        }
        let band = SphereBand { voxel_size: f64::from(voxel), particle_radius: f64::from(spacing), half_width_voxels: 3.0, offset: 0.0 };
        let plain = sphere_union_band(&points, &band, &|_, _| None);
        let eroded = sphere_union_band(&points, &SphereBand { offset: f64::from(voxel), ..band }, &|_, _| None);
        // Above the middle of the top face, on a particle column: exactly z − top − r.
        let top = 23.0 * 2.0;
        for dz in [1, 2, 3] {
            let ijk = [24, 24, top as i32 + 2 + dz];
            let (phi, active) = value_at(&plain, ijk).unwrap();
            let exact = (dz as f32 + 2.0 - 2.0) * voxel;
            assert!(active == (dz < 3) && (phi - exact).abs() < 1e-6, "{ijk:?}: {phi} vs {exact}");
            let (eroded_phi, _) = value_at(&eroded, ijk).unwrap();
            if dz < 2 {
                assert!((eroded_phi - exact - voxel).abs() < 1e-6, "{eroded_phi}");
            }
        }
        // Just below the top face, inside: −(distance to the sphere tops above), within 5 % of a voxel.
        let (phi, active) = value_at(&plain, [24, 24, top as i32 + 1]).unwrap();
        assert!(active && (phi + voxel).abs() < 0.05 * voxel, "{phi}");
        // The centre of the block, 23 voxels from every face, has no leaf.
        assert!(value_at(&plain, [23, 23, 23]).is_none());
        // The result does not depend on the particle order.
        let mut reversed = points.clone();
        reversed.reverse();
        assert_eq!(sphere_union_band(&reversed, &band, &|_, _| None), plain);
    }
}
