//! The rigid limit: connected frozen particles move as one rigid body (Carlson, Mucha &
//! Turk 2004, "Rigid fluid: animating the interplay between rigid bodies and fluid", §4: the
//! velocities of a rigid region are replaced by the rigid motion with the same linear and
//! angular momentum).
//!
//! **When a particle counts as frozen.** Below its yield stress the GNF material is a Newtonian
//! fluid of viscosity η0 = (J + 1) τ0/γ̇1 (the low-rate plateau). A column of height H under its
//! own weight carries the stress ρ g (H − z), which makes it creep at the axial strain rate
//! ρ g (H − z)/(3 η0) (Trouton viscosity 3η0); integrated over the height, its top sinks at
//! ρ g H²/(6 η0). Over the remaining animation time T the creep is therefore at most
//! δ = ρ g H² T/(6 η0). A particle is frozen when
//!
//! - δ ≤ f · particle_spacing, i.e. η0 ≥ η_rigid = ρ g H² T / (6 f particle_spacing), with
//!   f = `rigid_creep_fraction` (default 0.1) and H the current height of its object;
//! - the load stays below the yield stress, ρ g H < τ0 (above it the material flows, and the
//!   plateau does not apply); materials without a yield stress are never frozen;
//! - J ≥ [`MIN_RIGID_JUMP`]: the creep estimate only sees gravity, and below this J an impact
//!   or an initial shear would visibly deform the material within a frame.
//!
//! Frozen particles of one object that are connected through the neighbour lists form a
//! cluster; clusters of fewer than [`MIN_CLUSTER_SIZE`] particles stay fluid. The test runs every
//! step, so a cluster that warms loses its particles back to the fluid the step they thaw, and
//! T shrinks as the animation goes on.

use glam::{DMat3, DQuat, DVec3, Vec3};
use rayon::prelude::*;

use super::material::Material;
use super::neighbours::NeighbourLists;
use super::rheology;
use super::view::{BoundaryView, FluidView};
use super::viscosity::ViscousTerms;

/// Below this jump number a material is never treated as rigid (see the module docs).
pub const MIN_RIGID_JUMP: f64 = 1.0e4;

/// Clusters smaller than this stay fluid: their inertia tensor is (nearly) singular and their
/// viscous cost negligible.
pub const MIN_CLUSTER_SIZE: usize = 8;

const NOT_RIGID: u32 = u32::MAX;

/// Inputs of the frozen test for one step.
#[derive(Clone, Copy)]
pub struct RigidCriterion<'a> {
    /// Materials.
    pub materials: &'a [Material],
    /// Material of each particle.
    pub material: &'a [u16],
    /// Object of each particle.
    pub object: &'a [u16],
    /// Temperatures (empty: every particle at `uniform_temperature`), °C.
    pub temperature: &'a [f64],
    /// Temperature without a temperature field, °C.
    pub uniform_temperature: f64,
    /// Current height (vertical extent) of each object, m.
    pub object_height: &'a [f32],
    /// |g|, m/s².
    pub gravity: f64,
    /// Animation time left, s.
    pub remaining_time: f64,
    /// Allowed creep as a fraction of the spacing.
    pub creep_fraction: f64,
    /// Lattice spacing, m.
    pub particle_spacing: f64,
}

impl RigidCriterion<'_> {
    /// Whether particle `i` is frozen (see the module docs).
    pub fn is_frozen(&self, i: usize) -> bool {
        let material = &self.materials[self.material[i] as usize];
        let properties = &material.properties;
        if material.gnf.yield_stress <= 0.0 {
            return false;
        }
        let temperature = self.temperature.get(i).copied().unwrap_or(self.uniform_temperature);
        let jump = rheology::jump_number(properties, material.jump_interpolation, temperature);
        if jump < MIN_RIGID_JUMP {
            return false;
        }
        let height = f64::from(self.object_height[self.object[i] as usize]).max(self.particle_spacing);
        let load = properties.density * self.gravity * height;
        if load >= material.gnf.yield_stress {
            return false;
        }
        let rigid_viscosity = properties.density * self.gravity * height * height * self.remaining_time
            / (6.0 * self.creep_fraction * self.particle_spacing);
        material.gnf.rest_viscosity(jump) >= rigid_viscosity
    }
}

/// The rigid clusters of a step, reused between steps.
#[derive(Debug, Default)]
pub struct RigidClusters {
    /// Whether each particle moves rigidly this step (empty when the limit is off).
    pub rigid: Vec<bool>,
    /// Union–find parents, then the cluster of each particle (`NOT_RIGID` for fluid ones).
    cluster: Vec<u32>,
    /// Particle indices grouped by cluster, ascending within a cluster.
    members: Vec<u32>,
    /// Start of each cluster in `members` (one more entry than clusters).
    starts: Vec<u32>,
}

impl RigidClusters {
    /// Bytes per particle: the flag, the cluster and the member index, and the per-step sizes and
    /// slots of `find` ([`super::memory`]).
    pub const BYTES_PER_PARTICLE: usize = size_of::<bool>() + 2 * size_of::<u32>() + 2 * size_of::<u32>();

    /// Number of rigid clusters.
    pub fn cluster_count(&self) -> usize {
        self.starts.len().saturating_sub(1)
    }

    /// Number of particles that move rigidly.
    pub fn rigid_count(&self) -> usize {
        self.members.len()
    }

    /// Finds the frozen particles and groups them into connected clusters of one object.
    ///
    /// Reads `criterion` and the particle neighbour lists; writes the clusters and `rigid`.
    pub fn find(&mut self, criterion: RigidCriterion<'_>, neighbours: &NeighbourLists) {
        let n = criterion.material.len();
        self.rigid.clear();
        self.rigid.par_extend((0..n).into_par_iter().map(|i| criterion.is_frozen(i)));
        // Union–find over frozen pairs of one object; the root is always the smallest index,
        // so the clusters do not depend on the order pairs are visited in.
        self.cluster.clear();
        self.cluster.extend((0..n as u32).map(|i| if self.rigid[i as usize] { i } else { NOT_RIGID }));
        for i in 0..n {
            if !self.rigid[i] {
                continue;
            }
            for &j in neighbours.of(i) {
                let j = j as usize;
                if j > i && self.rigid[j] && criterion.object[i] == criterion.object[j] {
                    let (a, b) = (root(&mut self.cluster, i as u32), root(&mut self.cluster, j as u32));
                    if a != b {
                        self.cluster[a.max(b) as usize] = a.min(b);
                    }
                }
            }
        }
        for i in 0..n {
            if self.rigid[i] {
                self.cluster[i] = root(&mut self.cluster, i as u32);
            }
        }
        // Group by root, dropping clusters that are too small.
        let mut sizes = vec![0u32; n];
        for i in 0..n {
            if self.rigid[i] {
                sizes[self.cluster[i] as usize] += 1;
            }
        }
        let mut slot = vec![NOT_RIGID; n];
        self.starts.clear();
        self.starts.push(0);
        let mut total = 0u32;
        for (r, &size) in sizes.iter().enumerate() {
            if size as usize >= MIN_CLUSTER_SIZE {
                slot[r] = (self.starts.len() - 1) as u32;
                total += size;
                self.starts.push(total);
            }
        }
        self.members.clear();
        self.members.resize(total as usize, 0);
        let mut fill: Vec<u32> = self.starts[..self.starts.len() - 1].to_vec();
        for i in 0..n {
            if !self.rigid[i] {
                continue;
            }
            let s = slot[self.cluster[i] as usize];
            if s == NOT_RIGID {
                self.rigid[i] = false;
                self.cluster[i] = NOT_RIGID;
            } else {
                self.members[fill[s as usize] as usize] = i as u32;
                fill[s as usize] += 1;
                self.cluster[i] = s;
            }
        }
    }

    /// The gain on each particle's push against the colliders in a DFSPH solve (1 for fluid
    /// particles). A rigid cluster spreads the push on its compressed particles over all its mass,
    /// so a κ sized to stop one particle stops the body only by M_contact/M_cluster; the gain
    /// max(1, ½ M_cluster/M_contact) (M_contact: the mass of the members with κ > 0) restores
    /// most of that per iteration, under-relaxed by ½ so contacts with differing normals do not
    /// overshoot. It acts on the collider term only: between particles the push stays
    /// antisymmetric, so bodies in contact with each other or with fluid conserve momentum.
    ///
    /// Reads `kappa` and `mass`; writes `gain`.
    pub fn pressure_gain(&self, kappa: &[f32], mass: &[f32], gain: &mut Vec<f32>) {
        gain.clear();
        gain.resize(kappa.len(), 1.0);
        for c in 0..self.cluster_count() {
            let members = &self.members[self.starts[c] as usize..self.starts[c + 1] as usize];
            let (total, contact) = members.iter().fold((0.0f64, 0.0f64), |(t, k), &i| {
                let m = f64::from(mass[i as usize]);
                (t + m, if kappa[i as usize] > 0.0 { k + m } else { k })
            });
            if contact > 0.0 {
                let g = (0.5 * total / contact).max(1.0) as f32;
                for &i in members {
                    gain[i as usize] = g;
                }
            }
        }
    }

    /// Replaces the velocities of every cluster by the rigid motion with the cluster's linear
    /// and angular momentum: vᵢ = P/M + ω × (xᵢ − X), ω = I⁻¹ L about the centre of mass X
    /// (Carlson et al. 2004, §4).
    ///
    /// Reads `position` and `mass`; writes `velocity` of the cluster members.
    pub fn project(&self, position: &[Vec3], mass: &[f32], velocity: &mut [Vec3]) {
        if self.cluster_count() == 0 {
            return;
        }
        let motions: Vec<ClusterMotion> = (0..self.cluster_count())
            .into_par_iter()
            .map(|c| ClusterMotion::of(self.members_of(c), position, mass, velocity))
            .collect();
        self.set_velocities(&motions, position, velocity);
    }

    /// Collider friction on the clusters, implicit at the body level: each cluster's rigid
    /// motion U = (V, ω) solves (M₆ − dt K₆) U′ = M₆ U, where K₆ gathers the collider term of
    /// its members, fᵢ = mᵢ Σᵦ Aᵢᵦ vᵢ with vᵢ = V + ω × rᵢ ([`ViscousTerms::wall_drag`],
    /// friction × the member's own η): the same drag a fluid
    /// particle feels, summed over the body as force and torque. M₆ − dt K₆ is symmetric
    /// positive definite, so a frozen body on a collider sticks (as a frozen fluid particle
    /// would) however stiff it is. Expects velocities already rigid ([`Self::project`]).
    ///
    /// Reads `fluid` (start-of-step positions, masses), `boundary`, `terms`; writes `velocity`
    /// of the cluster members.
    pub fn apply_wall_friction(&self, fluid: FluidView<'_>, boundary: BoundaryView<'_>, terms: ViscousTerms<'_>, dt: f32, velocity: &mut [Vec3]) {
        if self.cluster_count() == 0 {
            return;
        }
        let kernel = fluid.kernel;
        let dt = f64::from(dt);
        let motions: Vec<ClusterMotion> = (0..self.cluster_count())
            .into_par_iter()
            .map(|c| {
                let members = self.members_of(c);
                let mut motion = ClusterMotion::of(members, fluid.position, fluid.mass, velocity);
                // System matrix M₆ − dt K₆, row-major 6 × 6, and right-hand side M₆ U.
                let mut system = [[0.0f64; 6]; 6];
                for k in 0..3 {
                    system[k][k] = motion.mass;
                    for l in 0..3 {
                        system[3 + k][3 + l] = motion.inertia.col(l)[k];
                    }
                }
                let angular = motion.inertia * motion.spin;
                let mut rhs = [
                    motion.mass * motion.linear.x,
                    motion.mass * motion.linear.y,
                    motion.mass * motion.linear.z,
                    angular.x,
                    angular.y,
                    angular.z,
                ];
                let mut touching = false;
                for &i in members {
                    let i = i as usize;
                    let xi = fluid.position[i];
                    let mut drag = DMat3::ZERO;
                    for &b in boundary.neighbours.of(i) {
                        let b = b as usize;
                        let friction = terms.friction[boundary.collider[b] as usize];
                        let offset = fluid.wall_offset(xi, boundary.position[b]);
                        let w = terms.wall_weight(kernel, i, offset, boundary.volume[b], friction);
                        if w != 0.0 {
                            drag += terms.wall_drag(w, offset).as_dmat3();
                        }
                    }
                    if drag == DMat3::ZERO {
                        continue;
                    }
                    touching = true;
                    // K₆ block of member i: mᵢ [[A, −A R], [R A, −R A R]], R = [rᵢ]×.
                    let a = f64::from(fluid.mass[i]) * drag;
                    let r = cross_matrix(xi.as_dvec3() - motion.centre);
                    let blocks = [[a, -(a * r)], [r * a, -(r * a * r)]];
                    for (bi, row) in blocks.iter().enumerate() {
                        for (bj, block) in row.iter().enumerate() {
                            for k in 0..3 {
                                for l in 0..3 {
                                    system[3 * bi + k][3 * bj + l] -= dt * block.col(l)[k];
                                }
                            }
                        }
                    }
                }
                if touching && let Some(u) = solve6(system, &mut rhs) {
                    motion.linear = DVec3::new(u[0], u[1], u[2]);
                    motion.spin = DVec3::new(u[3], u[4], u[5]);
                }
                motion
            })
            .collect();
        self.set_velocities(&motions, fluid.position, velocity);
    }

    /// Moves every cluster as a rigid body over `dt`: xᵢ ← X + V dt + R(ω dt)(xᵢ − X) and
    /// vᵢ ← V + ω × (xᵢ − X)′, with R the rotation by the angle |ω| dt about ω. Integrating the
    /// rotation exactly keeps the body's shape and its angular momentum, where x += dt v would
    /// spiral the members outwards by (ω dt)²/2 of their radius per step. Free particles are
    /// left for [`super::integrate::drift`]. Expects velocities already rigid
    /// ([`Self::project`]).
    ///
    /// Reads `mass`; writes `position` and `velocity` of the cluster members.
    pub fn drift(&self, dt: f32, mass: &[f32], position: &mut [Vec3], velocity: &mut [Vec3]) {
        if self.cluster_count() == 0 {
            return;
        }
        let dt = f64::from(dt);
        let moves: Vec<(ClusterMotion, DQuat)> = (0..self.cluster_count())
            .into_par_iter()
            .map(|c| {
                let motion = ClusterMotion::of(self.members_of(c), position, mass, velocity);
                (motion, DQuat::from_scaled_axis(motion.spin * dt))
            })
            .collect();
        let cluster = &self.cluster;
        position.par_iter_mut().zip(velocity.par_iter_mut()).enumerate().for_each(|(i, (x, v))| {
            let c = cluster[i];
            if c != NOT_RIGID {
                let (motion, rotation) = &moves[c as usize];
                let arm = *rotation * (x.as_dvec3() - motion.centre);
                *x = (motion.centre + motion.linear * dt + arm).as_vec3();
                *v = (motion.linear + motion.spin.cross(arm)).as_vec3();
            }
        });
    }

    fn members_of(&self, c: usize) -> &[u32] {
        &self.members[self.starts[c] as usize..self.starts[c + 1] as usize]
    }

    /// vᵢ = V + ω × (xᵢ − X) for every member of every cluster.
    fn set_velocities(&self, motions: &[ClusterMotion], position: &[Vec3], velocity: &mut [Vec3]) {
        let cluster = &self.cluster;
        velocity.par_iter_mut().enumerate().for_each(|(i, v)| {
            let c = cluster[i];
            if c != NOT_RIGID {
                let motion = &motions[c as usize];
                *v = (motion.linear + motion.spin.cross(position[i].as_dvec3() - motion.centre)).as_vec3();
            }
        });
    }
}

/// The rigid motion of one cluster with its momentum.
#[derive(Debug, Clone, Copy)]
struct ClusterMotion {
    mass: f64,
    centre: DVec3,
    /// Inertia tensor about the centre (regularised), kg·m².
    inertia: DMat3,
    linear: DVec3,
    spin: DVec3,
}

impl ClusterMotion {
    /// The rigid motion with the linear and angular momentum of `members` (sums in f64 in
    /// member order, so the result does not depend on the thread count).
    fn of(members: &[u32], position: &[Vec3], mass: &[f32], velocity: &[Vec3]) -> Self {
        let mut total_mass = 0.0;
        let mut centre = DVec3::ZERO;
        let mut momentum = DVec3::ZERO;
        for &i in members {
            let m = f64::from(mass[i as usize]);
            total_mass += m;
            centre += m * position[i as usize].as_dvec3();
            momentum += m * velocity[i as usize].as_dvec3();
        }
        centre /= total_mass;
        let mut angular = DVec3::ZERO;
        let mut inertia = DMat3::ZERO;
        for &i in members {
            let m = f64::from(mass[i as usize]);
            let r = position[i as usize].as_dvec3() - centre;
            angular += m * r.cross(velocity[i as usize].as_dvec3());
            inertia += m * (DMat3::from_diagonal(DVec3::splat(r.length_squared())) - outer(r, r));
        }
        // A cluster in a line has no inertia about that line: regularise by a tiny fraction of
        // the trace so the solve stays finite and spins it about the other axes.
        let trace = inertia.x_axis.x + inertia.y_axis.y + inertia.z_axis.z;
        let inertia = inertia + DMat3::from_diagonal(DVec3::splat(1.0e-9 * trace.max(f64::MIN_POSITIVE)));
        Self { mass: total_mass, centre, inertia, linear: momentum / total_mass, spin: inertia.inverse() * angular }
    }
}

/// [r]×: the matrix with [r]× v = r × v.
fn cross_matrix(r: DVec3) -> DMat3 {
    DMat3::from_cols(DVec3::new(0.0, r.z, -r.y), DVec3::new(-r.z, 0.0, r.x), DVec3::new(r.y, -r.x, 0.0))
}

/// Solves the 6 × 6 system by Gaussian elimination with partial pivoting; `None` if singular.
fn solve6(mut a: [[f64; 6]; 6], b: &mut [f64; 6]) -> Option<[f64; 6]> {
    for col in 0..6 {
        let pivot = (col..6).max_by(|&x, &y| a[x][col].abs().total_cmp(&a[y][col].abs()))?;
        if a[pivot][col].abs() < f64::MIN_POSITIVE {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        for row in col + 1..6 {
            let factor = a[row][col] / a[col][col];
            let pivot_row = a[col];
            for (entry, pivot_entry) in a[row].iter_mut().zip(pivot_row).skip(col) {
                *entry -= factor * pivot_entry;
            }
            b[row] -= factor * b[col];
        }
    }
    let mut x = [0.0; 6];
    for row in (0..6).rev() {
        let tail: f64 = (row + 1..6).map(|k| a[row][k] * x[k]).sum();
        x[row] = (b[row] - tail) / a[row][row];
    }
    Some(x)
}

fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

/// The union–find root of `i`, halving the path on the way.
fn root(parent: &mut [u32], mut i: u32) -> u32 {
    while parent[i as usize] != i {
        let grandparent = parent[parent[i as usize] as usize];
        parent[i as usize] = grandparent;
        i = grandparent;
    }
    i
}
