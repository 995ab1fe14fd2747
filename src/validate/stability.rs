//! The explicit stability edges of the heat and viscosity operators with the solver's kernels,
//! measured rather than taken from the literature's constants (REFERENCES.md, "Time-step
//! limits").
//!
//! The operators are linear: dT/dt = −K T and dv/dt = −A v. K and the Weiler A are self-adjoint
//! and positive semi-definite under the capacity (heat) or mass (viscosity) inner product; the
//! strain operator's rotation term is not self-adjoint, but its top mode is the checkerboard,
//! whose corrected gradient (and so rotation) vanishes, where it equals its symmetric Laplacian
//! part. Explicit Euler multiplies an eigenmode by 1 − dt λ, so it is stable while
//! dt ≤ 2 / λ_max.
//! λ_max is found by power iteration from a lattice checkerboard (the top mode's neighbourhood)
//! on a cube of lattice particles, through the solver's own stage functions
//! ([`heat::heating_rate`], [`viscosity::viscous_acceleration`]). The solver's step limit is
//! dt = 1 / max Σⱼ wᵢⱼ (the positivity bound, which Gershgorin puts at or below 2 / λ_max); the
//! report gives both, the edge in units of spacing² / α (or spacing² / ν) as the literature
//! states it (Morris et al. 1997: dt ≤ 0.125 h²/ν), and the growth of the checkerboard over 400
//! explicit steps just below and just above the edge, confirming it.

use glam::Vec3;

use super::ValidateError;
use crate::scene::{KernelKind, SceneSource, ViscousOperator};
use crate::sim::heat::{self, HeatTerms};
use crate::sim::domain::Periodicity;
use crate::sim::neighbours::{NeighbourLists, SpatialGrid, find_neighbours};
use crate::sim::view::{BoundaryView, FluidView};
use crate::sim::viscosity::{self, ViscousTerms};
use crate::sim::{Kernel, Simulation, density};

/// What the stability table shows, for the report.
pub const EXPLANATION: &str = "Explicit Euler multiplies an eigenmode of the heat operator K (dT/dt = −K T) or of the \
viscosity operators A (strain and Weiler) (dv/dt = −A v) by 1 − dt λ, so it is stable while dt ≤ 2/λ_max. λ_max is measured by \
power iteration from a lattice checkerboard on a 14³ cube of particles at 1 mm spacing, through the solver's own \
stage functions; the solver's explicit limit is dt = 1/max Σ w (the positivity bound). The growth columns are \
max|u| after 400 explicit steps from the checkerboard, at 0.98 and 1.02 times the measured edge.\n";

/// One operator's measured edge.
#[derive(Debug, Clone, PartialEq)]
pub struct StabilityEdge {
    /// The kernel.
    pub kernel: KernelKind,
    /// `heat` or `viscosity`.
    pub operator: &'static str,
    /// Particles in the test cube.
    pub particles: usize,
    /// Largest eigenvalue of K or A, 1/s.
    pub largest_eigenvalue: f64,
    /// The solver's explicit limit 1 / max Σ wᵢⱼ, s.
    pub solver_limit: f64,
    /// The stability edge 2 / λ_max, s.
    pub edge: f64,
    /// The edge in units of spacing² / diffusivity (α for heat, ν for viscosity).
    pub edge_in_diffusive_units: f64,
    /// max|u| after 400 explicit steps at 0.98 × edge, over its start.
    pub growth_below: f64,
    /// The same at 1.02 × edge.
    pub growth_above: f64,
}

const SPACING: f64 = 0.001;
const CUBE_SIDE_PARTICLES: usize = 14;
const POWER_ITERATIONS: usize = 300;
const GROWTH_STEPS: usize = 400;

/// The lattice cube, its neighbours and densities, built through the solver's setup.
struct Lattice {
    sim: Simulation,
    kernel: Kernel,
    neighbours: NeighbourLists,
    empty: NeighbourLists,
    density: Vec<f32>,
    rest_density: Vec<f32>,
    checkerboard: Vec<f64>,
}

impl Lattice {
    fn new(kernel_kind: KernelKind) -> Result<Self, ValidateError> {
        let side = SPACING * CUBE_SIDE_PARTICLES as f64;
        let kernel_name = match kernel_kind {
            KernelKind::Wendland => "wendland",
            KernelKind::Cubic => "cubic",
        };
        let text = format!(
            r#"
[scene]
particle_spacing = {SPACING}
gravity = [0.0, 0.0, 0.0]
[solver]
motion = false
kernel = "{kernel_name}"
[[material]]
name = "wax"
density = 900.0
conductivity = 0.25
specific_heat = 2500.0
latent_heat = 0.0
yield_stress = 0.0
consistency = 1.0
[[object]]
name = "cube"
material = "wax"
primitive = {{ box = {{ min = [0.0, 0.0, 0.0], max = [{side}, {side}, {side}] }} }}
temperature = {{ uniform = 20.0 }}
"#
        );
        let scene = crate::scene::from_toml_str(&text, SceneSource::default()).map_err(|error| ValidateError::Scene { case: "stability", error })?;
        let sim = Simulation::new(&scene).map_err(|error| ValidateError::Sim { case: "stability", error })?;
        let kernel = sim.settings().kernel;
        let positions = sim.particles().position.clone();
        let mut grid = SpatialGrid::default();
        grid.build(&positions, kernel.support_radius());
        let mut neighbours = NeighbourLists::default();
        find_neighbours(&positions, Some(&grid), &grid, kernel.support_radius(), true, &Periodicity::NONE, &mut neighbours);
        let mut empty = NeighbourLists::default();
        find_neighbours(&positions, None, &SpatialGrid::default(), kernel.support_radius(), false, &Periodicity::NONE, &mut empty);
        let rest_density: Vec<f32> = sim.particles().material.iter().map(|&m| sim.materials()[m as usize].rest_density).collect();
        let mut lattice = Self { sim, kernel, neighbours, empty, density: Vec::new(), rest_density, checkerboard: Vec::new() };
        let mut computed = Vec::new();
        density::compute_density(lattice.fluid(), lattice.walls(), &mut computed);
        lattice.density = computed;
        lattice.checkerboard = positions
            .iter()
            .map(|x| {
                let index = (f64::from(x.x + x.y + x.z) / SPACING + 0.25).floor() as i64;
                if index % 2 == 0 { 1.0 } else { -1.0 }
            })
            .collect();
        Ok(lattice)
    }

    fn fluid(&self) -> FluidView<'_> {
        let p = self.sim.particles();
        FluidView { position: &p.position, mass: &p.mass, rest_density: &self.rest_density, neighbours: &self.neighbours, kernel: &self.kernel, periodicity: &Periodicity::NONE, uniform_mass: FluidView::masses_are_uniform(&p.mass) }
    }

    fn walls(&self) -> BoundaryView<'_> {
        BoundaryView { position: &[], volume: &[], collider: &[], neighbours: &self.empty }
    }

    /// −dT/dt = K T (insulated cube), and the solver's limit 1 / max Σ w.
    fn heat_operator(&self, temperature: &[f64], out: &mut Vec<f64>) -> f64 {
        let p = self.sim.particles();
        let terms = HeatTerms {
            density: &self.density,
            material: &p.material,
            materials: self.sim.materials(),
            collider_temperature: &[],
            ambient: 20.0,
            surface_transfer: 0.0,
            source_power_density: &[],
            smoothing_length_squared: (SPACING * SPACING) as f32,
            lattice_response: self.sim.settings().lattice_response,
            area_calibration: 1.0,
        };
        let mut power = Vec::new();
        let max_weight = heat::heating_rate(self.fluid(), self.walls(), terms, temperature, SPACING as f32, out, &mut power);
        out.iter_mut().for_each(|r| *r = -*r);
        1.0 / max_weight
    }

    /// −dv/dt = A v (viscosity 1 Pa·s everywhere) with `operator`, flattened, and the
    /// solver's limit. The `Strain` operator's rotation rates come from `velocity` itself, as
    /// in an explicit step.
    fn viscous_operator(&self, operator: ViscousOperator, velocity: &[f64], out: &mut Vec<f64>) -> f64 {
        let n = self.sim.particles().len();
        let eta = vec![1.0f32; n];
        let v: Vec<Vec3> = velocity.chunks(3).map(|c| Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32)).collect();
        let (mut strain_rate, mut rotation) = (Vec::new(), Vec::new());
        if operator == ViscousOperator::Strain {
            viscosity::compute_strain_rate(self.fluid(), self.walls(), &v, &self.density, &mut strain_rate, &mut rotation);
        }
        let terms = ViscousTerms {
            operator,
            density: &self.density,
            viscosity: &eta,
            rotation: &rotation,
            friction: &[],
            no_slip: &[],
            smoothing_length_squared: (SPACING * SPACING) as f32,
            lattice_response: self.sim.settings().lattice_response,
            rigid: &[],
        };
        out.resize(3 * n, 0.0);
        let mut max_weight = 0.0f32;
        for i in 0..n {
            let (a, weight) = viscosity::viscous_acceleration(i, self.fluid(), self.walls(), terms, &v);
            max_weight = max_weight.max(weight);
            for k in 0..3 {
                out[3 * i + k] = -f64::from(a[k]);
            }
        }
        1.0 / f64::from(max_weight)
    }
}

fn weighted_dot(weight: &[f64], a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).zip(weight).map(|((x, y), w)| w * x * y).sum()
}

/// λ_max of `operator` by power iteration from `start` (Rayleigh quotient in the `weight` inner
/// product), then the growth of `start` under explicit Euler at 0.98 and 1.02 × 2/λ_max.
fn measure_operator(start: &[f64], weight: &[f64], operator: &mut dyn FnMut(&[f64], &mut Vec<f64>) -> f64) -> (f64, f64, f64, f64) {
    let mut vector = start.to_vec();
    let mut image = Vec::new();
    let mut eigenvalue = 0.0;
    let mut limit = f64::NAN;
    for _ in 0..POWER_ITERATIONS {
        let norm = weighted_dot(weight, &vector, &vector).sqrt();
        vector.iter_mut().for_each(|v| *v /= norm);
        limit = operator(&vector, &mut image);
        eigenvalue = weighted_dot(weight, &vector, &image);
        vector.clone_from(&image);
    }
    let edge = 2.0 / eigenvalue;
    let start_size = start.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let mut growth = |factor: f64| {
        let dt = factor * edge;
        let mut state = start.to_vec();
        for _ in 0..GROWTH_STEPS {
            operator(&state, &mut image);
            state.iter_mut().zip(&image).for_each(|(s, k)| *s -= dt * k);
        }
        state.iter().fold(0.0f64, |m, v| m.max(v.abs())) / start_size
    };
    let (below, above) = (growth(0.98), growth(1.02));
    (eigenvalue, limit, below, above)
}

/// Measures both operators' edges with `kernel`.
pub fn measure(kernel: KernelKind) -> Result<Vec<StabilityEdge>, ValidateError> {
    let lattice = Lattice::new(kernel)?;
    let p = lattice.sim.particles();
    let material = &lattice.sim.materials()[0];
    let capacity: Vec<f64> = p.mass.iter().map(|&m| f64::from(m) * material.properties.specific_heat).collect();
    let diffusivity = material.properties.conductivity / (material.properties.density * material.properties.specific_heat);
    let (heat_eigenvalue, heat_limit, heat_below, heat_above) = measure_operator(&lattice.checkerboard, &capacity, &mut |t, out| lattice.heat_operator(t, out));
    let mass: Vec<f64> = p.mass.iter().flat_map(|&m| [f64::from(m); 3]).collect();
    let velocity_start: Vec<f64> = lattice.checkerboard.iter().flat_map(|&c| [c, 0.5 * c, -0.25 * c]).collect();
    let kinematic_viscosity = 1.0 / f64::from(material.rest_density);
    let spacing_squared = SPACING * SPACING;
    let mut edges = vec![
        StabilityEdge {
            kernel,
            operator: "heat",
            particles: p.len(),
            largest_eigenvalue: heat_eigenvalue,
            solver_limit: heat_limit,
            edge: 2.0 / heat_eigenvalue,
            edge_in_diffusive_units: 2.0 / heat_eigenvalue * diffusivity / spacing_squared,
            growth_below: heat_below,
            growth_above: heat_above,
        },
    ];
    for (operator, name) in [(ViscousOperator::Strain, "viscosity (strain)"), (ViscousOperator::Weiler, "viscosity (weiler)")] {
        let (eigenvalue, limit, below, above) = measure_operator(&velocity_start, &mass, &mut |v, out| lattice.viscous_operator(operator, v, out));
        edges.push(StabilityEdge {
            kernel,
            operator: name,
            particles: p.len(),
            largest_eigenvalue: eigenvalue,
            solver_limit: limit,
            edge: 2.0 / eigenvalue,
            edge_in_diffusive_units: 2.0 / eigenvalue * kinematic_viscosity / spacing_squared,
            growth_below: below,
            growth_above: above,
        });
    }
    Ok(edges)
}

/// A Markdown table of measured edges.
pub fn markdown(edges: &[StabilityEdge]) -> String {
    let mut out = String::from(
        "| kernel | operator | particles | λ_max (1/s) | solver limit 1/maxΣw (s) | edge 2/λ_max (s) | edge / solver limit | edge × diffusivity / spacing² | growth at 0.98 edge | growth at 1.02 edge |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for e in edges {
        out.push_str(&format!(
            "| {:?} | {} | {} | {:.4e} | {:.4e} | {:.4e} | {:.3} | {:.4} | {:.3e} | {:.3e} |\n",
            e.kernel,
            e.operator,
            e.particles,
            e.largest_eigenvalue,
            e.solver_limit,
            e.edge,
            e.edge / e.solver_limit,
            e.edge_in_diffusive_units,
            e.growth_below,
            e.growth_above
        ));
    }
    out
}
