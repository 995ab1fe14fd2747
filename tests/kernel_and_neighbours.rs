//! The kernel's normalisation and gradient, and the neighbour grid against brute force.

use glam::{Vec3, Vec4};
use viscomelt::scene::KernelKind;
use viscomelt::sim::Kernel;
use viscomelt::sim::domain::Periodicity;
use viscomelt::sim::neighbours::{NeighbourLists, SpatialGrid, find_neighbours};

/// ∫ W dV = 1: midpoint quadrature on a lattice of support/40 has error far below 1e-4.
#[test]
fn kernels_integrate_to_one() {
    for kind in [KernelKind::Wendland, KernelKind::Cubic] {
        let support = 0.01f32;
        let kernel = Kernel::new(kind, support);
        let cell = support / 40.0;
        let mut sum = 0.0f64;
        for i in -40..40 {
            for j in -40..40 {
                for k in -40..40 {
                    let p = (Vec3::new(i as f32, j as f32, k as f32) + 0.5) * cell;
                    sum += f64::from(kernel.value(p.length()));
                }
            }
        }
        let integral = sum * f64::from(cell).powi(3);
        assert!((integral - 1.0).abs() < 1e-4, "{kind:?}: ∫W = {integral}");
    }
}

/// dW/dr against a central difference (relative 1e-3 of the largest slope), and ∇W along the
/// offset; W and ∇W vanish at the support radius.
#[test]
fn kernel_gradient_matches_finite_differences() {
    for kind in [KernelKind::Wendland, KernelKind::Cubic] {
        let kernel = Kernel::new(kind, 1.0);
        let largest = (1..100).map(|i| kernel.derivative(i as f32 / 100.0).abs()).fold(0.0, f32::max);
        for i in 1..100 {
            let r = i as f32 / 100.0;
            let step = 1e-3;
            let numeric = (kernel.value(r + step) - kernel.value(r - step)) / (2.0 * step);
            assert!((numeric - kernel.derivative(r)).abs() < 1e-3 * largest, "{kind:?} at r={r}");
        }
        let offset = Vec3::new(0.3, -0.2, 0.1);
        let gradient = kernel.gradient(offset, offset.length());
        assert!(gradient.normalize().dot(offset.normalize()) < -0.999_999);
        assert_eq!(kernel.value(1.0), 0.0);
        assert_eq!(kernel.derivative(1.0), 0.0);
    }
}

/// Σ W dx³ over a lattice converges to ∫ W dV = 1 as the support covers more lattice points:
/// within 5 % at support = 2 spacings (the Wendland kernel's known self-contribution bias with
/// few neighbours, Dehnen & Aly 2012, which the solver removes by calibrating particle masses on
/// the lattice) and within 0.1 % at 6 spacings.
/// The four-lane kernels give the scalar kernels' values bit for bit (the stages that take
/// pairs four at a time keep their sums exactly): at every distance from 0 through the
/// support and past it, across the cubic spline's two pieces, at zero and round-off offsets.
#[test]
fn four_lane_kernels_equal_the_scalar_ones_bit_for_bit() {
    let support = 0.02f32;
    let mut seed = 99u64;
    let mut random = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (seed >> 40) as f32 / (1u64 << 24) as f32 - 0.5
    };
    let mut offsets: Vec<Vec3> = (0..4000).map(|_| Vec3::new(random(), random(), random()) * 1.5 * support).collect();
    offsets.extend([Vec3::ZERO, Vec3::new(1e-9, 0.0, 0.0), Vec3::new(0.5 * support, 0.0, 0.0), Vec3::new(0.0, support, 0.0), Vec3::new(0.0, 0.0, -support)]);
    offsets.extend((0..40).map(|k| Vec3::new(0.0, 0.0, support * (0.49 + 0.0005 * k as f32))));
    for kind in [KernelKind::Wendland, KernelKind::Cubic] {
        let kernel = Kernel::new(kind, support);
        for four in offsets.chunks_exact(4) {
            let lanes = [0, 1, 2].map(|c| Vec4::new(four[0][c], four[1][c], four[2][c], four[3][c]));
            let distance = Vec4::from_array(four.iter().map(|o| o.length()).collect::<Vec<_>>().try_into().unwrap());
            let (values, slopes, gradients) = (kernel.values(distance), kernel.derivatives(distance), kernel.gradients(lanes, distance));
            for (lane, offset) in four.iter().enumerate() {
                let r = offset.length();
                let gradient = kernel.gradient(*offset, r);
                assert_eq!(values[lane].to_bits(), kernel.value(r).to_bits(), "{kind:?} W at {r}");
                assert_eq!(slopes[lane].to_bits(), kernel.derivative(r).to_bits(), "{kind:?} W' at {r}");
                for c in 0..3 {
                    assert_eq!(gradients[c][lane].to_bits(), gradient[c].to_bits(), "{kind:?} grad W at {offset}");
                }
            }
        }
    }
}

#[test]
fn lattice_sum_converges_to_the_inverse_cell_volume() {
    let spacing = 0.005f32;
    let coarse = Kernel::new(KernelKind::Wendland, 2.0 * spacing).lattice_sum(spacing) * spacing.powi(3);
    let fine = Kernel::new(KernelKind::Wendland, 6.0 * spacing).lattice_sum(spacing) * spacing.powi(3);
    assert!((coarse - 1.0).abs() < 0.05, "Σ W dx³ = {coarse} at 2 spacings");
    assert!((fine - 1.0).abs() < 1e-3, "Σ W dx³ = {fine} at 6 spacings");
}

/// The pair Laplacian's lattice response at a support of 2 spacings and ε = 0.01 spacing²,
/// against an independent NumPy evaluation of the same lattice sum (0.942998 Wendland,
/// 1.012774 cubic), and → 1 as the support widens (the continuum limit: at 6 spacings to 2e-3,
/// measured 0.99866 Wendland, of which ε costs about 1e-3).
#[test]
fn pair_laplacian_lattice_response() {
    let spacing = 0.001f32;
    let regularisation = 0.01 * spacing * spacing;
    for (kind, reference) in [(KernelKind::Wendland, 0.942_998f32), (KernelKind::Cubic, 1.012_774)] {
        let response = Kernel::new(kind, 2.0 * spacing).pair_laplacian_lattice_response(spacing, regularisation);
        assert!((response - reference).abs() < 1e-5, "{kind:?}: {response} vs {reference}");
        let wide = Kernel::new(kind, 6.0 * spacing).pair_laplacian_lattice_response(spacing, regularisation);
        assert!((wide - 1.0).abs() < 2e-3, "{kind:?} at 6 spacings: {wide}");
    }
}

/// The pairs of `queries` (i, j) strictly within `radius` by brute force, through the nearest
/// image, skipping i = j when `same_set`, sorted.
fn brute_force(queries: &[Vec3], targets: &[Vec3], radius: f32, same_set: bool, periodicity: &Periodicity) -> Vec<Vec<u32>> {
    queries
        .iter()
        .enumerate()
        .map(|(i, p)| {
            (0..targets.len() as u32)
                .filter(|&j| !(same_set && j as usize == i))
                .filter(|&j| periodicity.minimum_image(*p - targets[j as usize]).length_squared() < radius * radius)
                .collect()
        })
        .collect()
}

/// The lists of `queries` against `grid`, taken cell by cell (through a grid over the queries)
/// and one query at a time: the two agree row for row and in order.
fn both_ways(queries: &[Vec3], grid: &SpatialGrid, radius: f32, same_set: bool, periodicity: &Periodicity) -> NeighbourLists {
    let mut query_cells = SpatialGrid::default();
    query_cells.build(queries, radius);
    let (mut by_cell, mut by_query) = (NeighbourLists::default(), NeighbourLists::default());
    find_neighbours(queries, Some(&query_cells), grid, radius, same_set, periodicity, &mut by_cell);
    find_neighbours(queries, None, grid, radius, same_set, periodicity, &mut by_query);
    assert_eq!(by_cell.offsets, by_query.offsets, "row lengths, by cell and by query");
    assert_eq!(by_cell.indices, by_query.indices, "rows, by cell and by query");
    by_cell
}

/// Every row of `lists` holds exactly `expected`'s neighbours; returns the pair count.
fn assert_rows(lists: &NeighbourLists, expected: &[Vec<u32>]) -> usize {
    for (i, expected) in expected.iter().enumerate() {
        let mut found = lists.of(i).to_vec();
        found.sort_unstable();
        assert_eq!(&found, expected, "particle {i}");
    }
    lists.pair_count()
}

/// The grid finds exactly the pairs a brute-force search finds (random points, several cell
/// occupancies, points far apart included, and points so far out that their cell keys clamp
/// and two cells 10 km apart share a key), searched by cell and by query alike, within one
/// set and from one set into another.
#[test]
fn neighbour_grid_matches_brute_force() {
    let mut seed = 12345u64;
    let mut random = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (seed >> 40) as f32 / (1u64 << 24) as f32
    };
    let mut points: Vec<Vec3> = (0..3000).map(|_| Vec3::new(random(), random(), random()) * 0.1).collect();
    points.push(Vec3::new(-50.0, 20.0, 3.0));
    points.push(Vec3::new(-50.0, 20.0, 3.001));
    points.extend([Vec3::new(5.0e4, 0.0, 0.0), Vec3::new(5.0e4 + 0.0078, 0.0, 0.0), Vec3::new(6.0e4, 0.0, 0.0)]);
    let walls: Vec<Vec3> = (0..2000).map(|_| Vec3::new(random() * 0.12 - 0.01, random() * 0.12 - 0.01, -0.004 * random())).collect();
    let radius = 0.011f32;
    let mut grid = SpatialGrid::default();
    grid.build(&points, radius);
    let lists = both_ways(&points, &grid, radius, true, &Periodicity::NONE);
    let expected = brute_force(&points, &points, radius, true, &Periodicity::NONE);
    assert_eq!(expected[3002], vec![3003], "the pair far out, and not the point 10 km beyond it");
    assert!(assert_rows(&lists, &expected) > 3000, "the test must exercise real neighbourhoods");
    let mut wall_grid = SpatialGrid::default();
    wall_grid.build(&walls, radius);
    let lists = both_ways(&points, &wall_grid, radius, false, &Periodicity::NONE);
    let wall_pairs = assert_rows(&lists, &brute_force(&points, &walls, radius, false, &Periodicity::NONE));
    assert!(wall_pairs > 500, "the test must exercise pairs into the other set ({wall_pairs})");
    // Transposed (each wall point's fluid neighbours, the walls' pressure): rows in ascending
    // order, exactly the brute-force pairs the other way round, reusing a list that held more.
    let mut transposed = lists.clone();
    lists.transpose_into(walls.len(), &mut transposed);
    let expected = brute_force(&walls, &points, radius, false, &Periodicity::NONE);
    assert_eq!(transposed.offsets.len(), walls.len() + 1);
    for (b, row) in expected.iter().enumerate() {
        assert_eq!(transposed.of(b), &row[..], "wall point {b}");
    }
    assert_eq!(transposed.pair_count(), wall_pairs);
}

/// With periodic x and z the grid finds exactly the pairs a brute-force minimum-image search
/// finds, across the seams and the corners.
#[test]
fn periodic_neighbour_search_matches_minimum_image_brute_force() {
    let mut seed = 777u64;
    let mut random = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (seed >> 40) as f32 / (1u64 << 24) as f32
    };
    let periodicity = Periodicity { min: Vec3::new(-0.05, 0.0, 0.0), length: Vec3::new(0.1, 0.1, 0.06), periodic: [true, false, true] };
    let points: Vec<Vec3> = (0..3000).map(|_| periodicity.min + Vec3::new(random(), random(), random()) * periodicity.length).collect();
    let radius = 0.011f32;
    let mut grid = SpatialGrid::default();
    grid.build(&points, radius);
    let lists = both_ways(&points, &grid, radius, true, &periodicity);
    let expected = brute_force(&points, &points, radius, true, &periodicity);
    let across: usize = expected
        .iter()
        .enumerate()
        .map(|(i, row)| row.iter().filter(|&&j| (points[i] - points[j as usize]).length_squared() >= radius * radius).count())
        .sum();
    assert_rows(&lists, &expected);
    assert!(across > 100, "the test must exercise pairs across the seams ({across})");
}
