//! Uniform-grid neighbour search (cell size = support radius) and space-filling-curve ordering.
//!
//! Particles are bucketed by cell with a sort, and cells are found through an open-addressing
//! table, so the grid costs memory only for occupied cells however far particles spread. Lists
//! are built in parallel (per query cell, or per query) and put in particle order: the result
//! does not depend on the thread count or on how the queries were grouped.

use std::ops::Range;

use glam::{Vec3, Vec4};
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
    (part(cell[0]) << 42) | (part(cell[1]) << 21) | part(cell[2])
}

/// One axis of a packed key: the cell index biased and clamped to 21 bits.
#[inline]
fn part(c: i64) -> u64 {
    ((c + BIAS).clamp(0, (1 << 21) - 1)) as u64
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

    /// Calls `visit` with the entry range of each z-column of three cells around `cell`, the
    /// nine columns in a fixed order. The three cells of a column have consecutive keys, so
    /// their entries are one run of the sorted entries: one table lookup finds the run's start
    /// (a second or third only where the lower cells are empty), and the run is read until its
    /// keys pass the column's top cell.
    #[inline]
    fn for_each_column(&self, [cx, cy, cz]: [i64; 3], mut visit: impl FnMut(Range<usize>)) {
        if self.entries.is_empty() {
            return;
        }
        // Far out, neighbouring columns clamp to one key: each key is visited once.
        let distinct = |c: i64, d: i64| d == -1 || part(c + d) != part(c + d - 1);
        for dx in (-1..=1).filter(|&dx| distinct(cx, dx)) {
            for dy in (-1..=1).filter(|&dy| distinct(cy, dy)) {
                let column = [cx + dx, cy + dy];
                let top = pack([column[0], column[1], cz + 1]);
                let Some(start) = (-1..=1).find_map(|dz| self.first_entry(pack([column[0], column[1], cz + dz]))) else {
                    continue;
                };
                let length = self.entries[start..].iter().take_while(|(key, _)| *key <= top).count();
                visit(start..start + length);
            }
        }
    }

    /// Calls `visit` with the index and position of every bucketed particle in the 27 cells
    /// around `position`, column by column and in key order within each.
    #[inline]
    pub fn for_each_candidate(&self, position: Vec3, mut visit: impl FnMut(u32, Vec3)) {
        self.for_each_column(cell_of(position, self.cell_size), |run| {
            for (&(_, index), &point) in self.entries[run.clone()].iter().zip(&self.points[run]) {
                visit(index, point);
            }
        });
    }
}

/// Candidates per block of [`Candidates::within`]'s distance test (two SIMD vectors of four).
const LANES: usize = 8;

/// The candidates of one query cell ([`SpatialGrid::for_each_candidate`]'s, in its order) as
/// columns, padded to whole blocks of [`LANES`] with points at infinity, which no query reaches.
/// Every query of the cell tests the same columns: the table lookups are made once per cell and
/// the distance test runs [`LANES`] candidates at a time.
#[derive(Debug, Default)]
struct Candidates {
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
    index: Vec<u32>,
}

impl Candidates {
    /// Refills the columns with the particles of `grid` in the 27 cells around `cell`.
    fn gather(&mut self, grid: &SpatialGrid, cell: [i64; 3]) {
        self.x.clear();
        self.y.clear();
        self.z.clear();
        self.index.clear();
        grid.for_each_column(cell, |run| {
            let (entries, points) = (&grid.entries[run.clone()], &grid.points[run]);
            self.x.extend(points.iter().map(|p| p.x));
            self.y.extend(points.iter().map(|p| p.y));
            self.z.extend(points.iter().map(|p| p.z));
            self.index.extend(entries.iter().map(|&(_, index)| index));
        });
        let padded = self.x.len().next_multiple_of(LANES);
        self.x.resize(padded, f32::INFINITY);
        self.y.resize(padded, f32::INFINITY);
        self.z.resize(padded, f32::INFINITY);
        self.index.resize(padded, u32::MAX);
    }

    /// Appends to `out`, in column order, the candidates strictly closer to `query` than
    /// √`radius_squared`, except `skip`: the same test, term for term, as the per-query search.
    #[inline]
    fn within(&self, query: Vec3, radius_squared: f32, skip: Option<u32>, out: &mut Vec<u32>) {
        let (qx, qy, qz, reach) = (Vec4::splat(query.x), Vec4::splat(query.y), Vec4::splat(query.z), Vec4::splat(radius_squared));
        // u32::MAX, the padding's index, is never a neighbour: the padding is out of reach.
        let skip = skip.unwrap_or(u32::MAX);
        let columns = self.x.chunks_exact(LANES).zip(self.y.chunks_exact(LANES)).zip(self.z.chunks_exact(LANES));
        for (((x, y), z), index) in columns.zip(self.index.chunks_exact(LANES)) {
            let lanes = |at: usize| {
                let (dx, dy, dz) = (Vec4::from_slice(&x[at..]) - qx, Vec4::from_slice(&y[at..]) - qy, Vec4::from_slice(&z[at..]) - qz);
                (dx * dx + dy * dy + dz * dz).cmplt(reach).bitmask()
            };
            let mut inside = lanes(0) | lanes(4) << 4;
            while inside != 0 {
                let j = index[inside.trailing_zeros() as usize];
                inside &= inside - 1;
                if j != skip {
                    out.push(j);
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
    /// (its per-chunk rows and indices and each row's location, next to the lists being refilled).
    pub const BUILD_BYTES_PER_ROW: usize = 2 * size_of::<(u32, u32)>();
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

    /// The same pairs listed the other way round: row b of `out` holds, in ascending order, the
    /// queries whose rows list b (b < `targets`). A counting sort, so the rows do not depend on
    /// the thread count.
    ///
    /// Reads `self`; writes `out`.
    pub fn transpose_into(&self, targets: usize, out: &mut NeighbourLists) {
        out.offsets.clear();
        out.offsets.resize(targets + 1, 0);
        for &b in &self.indices {
            out.offsets[b as usize + 1] += 1;
        }
        for b in 0..targets {
            out.offsets[b + 1] += out.offsets[b];
        }
        out.indices.resize(self.indices.len(), 0);
        // Each row's start serves as its write cursor; once filled, it holds the next row's
        // start, so shifting the offsets by one restores them (no second array per step).
        for (i, w) in self.offsets.windows(2).enumerate() {
            for &b in &self.indices[w[0] as usize..w[1] as usize] {
                let cursor = &mut out.offsets[b as usize];
                out.indices[*cursor as usize] = i as u32;
                *cursor += 1;
            }
        }
        out.offsets.copy_within(..targets, 1);
        out.offsets[0] = 0;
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
    /// The fluid neighbours of each boundary particle (`boundary` transposed; with motion, for
    /// [`super::pressure::boundary_pressure`]).
    pub wall_fluid: NeighbourLists,
}

/// Finds, for each of `queries`, the particles of `grid` within `radius` (strictly closer,
/// through the nearest image along the periodic axes of `periodicity`), skipping the query
/// itself when `same_set` (the grid was built over the queries). Each row lists its
/// neighbours in [`SpatialGrid::for_each_candidate`]'s order, so the lists are the same
/// however the queries are grouped and whatever the thread count.
///
/// With `query_cells`, a grid built over `queries` with `grid`'s cell size, the queries are
/// taken cell by cell ([`Candidates`]); without it, or for a query that needs a periodic image,
/// one at a time.
///
/// Reads `queries`, `query_cells` and a `grid` built with cell size ≥ `radius`; writes `out`.
pub fn find_neighbours(
    queries: &[Vec3],
    query_cells: Option<&SpatialGrid>,
    grid: &SpatialGrid,
    radius: f32,
    same_set: bool,
    periodicity: &Periodicity,
    out: &mut NeighbourLists,
) {
    let search = Search { grid, radius, same_set, periodicity };
    match query_cells {
        Some(cells) if cells.cell_size == grid.cell_size && cells.entries.len() == queries.len() => search.by_cell(cells, out),
        _ => search.by_query(queries, out),
    }
}

/// The rows one task of [`Search::by_cell`] found, in the order it took its queries.
struct ChunkRows {
    /// (query, start of its row in `indices`) for each query.
    rows: Vec<(u32, u32)>,
    /// The rows, one after the other.
    indices: Vec<u32>,
}

/// One neighbour search of [`find_neighbours`].
struct Search<'a> {
    grid: &'a SpatialGrid,
    radius: f32,
    same_set: bool,
    periodicity: &'a Periodicity,
}

impl Search<'_> {
    /// Appends the neighbours of query `i` at `position` to `indices`, through every image.
    fn one(&self, i: u32, position: Vec3, indices: &mut Vec<u32>) {
        let radius_squared = self.radius * self.radius;
        // Near a periodic face the query is repeated at its images (a pair meets through one
        // image only: a periodic length exceeds two support radii).
        let (shifts, count) = self.periodicity.image_shifts(position, self.radius);
        for &shift in &shifts[..count] {
            let q = position + shift;
            self.grid.for_each_candidate(q, |j, target| {
                if (!self.same_set || j != i) && (target - q).length_squared() < radius_squared {
                    indices.push(j);
                }
            });
        }
    }

    /// Every query on its own, in chunks of consecutive queries.
    fn by_query(&self, queries: &[Vec3], out: &mut NeighbourLists) {
        const CHUNK: usize = 1024;
        let chunks: Vec<(Vec<u32>, Vec<u32>)> = queries
            .par_chunks(CHUNK)
            .enumerate()
            .map(|(chunk, points)| {
                let mut counts = Vec::with_capacity(points.len());
                let mut indices = Vec::with_capacity(points.len() * 40);
                for (local, &p) in points.iter().enumerate() {
                    let before = indices.len();
                    self.one((chunk * CHUNK + local) as u32, p, &mut indices);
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

    /// The queries cell by cell of `cells`, then the rows put in query order.
    fn by_cell(&self, cells: &SpatialGrid, out: &mut NeighbourLists) {
        let chunks = self.rows_by_cell(cells);
        in_query_order(&chunks, cells.entries.len(), out);
    }

    /// The rows of the queries bucketed in `cells`, in parallel over runs of 1,024 entries (a
    /// run takes the cells that start in it).
    fn rows_by_cell(&self, cells: &SpatialGrid) -> Vec<ChunkRows> {
        const CHUNK: usize = 1024;
        let entries = &cells.entries;
        let radius_squared = self.radius * self.radius;
        let starts_cell = |e: usize| e == 0 || entries[e - 1].0 != entries[e].0;
        (0..entries.len().div_ceil(CHUNK))
            .into_par_iter()
            .map(|chunk| {
                let mut rows = Vec::with_capacity(CHUNK + CHUNK / 2);
                let mut indices = Vec::with_capacity(CHUNK * 40);
                let mut candidates = Candidates::default();
                let mut e = (chunk * CHUNK..entries.len().min((chunk + 1) * CHUNK)).find(|&e| starts_cell(e)).unwrap_or(entries.len());
                while e < entries.len() && e < (chunk + 1) * CHUNK {
                    let end = e + entries[e..].iter().take_while(|entry| entry.0 == entries[e].0).count();
                    let home = cell_of(cells.points[e], cells.cell_size);
                    candidates.gather(self.grid, home);
                    for (&(_, i), &p) in entries[e..end].iter().zip(&cells.points[e..end]) {
                        rows.push((i, indices.len() as u32));
                        // Keys are clamped far out: a cell shared by the key alone is searched per query.
                        if self.periodicity.image_shifts(p, self.radius).1 == 1 && cell_of(p, cells.cell_size) == home {
                            candidates.within(p, radius_squared, self.same_set.then_some(i), &mut indices);
                        } else {
                            self.one(i, p, &mut indices);
                        }
                    }
                    e = end;
                }
                ChunkRows { rows, indices }
            })
            .collect()
    }
}

/// Writes the rows of `chunks`, which hold each of `queries` queries once, to `out` in query order.
fn in_query_order(chunks: &[ChunkRows], queries: usize, out: &mut NeighbourLists) {
    const ROWS: usize = 1024;
    // Where each query's row lies: (chunk, start), and its length in `out.offsets`.
    let mut location = vec![(0u32, 0u32); queries];
    out.offsets.clear();
    out.offsets.resize(queries + 1, 0);
    for (chunk, ChunkRows { rows, indices }) in chunks.iter().enumerate() {
        for (k, &(i, start)) in rows.iter().enumerate() {
            let end = rows.get(k + 1).map_or(indices.len() as u32, |next| next.1);
            location[i as usize] = (chunk as u32, start);
            out.offsets[i as usize + 1] = end - start;
        }
    }
    for i in 0..queries {
        out.offsets[i + 1] += out.offsets[i];
    }
    out.indices.clear();
    out.indices.resize(out.offsets[queries] as usize, 0);
    let mut pieces = Vec::with_capacity(queries.div_ceil(ROWS));
    let mut rest = out.indices.as_mut_slice();
    for first in (0..queries).step_by(ROWS) {
        let last = (first + ROWS).min(queries);
        let (piece, tail) = rest.split_at_mut((out.offsets[last] - out.offsets[first]) as usize);
        pieces.push((first..last, piece));
        rest = tail;
    }
    let offsets = &out.offsets;
    pieces.into_par_iter().for_each(|(rows, piece)| {
        let base = offsets[rows.start] as usize;
        for i in rows {
            let (chunk, start) = location[i];
            let (from, to) = (offsets[i] as usize - base, offsets[i + 1] as usize - base);
            let source = &chunks[chunk as usize].indices[start as usize..];
            piece[from..to].copy_from_slice(&source[..to - from]);
        }
    });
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
            let c = cell_of(p, cell_size).map(part);
            (spread(c[0]) | spread(c[1]) << 1 | spread(c[2]) << 2, i as u32)
        })
        .collect();
    keyed.par_sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}
