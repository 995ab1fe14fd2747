//! Consistent orientation within each shell: meshes from the wild often have a few triangles wound the
//! other way (a flipped patch), which breaks the winding number near them (a flipped face counts −Ω
//! instead of +Ω, so points close to it test as outside).

use super::TriMesh;

impl TriMesh {
    /// Flips the triangles that disagree with the rest of their shell; returns how many were flipped.
    ///
    /// Triangles are joined across manifold edges (used by exactly two triangles); two joined triangles
    /// agree when they traverse the edge in opposite directions. Each connected set keeps the orientation
    /// of the larger share of its area and the rest is flipped to match, so a whole shell keeps the way it
    /// faces: an outward shell stays outward, and a nested shell that faces into a cavity (a hollow
    /// object, whose volume is then the outer minus the inner) stays so. A set that cannot be oriented (a
    /// Möbius strip) is left as it is. Deterministic; O(n log n) in the triangles.
    pub fn orient_shells(&mut self) -> usize {
        let count = self.triangles.len();
        // Each directed edge as (low, high, forward, triangle): sorting groups the uses of an edge.
        let mut edges: Vec<(u32, u32, bool, u32)> = Vec::with_capacity(3 * count);
        for (t, &[a, b, c]) in self.triangles.iter().enumerate() {
            for (from, to) in [(a, b), (b, c), (c, a)] {
                edges.push((from.min(to), from.max(to), from < to, t as u32));
            }
        }
        edges.sort_unstable();
        // For each triangle, its neighbours across manifold edges and whether the pair disagrees.
        let mut links: Vec<(u32, u32, bool)> = Vec::with_capacity(edges.len());
        for group in edges.chunk_by(|x, y| x.0 == y.0 && x.1 == y.1) {
            if let [first, second] = group {
                let disagree = first.2 == second.2;
                links.push((first.3, second.3, disagree));
                links.push((second.3, first.3, disagree));
            }
        }
        links.sort_unstable();
        let mut starts = vec![0usize; count + 1];
        for &(t, _, _) in &links {
            starts[t as usize + 1] += 1;
        }
        for t in 0..count {
            starts[t + 1] += starts[t];
        }

        let area = |t: usize| {
            let [a, b, c] = self.corners_f64(self.triangles[t]);
            0.5 * (b - a).cross(c - a).length()
        };
        // Breadth-first over each connected set: `side[t]` is whether t is flipped relative to the seed.
        let mut side: Vec<Option<bool>> = vec![None; count];
        let mut to_flip = Vec::new();
        let mut queue = std::collections::VecDeque::new();
        for seed in 0..count {
            if side[seed].is_some() {
                continue;
            }
            side[seed] = Some(false);
            queue.push_back(seed);
            let mut members = Vec::new();
            let mut orientable = true;
            let mut area_by_side = [0.0f64; 2];
            while let Some(t) = queue.pop_front() {
                let flipped = side[t].unwrap_or(false);
                members.push(t);
                area_by_side[usize::from(flipped)] += area(t);
                for &(_, neighbour, disagree) in &links[starts[t]..starts[t + 1]] {
                    let wanted = flipped ^ disagree;
                    match side[neighbour as usize] {
                        None => {
                            side[neighbour as usize] = Some(wanted);
                            queue.push_back(neighbour as usize);
                        }
                        Some(found) if found != wanted => orientable = false,
                        Some(_) => {}
                    }
                }
            }
            if orientable {
                // Ties keep the seed's side (the first triangle in the file).
                let minority = area_by_side[1] <= area_by_side[0];
                to_flip.extend(members.into_iter().filter(|&t| side[t] == Some(minority)));
            }
        }
        for &t in &to_flip {
            let [a, b, c] = self.triangles[t];
            self.triangles[t] = [a, c, b];
        }
        to_flip.len()
    }
}
