//! Uniform-grid neighbour search (cell size = support radius) and space-filling-curve ordering.
//!
//! Particles are bucketed by cell with a sort, and cells are found through an open-addressing
//! table, so the grid costs memory only for occupied cells however far particles spread. Lists
//! are built per particle in parallel and concatenated in particle order: the result does not
//! depend on the thread count.

use glam::Vec3;
use rayon::prelude::*;

use super::domain::Periodicity;

/// Particles bucketed by grid cell.
#[derive(Debug, Clone, Default)]
pub struct SpatialGrid {
    cell_size: f32,
    /// (cell key, particle index), sorted by key.
    entries: Vec<(u64, u32)>,
    /// The position of each entry's particle, in entry order: the candidate scan reads them
    /// in sequence instead of gathering them from the particle order.
    points: Vec<Vec3>,
    /// Open-addressing table of occupied cells: key, first entry.
    table: Vec<(u64, u32)>,
    mask: usize,
    /// 64 − log2(table size): Fibonacci hashing keeps the high bits of the product, which
    /// depend on every bit of the key.
    shift: u32,
}

impl SpatialGrid {
    /// Bytes per bucketed particle: its (cell key, index) entry and its position
    /// ([`super::memory`]).
    pub const BYTES_PER_ENTRY: usize = size_of::<(u64, u32)>() + size_of::<Vec3>();
    /// Bytes per slot of the cell table, which has 2 to 4 slots per occupied cell.
    pub const BYTES_PER_SLOT: usize = size_of::<(u64, u32)>();
}

const EMPTY: u64 = u64::MAX;
const BIAS: i64 = 1 << 20;

#[inline]
fn cell_of(position: Vec3, cell_size: f32) -> [i64; 3] {
    let c = (position / cell_size).floor();
    [c.x as i64, c.y as i64, c.z as i64]
}

/// Packs a cell into 63 bits (21 per axis: ±10⁶ cells, kilometres at millimetre cells).
#[inline]
fn pack(cell: [i64; 3]) -> u64 {
    let part = |c: i64| ((c + BIAS).clamp(0, (1 << 21) - 1)) as u64;
    (part(cell[0]) << 42) | (part(cell[1]) << 21) | part(cell[2])
}

#[inline]
fn slot_of(key: u64, shift: u32) -> usize {
    (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> shift) as usize
}

impl SpatialGrid {
    /// Buckets `positions` into cells of `cell_size` (m).
    pub fn build(&mut self, positions: &[Vec3], cell_size: f32) {
        self.cell_size = cell_size;
        self.entries.clear();
        self.entries.par_extend(positions.par_iter().enumerate().map(|(i, &p)| (pack(cell_of(p, cell_size)), i as u32)));
        self.entries.par_sort_unstable();
        self.points.clear();
        self.points.par_extend(self.entries.par_iter().map(|&(_, i)| positions[i as usize]));
        let cells = self.entries.chunk_by(|a, b| a.0 == b.0).count();
        let capacity = (2 * cells).next_power_of_two().max(16);
        self.mask = capacity - 1;
        self.shift = 64 - capacity.trailing_zeros();
        self.table.clear();
        self.table.resize(capacity, (EMPTY, 0));
        let mut start = 0u32;
        for run in self.entries.chunk_by(|a, b| a.0 == b.0) {
            let key = run[0].0;
            let mut slot = slot_of(key, self.shift);
            while self.table[slot].0 != EMPTY {
                slot = (slot + 1) & self.mask;
            }
            self.table[slot] = (key, start);
            start += run.len() as u32;
        }
    }

    /// The index of the first entry of the cell `key`, if the cell is occupied.
    #[inline]
    fn first_entry(&self, key: u64) -> Option<usize> {
        let mut slot = slot_of(key, self.shift);
        loop {
            let (k, start) = self.table[slot];
            if k == key {
                return Some(start as usize);
            }
            if k == EMPTY {
                return None;
            }
            slot = (slot + 1) & self.mask;
        }
    }

    /// Calls `visit` with the index and position of every bucketed particle in the 27 cells
    /// around `position`, column by column and in key order within each. The three cells of a
    /// column along z have consecutive keys, so their entries are one run of the sorted
    /// entries: one table lookup finds the run's start (a second or third only where the lower
    /// cells are empty), and the run is read until its keys pass the column's top cell.
    #[inline]
    pub fn for_each_candidate(&self, position: Vec3, mut visit: impl FnMut(u32, Vec3)) {
        if self.entries.is_empty() {
            return;
        }
        let [cx, cy, cz] = cell_of(position, self.cell_size);
        for dx in -1..=1 {
            for dy in -1..=1 {
                let column = [cx + dx, cy + dy];
                let top = pack([column[0], column[1], cz + 1]);
                let Some(start) = (-1..=1).find_map(|dz| self.first_entry(pack([column[0], column[1], cz + dz]))) else {
                    continue;
                };
                let run = self.entries[start..].iter().take_while(|(key, _)| *key <= top);
                for (&(_, index), &point) in run.zip(&self.points[start..]) {
                    visit(index, point);
                }
            }
        }
    }
}

/// Neighbour lists in compressed rows: the neighbours of particle i are
/// `indices[offsets[i]..offsets[i + 1]]`.
#[derive(Debug, Clone, Default)]
pub struct NeighbourLists {
    /// Row starts, one more than the number of particles.
    pub offsets: Vec<u32>,
    /// Neighbour indices, row after row.
    pub indices: Vec<u32>,
}

impl NeighbourLists {
    /// Bytes per query particle: its row offset ([`super::memory`]).
    pub const BYTES_PER_ROW: usize = size_of::<u32>();
    /// Bytes per stored pair: the neighbour index.
    pub const BYTES_PER_PAIR: usize = size_of::<u32>();
    /// Bytes per query particle and per pair that [`find_neighbours`] holds while it builds the lists
    /// (its per-chunk counts and indices, next to the lists being refilled).
    pub const BUILD_BYTES_PER_ROW: usize = size_of::<u32>();
    /// See [`NeighbourLists::BUILD_BYTES_PER_ROW`].
    pub const BUILD_BYTES_PER_PAIR: usize = size_of::<u32>();
    /// Bytes per row of [`NeighbourLists::rows_mut`]'s temporary row list.
    pub const ROWS_MUT_BYTES_PER_ROW: usize = size_of::<(usize, &mut [f32])>();

    /// The neighbours of particle `i`.
    #[inline]
    pub fn of(&self, i: usize) -> &[u32] {
        &self.indices[self.offsets[i] as usize..self.offsets[i + 1] as usize]
    }

    /// Total number of stored pairs.
    pub fn pair_count(&self) -> usize {
        self.indices.len()
    }

    /// The entries of `values` (one per stored pair, aligned with the lists) of particle `i`.
    #[inline]
    pub fn row<'a, T>(&self, values: &'a [T], i: usize) -> &'a [T] {
        &values[self.offsets[i] as usize..self.offsets[i + 1] as usize]
    }

    /// `values` (one per stored pair) split into per-particle rows, to fill them in parallel.
    pub fn rows_mut<'a, T>(&self, mut values: &'a mut [T]) -> Vec<(usize, &'a mut [T])> {
        let mut rows = Vec::with_capacity(self.offsets.len().saturating_sub(1));
        for (i, w) in self.offsets.windows(2).enumerate() {
            let (row, rest) = values.split_at_mut((w[1] - w[0]) as usize);
            rows.push((i, row));
            values = rest;
        }
        rows
    }
}

/// The neighbourhoods of a step: the grid over the particles and both neighbour lists.
#[derive(Debug, Default)]
pub struct Neighbourhood {
    /// Grid over the particles.
    pub grid: SpatialGrid,
    /// Particle–particle neighbours.
    pub fluid: NeighbourLists,
    /// Particle–boundary neighbours.
    pub boundary: NeighbourLists,
}

/// Finds, for each of `queries`, the particles of `grid` within `radius` (strictly closer,
/// through the nearest image along the periodic axes of `periodicity`), skipping the query
/// itself when `same_set` (the grid was built over the queries).
///
/// Reads `queries` and a `grid` built with cell size ≥ `radius`; writes `out`.
pub fn find_neighbours(
    queries: &[Vec3],
    grid: &SpatialGrid,
    radius: f32,
    same_set: bool,
    periodicity: &Periodicity,
    out: &mut NeighbourLists,
) {
    const CHUNK: usize = 1024;
    let radius_squared = radius * radius;
    let chunks: Vec<(Vec<u32>, Vec<u32>)> = queries
        .par_chunks(CHUNK)
        .enumerate()
        .map(|(chunk, points)| {
            let mut counts = Vec::with_capacity(points.len());
            let mut indices = Vec::with_capacity(points.len() * 40);
            for (local, &p) in points.iter().enumerate() {
                let i = (chunk * CHUNK + local) as u32;
                let before = indices.len();
                // Near a periodic face the query is repeated at its images (a pair meets through
                // one image only: a periodic length exceeds two support radii).
                let (shifts, count) = periodicity.image_shifts(p, radius);
                for &shift in &shifts[..count] {
                    let q = p + shift;
                    grid.for_each_candidate(q, |j, target| {
                        if (!same_set || j != i) && (target - q).length_squared() < radius_squared {
                            indices.push(j);
                        }
                    });
                }
                counts.push((indices.len() - before) as u32);
            }
            (counts, indices)
        })
        .collect();
    out.offsets.clear();
    out.offsets.reserve(queries.len() + 1);
    out.offsets.push(0);
    out.indices.clear();
    let mut total = 0u32;
    for (counts, indices) in &chunks {
        for &c in counts {
            total += c;
            out.offsets.push(total);
        }
        out.indices.extend_from_slice(indices);
    }
}

/// The order (new index → old index) that sorts `positions` along a Z-order (Morton) curve of
/// cells of `cell_size`, so that neighbours sit close in memory.
pub fn morton_order(positions: &[Vec3], cell_size: f32) -> Vec<u32> {
    fn spread(v: u64) -> u64 {
        let mut x = v & 0x1f_ffff;
        x = (x | x << 32) & 0x1f_0000_0000_ffff;
        x = (x | x << 16) & 0x1f_0000_ff00_00ff;
        x = (x | x << 8) & 0x100f_00f0_0f00_f00f;
        x = (x | x << 4) & 0x10c3_0c30_c30c_30c3;
        x = (x | x << 2) & 0x1249_2492_4924_9249;
        x
    }
    let mut keyed: Vec<(u64, u32)> = positions
        .par_iter()
        .enumerate()
        .map(|(i, &p)| {
            let c = cell_of(p, cell_size).map(|c| ((c + BIAS).clamp(0, (1 << 21) - 1)) as u64);
            (spread(c[0]) | spread(c[1]) << 1 | spread(c[2]) << 2, i as u32)
        })
        .collect();
    keyed.par_sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}
