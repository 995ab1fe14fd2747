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

/// Below this jump number a material is never treated as rigid (see the module docs).
pub const MIN_RIGID_JUMP: f64 = 1.0e4;

/// Clusters smaller than this stay fluid: their inertia tensor is (nearly) singular and their
/// viscous cost negligible.
pub const MIN_CLUSTER_SIZE: usize = 8;

/// The cluster of a particle that is not rigid ([`RigidClusters::body`]).
pub const NOT_RIGID: u32 = u32::MAX;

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

    /// The cluster of each particle ([`NOT_RIGID`] for fluid ones; empty when the limit is off).
    pub fn body(&self) -> &[u32] {
        &self.cluster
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
        self.set_velocities(&motions, position, mass, velocity);
    }

    /// The members' velocities back to the rigid motion of their start-of-step velocities
    /// `start` (WCSPH with implicit viscosity): the viscous solve meets each body as the last
    /// step left it (its contacts held it there), not kicked by a load that this step's contacts
    /// will carry. Kicked, a body resting on the ground would meet the melt it carries, which
    /// its own pressure holds up, falling at g dt: the solve's reaction would hand it that
    /// melt's weight, and the melt would be dragged down the body every step. [`Self::kick`]
    /// adds the kick back after the solve. (With DFSPH the density solve before the viscous
    /// solve balances body and melt alike.)
    ///
    /// Reads `position`, `mass`, `start`; writes `velocity` of the members.
    pub fn restart(&self, position: &[Vec3], mass: &[f32], start: &[Vec3], velocity: &mut [Vec3]) {
        self.update_members(position, mass, velocity, |i, v| *v = start[i]);
    }

    /// vᵢ += dt aᵢ on the members, then their rigid motion ([`Self::project`]): with
    /// [`Self::restart`] before the viscous solve, the body ends with P(v0 + r + dt a), as if it
    /// had been kicked first.
    ///
    /// Reads `acceleration`, `position`, `mass`; writes `velocity` of the members.
    pub fn kick(&self, dt: f32, acceleration: &[Vec3], position: &[Vec3], mass: &[f32], velocity: &mut [Vec3]) {
        self.update_members(position, mass, velocity, |i, v| *v += dt * acceleration[i]);
    }

    /// `update` on the velocity of every member, then their rigid motion ([`Self::project`]).
    fn update_members(&self, position: &[Vec3], mass: &[f32], velocity: &mut [Vec3], update: impl Fn(usize, &mut Vec3) + Sync) {
        let rigid = &self.rigid;
        velocity.par_iter_mut().enumerate().filter(|(i, _)| rigid[*i]).for_each(|(i, v)| update(i, v));
        self.project(position, mass, velocity);
    }

    /// Contact of the clusters with the colliders, as rigid bodies: non-penetration and Coulomb
    /// friction at the members pressed against a collider, solved by sequential impulses on
    /// each body (Catto, "Iterative dynamics with temporal coherence", GDC 2005; the projected
    /// Gauss–Seidel of Erleben 2007). The density solve stops a body on a collider only up to
    /// its tolerance, which is a mean over every particle, so a body under a sustained torque or
    /// drag (melt flowing down one side of it) kept sinking at one edge and sliding at its base.
    /// After every other velocity change of the step, each contact's normal velocity is made
    /// non-negative and its tangential velocity zero, within the cone |λₜ| ≤ μ (λₙ + sᵢ), where
    /// sᵢ is the normal impulse the pressure already gave the member this step and
    /// μ = f/(1 − f) for the collider's friction f (0: frictionless; 0.5: μ = 1; 1: no slip).
    /// Only members with a positive pressure and collider neighbours are contacts: no load, no
    /// friction, and a body above the ground falls freely. Each body is solved in member order,
    /// so the result does not depend on the thread count.
    ///
    /// Reads `fluid` (start-of-step positions, masses, rest densities), `boundary`, `contact`;
    /// writes `velocity` of the cluster members.
    pub fn hold_on_colliders(&self, fluid: FluidView<'_>, boundary: BoundaryView<'_>, contact: ColliderContact<'_>, velocity: &mut [Vec3]) {
        if self.cluster_count() == 0 {
            return;
        }
        let motions: Vec<ClusterMotion> = (0..self.cluster_count())
            .into_par_iter()
            .map(|c| {
                let members = self.members_of(c);
                let mut motion = ClusterMotion::of(members, fluid.position, fluid.mass, velocity);
                let contacts: Vec<Contact> = members.iter().filter_map(|&i| Contact::of(i as usize, fluid, boundary, contact, motion.centre)).collect();
                if !contacts.is_empty() {
                    motion.resolve_contacts(&contacts);
                }
                motion
            })
            .collect();
        self.set_velocities(&motions, fluid.position, fluid.mass, velocity);
    }

    /// Marks in `resting` the members of every cluster pressed against a collider, that is with
    /// a member that [`Self::hold_on_colliders`] takes as a contact (a positive pressure and
    /// collider neighbours); every other row is false.
    ///
    /// Reads `fluid` (positions, rest densities), `boundary`, `contact`; writes `resting`.
    pub fn resting(&self, fluid: FluidView<'_>, boundary: BoundaryView<'_>, contact: ColliderContact<'_>, resting: &mut Vec<bool>) {
        resting.clear();
        resting.resize(fluid.len(), false);
        for c in 0..self.cluster_count() {
            let members = self.members_of(c);
            if members.iter().any(|&i| Contact::of(i as usize, fluid, boundary, contact, DVec3::ZERO).is_some()) {
                for &i in members {
                    resting[i as usize] = true;
                }
            }
        }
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
        // Velocities first, from the arms before the move, then the positions.
        let arm = |x: Vec3, (motion, rotation): &(ClusterMotion, DQuat)| *rotation * (x.as_dvec3() - motion.centre);
        self.round_member_velocities(mass, velocity, |i, c| {
            let body = &moves[c as usize];
            body.0.linear + body.0.spin.cross(arm(position[i], body))
        });
        let cluster = &self.cluster;
        position.par_iter_mut().enumerate().for_each(|(i, x)| {
            if cluster[i] != NOT_RIGID {
                let body = &moves[cluster[i] as usize];
                *x = (body.0.centre + body.0.linear * dt + arm(*x, body)).as_vec3();
            }
        });
    }

    fn members_of(&self, c: usize) -> &[u32] {
        &self.members[self.starts[c] as usize..self.starts[c + 1] as usize]
    }

    /// vᵢ = V + ω × (xᵢ − X) for every member of every cluster.
    fn set_velocities(&self, motions: &[ClusterMotion], position: &[Vec3], mass: &[f32], velocity: &mut [Vec3]) {
        self.round_member_velocities(mass, velocity, |i, c| {
            let motion = &motions[c as usize];
            motion.linear + motion.spin.cross(position[i].as_dvec3() - motion.centre)
        });
    }

    /// Writes `rigid_velocity(i, cluster)` (f64) into the f32 velocity of every member, carrying
    /// each rounding error as momentum to the cluster's next member in index order (error
    /// diffusion). Rounded one by one, the members of a body, which share nearly the same velocity,
    /// round the same way: the body gained up to half an ulp of its velocity per projection, and a
    /// body coasting at 1e-7 m/s lost 1e-4 of its momentum in 5,000 steps. Carried, each run of
    /// [`ROUNDING_RUN`] particles leaves at most one member's half ulp. The runs are fixed ranges of
    /// the particle index, so the result does not depend on the thread count.
    fn round_member_velocities(&self, mass: &[f32], velocity: &mut [Vec3], rigid_velocity: impl Fn(usize, u32) -> DVec3 + Sync) {
        let cluster = &self.cluster;
        velocity.par_chunks_mut(ROUNDING_RUN).enumerate().for_each(|(run, velocities)| {
            // The clusters met in this run and the momentum each still owes, kg·m/s.
            let mut carried: Vec<(u32, DVec3)> = Vec::new();
            for (k, v) in velocities.iter_mut().enumerate() {
                let i = run * ROUNDING_RUN + k;
                let c = cluster[i];
                if c == NOT_RIGID {
                    continue;
                }
                let slot = match carried.iter().position(|(owner, _)| *owner == c) {
                    Some(slot) => slot,
                    None => {
                        carried.push((c, DVec3::ZERO));
                        carried.len() - 1
                    }
                };
                let m = f64::from(mass[i]);
                let wanted = rigid_velocity(i, c) + carried[slot].1 / m;
                *v = wanted.as_vec3();
                carried[slot].1 = m * (wanted - v.as_dvec3());
            }
        });
    }
}

/// Particles per run of [`RigidClusters::round_member_velocities`].
const ROUNDING_RUN: usize = 4096;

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

/// The inputs of [`RigidClusters::hold_on_colliders`] besides the views and the velocities.
#[derive(Debug, Clone, Copy)]
pub struct ColliderContact<'a> {
    /// Friction f of each collider, 0–1.
    pub friction: &'a [f32],
    /// The step's pressure of each particle, Pa.
    pub pressure: &'a [f32],
    /// The pressure of each boundary particle in the pressure force (WCSPH,
    /// [`super::pressure::boundary_pressure`]); empty where a rigid member's push on a collider is
    /// Akinci's term alone (DFSPH, whose walls' pressure leaves the members out).
    pub boundary_pressure: &'a [f32],
    /// Densities at the start of the step, kg/m³.
    pub density: &'a [f32],
    /// The gain the density solve gave each particle's push against the colliders (empty: 1).
    pub gain: &'a [f32],
    /// The step, s.
    pub dt: f32,
}

/// Sequential-impulse sweeps over a body's contacts; they stop earlier once no impulse changes
/// by more than [`CONTACT_TOLERANCE`] of the body's momentum and support.
const CONTACT_SWEEPS: usize = 64;
const CONTACT_TOLERANCE: f64 = 1.0e-6;

/// One member pressed against a collider.
#[derive(Debug, Clone, Copy)]
struct Contact {
    /// Arm from the body's centre of mass, m.
    arm: DVec3,
    /// Unit normal out of the collider.
    normal: DVec3,
    /// The pressure's normal impulse on the member this step, N·s.
    support: f64,
    /// Coulomb coefficient μ.
    coulomb: f64,
}

impl Contact {
    /// Member `i` as a contact, if it has collider neighbours and the collider term of the
    /// pressure push ([`super::dfsph`], [`super::pressure`]) presses it out: the normal is
    /// −Σᵦ Vᵦ∇Wᵢᵦ normalised, the support dt mᵢ gᵢ n·(−Σᵦ ρ0ᵢVᵦ (κᵢ + κᵦ) ∇Wᵢᵦ), κᵢ = pᵢ/ρᵢ²,
    /// κᵦ = p_b/ρ0ᵢ² (0 without boundary pressures).
    fn of(i: usize, fluid: FluidView<'_>, boundary: BoundaryView<'_>, contact: ColliderContact<'_>, centre: DVec3) -> Option<Self> {
        let pressure = contact.pressure.get(i).copied().unwrap_or(0.0);
        if (pressure <= 0.0 && contact.boundary_pressure.is_empty()) || boundary.neighbours.of(i).is_empty() {
            return None;
        }
        let xi = fluid.position[i];
        let rest_density = fluid.rest_density[i];
        let (mut gradient, mut boundary_push, mut friction) = (Vec3::ZERO, Vec3::ZERO, 0.0f32);
        for &b in boundary.neighbours.of(i) {
            let b = b as usize;
            let offset = fluid.wall_offset(xi, boundary.position[b]);
            let term = rest_density * boundary.volume[b] * fluid.kernel.gradient(offset, offset.length());
            if let Some(&pb) = contact.boundary_pressure.get(b) {
                boundary_push -= pb / (rest_density * rest_density) * term;
            }
            gradient += term;
            friction = friction.max(contact.friction[boundary.collider[b] as usize]);
        }
        let strength = f64::from(gradient.length());
        if strength == 0.0 {
            return None;
        }
        let normal = -gradient.as_dvec3() / strength;
        let kappa = f64::from(pressure) / f64::from(contact.density[i]).powi(2);
        let gain = f64::from(contact.gain.get(i).copied().unwrap_or(1.0));
        let impulse = f64::from(contact.dt) * f64::from(fluid.mass[i]) * gain;
        let support = impulse * kappa * strength + impulse * normal.dot(boundary_push.as_dvec3());
        if support <= 0.0 {
            return None;
        }
        let friction = f64::from(friction);
        Some(Self {
            arm: xi.as_dvec3() - centre,
            normal,
            support,
            coulomb: if friction >= 1.0 { f64::INFINITY } else { friction / (1.0 - friction) },
        })
    }
}

impl ClusterMotion {
    /// Velocity of the body point at `arm`.
    fn point_velocity(&self, arm: DVec3) -> DVec3 {
        self.linear + self.spin.cross(arm)
    }

    /// Applies the impulse `impulse` at `arm`.
    fn apply_impulse(&mut self, inverse_inertia: DMat3, arm: DVec3, impulse: DVec3) {
        self.linear += impulse / self.mass;
        self.spin += inverse_inertia * arm.cross(impulse);
    }

    /// 1/(1/M + (r × d)·I⁻¹(r × d)): the mass the body shows to an impulse along `direction` at `arm`.
    fn effective_mass(&self, inverse_inertia: DMat3, arm: DVec3, direction: DVec3) -> f64 {
        let twist = arm.cross(direction);
        1.0 / (1.0 / self.mass + twist.dot(inverse_inertia * twist))
    }

    /// Sequential impulses on `contacts` ([`RigidClusters::hold_on_colliders`]): accumulated
    /// normal impulses kept non-negative, accumulated tangential ones inside the friction cone.
    fn resolve_contacts(&mut self, contacts: &[Contact]) {
        let inverse_inertia = self.inertia.inverse();
        let mut normal_impulse = vec![0.0f64; contacts.len()];
        let mut tangential_impulse = vec![DVec3::ZERO; contacts.len()];
        let support: f64 = contacts.iter().map(|c| c.support).sum();
        let scale = CONTACT_TOLERANCE * (self.mass * self.linear.length() + support).max(f64::MIN_POSITIVE);
        for _ in 0..CONTACT_SWEEPS {
            let mut largest_change = 0.0f64;
            for (k, c) in contacts.iter().enumerate() {
                let approach = self.point_velocity(c.arm).dot(c.normal);
                let total = (normal_impulse[k] - approach * self.effective_mass(inverse_inertia, c.arm, c.normal)).max(0.0);
                let change = total - normal_impulse[k];
                normal_impulse[k] = total;
                self.apply_impulse(inverse_inertia, c.arm, change * c.normal);
                largest_change = largest_change.max(change.abs());

                let velocity = self.point_velocity(c.arm);
                let slip = velocity - velocity.dot(c.normal) * c.normal;
                let speed = slip.length();
                if speed == 0.0 {
                    continue;
                }
                let direction = slip / speed;
                let wanted = tangential_impulse[k] - speed * self.effective_mass(inverse_inertia, c.arm, direction) * direction;
                let limit = c.coulomb * (normal_impulse[k] + c.support);
                let total = if wanted.length() > limit { wanted * (limit / wanted.length()) } else { wanted };
                let change = total - tangential_impulse[k];
                tangential_impulse[k] = total;
                self.apply_impulse(inverse_inertia, c.arm, change);
                largest_change = largest_change.max(change.length());
            }
            if largest_change <= scale {
                break;
            }
        }
    }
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
