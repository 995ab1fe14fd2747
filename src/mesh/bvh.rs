//! Bounding-volume hierarchy over triangles, shared by the winding number and closest-point queries.
//!
//! A binary tree built by median split of triangle centroids along the longest axis of their bounds:
//! balanced by construction (depth ⌈log2(n / LEAF_SIZE)⌉), so queries need no recursion limit, and
//! every node covers a contiguous range of the reordered triangles, which lets per-node data (the
//! far-field expansions) be computed from a slice.

use glam::{DVec3, Vec3};

/// Most triangles in a leaf; small leaves make the far-field test tighter near the surface.
pub(super) const LEAF_SIZE: usize = 4;

/// Marks a leaf in [`Node::left`].
pub(super) const LEAF: u32 = u32::MAX;

/// Depth bound for the traversal stacks: a median-split tree over fewer than 2⁴⁰ triangles.
pub(super) const STACK_DEPTH: usize = 96;

#[derive(Debug, Clone, Copy)]
pub(super) struct Node {
    pub min: Vec3,
    pub max: Vec3,
    /// Range of reordered triangles below this node.
    pub start: u32,
    pub end: u32,
    /// First child (the second is `left + 1`), or [`LEAF`].
    pub left: u32,
}

#[derive(Debug, Clone)]
pub(super) struct Bvh {
    pub nodes: Vec<Node>,
    /// Triangle corners in tree order.
    pub corners: Vec<[Vec3; 3]>,
    /// Original triangle index of each reordered triangle.
    pub original: Vec<u32>,
}

impl Bvh {
    pub fn build(triangles: Vec<[Vec3; 3]>) -> Self {
        let centroids: Vec<Vec3> = triangles
            .iter()
            .map(|[a, b, c]| (*a + *b + *c) / 3.0)
            .collect();
        let mut order: Vec<u32> = (0..triangles.len() as u32).collect();
        let mut nodes = vec![Node {
            min: Vec3::ZERO,
            max: Vec3::ZERO,
            start: 0,
            end: triangles.len() as u32,
            left: LEAF,
        }];
        let mut pending = vec![0usize];
        while let Some(index) = pending.pop() {
            let (start, end) = (nodes[index].start as usize, nodes[index].end as usize);
            let range = &mut order[start..end];
            let mut min = Vec3::splat(f32::INFINITY);
            let mut max = Vec3::splat(f32::NEG_INFINITY);
            let mut centroid_min = min;
            let mut centroid_max = max;
            for &triangle in range.iter() {
                for corner in triangles[triangle as usize] {
                    min = min.min(corner);
                    max = max.max(corner);
                }
                centroid_min = centroid_min.min(centroids[triangle as usize]);
                centroid_max = centroid_max.max(centroids[triangle as usize]);
            }
            nodes[index].min = min;
            nodes[index].max = max;
            if range.len() <= LEAF_SIZE {
                continue;
            }
            let axis = (centroid_max - centroid_min).max_position();
            let half = range.len() / 2;
            range.select_nth_unstable_by(half, |&x, &y| {
                centroids[x as usize][axis].total_cmp(&centroids[y as usize][axis])
            });
            let left = nodes.len();
            let middle = (start + half) as u32;
            nodes.push(Node {
                min,
                max,
                start: start as u32,
                end: middle,
                left: LEAF,
            });
            nodes.push(Node {
                min,
                max,
                start: middle,
                end: end as u32,
                left: LEAF,
            });
            nodes[index].left = left as u32;
            pending.push(left);
            pending.push(left + 1);
        }
        let corners = order.iter().map(|&t| triangles[t as usize]).collect();
        Self {
            nodes,
            corners,
            original: order,
        }
    }

    /// Nearest point on any triangle: `(reordered triangle, barycentric, point, squared distance)`.
    ///
    /// Depth-first, nearer child first, pruning boxes farther than the best hit so far.
    pub fn closest(&self, query: Vec3) -> (usize, DVec3, DVec3, f64) {
        let query64 = query.as_dvec3();
        let mut best = (
            0usize,
            DVec3::new(1.0, 0.0, 0.0),
            DVec3::ZERO,
            f64::INFINITY,
        );
        let mut stack = [(0u32, 0.0f64); STACK_DEPTH];
        let mut depth = 1;
        while depth > 0 {
            depth -= 1;
            let (index, box_distance) = stack[depth];
            if box_distance >= best.3 {
                continue;
            }
            let node = self.nodes[index as usize];
            if node.left == LEAF {
                for slot in node.start as usize..node.end as usize {
                    let corners = self.corners[slot].map(|corner| corner.as_dvec3());
                    let (barycentric, point) = closest_on_triangle(query64, corners);
                    let distance = (point - query64).length_squared();
                    if distance < best.3 {
                        best = (slot, barycentric, point, distance);
                    }
                }
                continue;
            }
            let children = [node.left, node.left + 1].map(|child| {
                let child_node = &self.nodes[child as usize];
                (
                    child,
                    box_distance_squared(query, child_node.min, child_node.max),
                )
            });
            let (near, far) = if children[0].1 <= children[1].1 {
                (children[0], children[1])
            } else {
                (children[1], children[0])
            };
            stack[depth] = far;
            stack[depth + 1] = near;
            depth += 2;
        }
        best
    }
}

fn box_distance_squared(point: Vec3, min: Vec3, max: Vec3) -> f64 {
    let outside = (min - point).max(point - max).max(Vec3::ZERO).as_dvec3();
    outside.length_squared()
}

/// Closest point on triangle `abc` to `p` and its barycentric coordinates, by the Voronoi-region
/// method of Ericson, "Real-Time Collision Detection" (2005), §5.1.5.
pub(super) fn closest_on_triangle(p: DVec3, [a, b, c]: [DVec3; 3]) -> (DVec3, DVec3) {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(ap);
    let d2 = ac.dot(ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return (DVec3::X, a);
    }
    let bp = p - b;
    let d3 = ab.dot(bp);
    let d4 = ac.dot(bp);
    if d3 >= 0.0 && d4 <= d3 {
        return (DVec3::Y, b);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return (DVec3::new(1.0 - v, v, 0.0), a + ab * v);
    }
    let cp = p - c;
    let d5 = ab.dot(cp);
    let d6 = ac.dot(cp);
    if d6 >= 0.0 && d5 <= d6 {
        return (DVec3::Z, c);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return (DVec3::new(1.0 - w, 0.0, w), a + ac * w);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (DVec3::new(0.0, 1.0 - w, w), b + (c - b) * w);
    }
    let denominator = 1.0 / (va + vb + vc);
    let v = vb * denominator;
    let w = vc * denominator;
    (DVec3::new(1.0 - v - w, v, w), a + ab * v + ac * w)
}
