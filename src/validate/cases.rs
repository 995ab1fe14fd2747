//! The reference cases of REFERENCES.md, each a scene run at three or more particle spacings
//! and compared with its exact solution ([`super::exact`]). Heat cases use the wax-like test
//! material k = 0.25 W/(m·K), ρ = 900 kg/m³, c_p = 2500 J/(kg·K) (α = 1.11e-7 m²/s) without latent
//! heat, with particles frozen (`solver.motion = false`).
//!
//! The cases that need periodic boundaries (H1, V1, V2 Couette, V4) use `[domain]`; their walls
//! are layers of particles held at the wall's temperature or velocity after every step.

use glam::Vec3;

use super::exact::{self, HalfSpace};
use super::{CaseResult, ErrorNorms, Metric, Runner, ValidateError, Variant, parse_scene};
use crate::scene::{Scene, ViscousOperator};
use crate::sim::{SimError, Simulation};

/// Thermal diffusivity of the test material, m²/s.
pub const TEST_DIFFUSIVITY: f64 = 0.25 / (900.0 * 2500.0);

/// The reference cases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Case {
    /// H1: a slab 0 ≤ x ≤ 2 cm at 20 °C between walls at 80 and 20 °C (three layers of
    /// particles held at the wall temperature beyond each face), periodic in y and z through
    /// `[domain]`; u = T − T_R at Fo 0.01, 0.05, 0.1, 0.2, and the steady linear profile.
    H1Slab,
    /// H2: a cube of side 2 cm at 80 °C whose faces are a box collider at 20 °C; θ field at
    /// Fo = 0.02, 0.05, 0.1.
    H2Cube,
    /// H2: a sphere of radius 1 cm at 80 °C inside a shell of particles held at 20 °C (from
    /// R − spacing/2 out to R + 2.5 spacings: more than a support radius); θ field at Fo = 0.05,
    /// 0.1, 0.2.
    H2Sphere,
    /// H3: a Gaussian pulse (σ0 = 5 mm, ΔT = 60 K) in an insulated 6 cm box, at t = 112 s.
    H3Pulse,
    /// H4: two blocks of the same material at 80 and 20 °C in contact, at t = 60 s.
    H4Equal,
    /// H4: the cold block conducts four times better (k = 1 W/(m·K): T_i = 40 °C), t = 60 s.
    H4Unequal,
    /// H5: the maximum principle on H4 with unequal conductivities, checked after every step.
    H5MaxPrinciple,
    /// V2 (the rheometer part): an imposed uniform shear v_x = γ̇ y on a frozen block; the stress
    /// η(γ̇) γ̇ of the interior particles against the GNF flow curve, γ̇ = 1e-3 … 1e3 1/s, for
    /// J = 0, 10, 1e3, 1e6. It checks η(γ̇) and the γ̇ norm on an exact linear field.
    V2Rheometer,
    /// V2 with the moving plate: the GNF material (τ0 = 100 Pa, K = 0.5 Pa·s) between held walls
    /// 1 mm apart, started at the steady profile, the top wall at V0 = γ̇ L for γ̇ = 1e-3, 1e-1,
    /// 10, 1e3 1/s and J = 10, 1e3, 1e6, run to steady state. The stress on the plate, as a
    /// rheometer reads it (the fluid's viscous drag on the top wall's particles over its area), is
    /// compared with the flow curve at γ̇ = V0/L, which checks η(γ̇), the γ̇ norm and the wall
    /// treatment at once.
    V2GnfCouette,
    /// V1: start-up plane Poiseuille (Morris, Fox & Zhu 1997) between held walls y = 0 and
    /// y = 1 mm, periodic in x and z; u = v_x at t = 0.0225, 0.045, 0.1125, 0.225 and 0.99 s.
    V1Poiseuille,
    /// V2: start-up Couette flow, the top wall moving at V0 = 2.5e-5 m/s; u = v_x at the same
    /// times as V1.
    V2Couette,
    /// V4: Bingham plug flow between held walls 2H = 1 cm apart under G = 2000 Pa/m, the GNF
    /// material with τ0 = 5 Pa, K = μp = 1 Pa·s at J = 10, 100, 1000; u = v_x at t = 0.5 s
    /// against the Bingham profile (the GNF profile approaches it as J grows).
    V4Bingham,
    /// The magnitude of the two diffusion operators in a fully periodic box ([`Case::spacings`]
    /// gives 16, 24 and 32 particles per wavelength): the rate of change of a sine wave in one
    /// step against −ν k² u (a shear wave u_x(y) on both viscous operators) and −α k² T (heat).
    DiffusionRate,
    /// V10: a Newtonian column of height 4 cm settles to p = ρ g (H − z).
    V10Rest,
    /// A yield-stress cylinder H = D = 5 cm on the ground whose load stays under its yield
    /// stress (τ0 = 600 Pa against ρ g H = 490 Pa, J = 1e6) does not move over 2 s.
    HeapAtRest,
    /// The same cylinder at τ0 = 50 Pa, K = 1 Pa·s, J = 1e4 slumps, stops and stays stopped:
    /// the slump s' = (H − h)/H at t = 2 s against Pashias et al. 1996, and the height change over
    /// the last second.
    HeapSlump,
    /// A Bingham layer on an incline, periodic along the slope: flowing with the free-surface
    /// Bingham profile where G h > τ0, still where G h < τ0.
    Incline,
    /// A Newtonian film on a no-slip ground collider (friction 1), periodic along the ground,
    /// under gravity tilted along x: its flux against Nusselt's, G h³/(3μ), G = ρ g sin θ.
    NusseltFilm,
    /// Huppert's (1982) axisymmetric viscous gravity current: a Newtonian cylinder R0 = H = 6.8 cm
    /// of ν = 0.1 m²/s released on a no-slip ground spreads with r_N⁸ growing at 0.13591 g V³/ν.
    HuppertCurrent,
    /// Two densities in contact: a wax block (900 kg/m³, 80 °C) beside an aluminium block
    /// (2700 kg/m³, 20 °C), both frozen (J = 1e8), no gravity, no colliders, 2 s.
    TwoDensityContact,
    /// Two densities at rest: a dense Newtonian layer (3000 kg/m³) under a light one
    /// (1000 kg/m³) in an open box under gravity, settled as V10.
    TwoLayerRest,
    /// Linear momentum of a ball with random velocities, no gravity and no colliders.
    Momentum,
    /// Linear momentum of a rigid aluminium cube pressed into a wax cube, frozen (rigid–rigid)
    /// or liquid (rigid–fluid): bodies of different density in contact.
    ContactMomentum,
    /// Angular momentum of a spinning ball (v = ω × x).
    AngularMomentum,
    /// Kinetic energy of a high-J ball in rigid rotation (the viscous force must vanish).
    RigidRotation,
    /// A block translating uniformly neither deforms nor slows down.
    Galilean,
    /// Σ m c_p T of two insulated blocks in contact.
    HeatConservation,
}

impl Case {
    /// Every case, in report order.
    pub const ALL: [Case; 27] = [
        Case::H1Slab,
        Case::H2Cube,
        Case::H2Sphere,
        Case::H3Pulse,
        Case::H4Equal,
        Case::H4Unequal,
        Case::H5MaxPrinciple,
        Case::V1Poiseuille,
        Case::V2Couette,
        Case::V2Rheometer,
        Case::V2GnfCouette,
        Case::V4Bingham,
        Case::DiffusionRate,
        Case::V10Rest,
        Case::HeapAtRest,
        Case::HeapSlump,
        Case::Incline,
        Case::NusseltFilm,
        Case::HuppertCurrent,
        Case::TwoDensityContact,
        Case::TwoLayerRest,
        Case::Momentum,
        Case::ContactMomentum,
        Case::AngularMomentum,
        Case::RigidRotation,
        Case::Galilean,
        Case::HeatConservation,
    ];

    /// The name used on the command line and in the report.
    pub fn name(self) -> &'static str {
        match self {
            Case::H1Slab => "h1-slab",
            Case::H2Cube => "h2-cube",
            Case::H2Sphere => "h2-sphere",
            Case::H3Pulse => "h3-pulse",
            Case::H4Equal => "h4-equal",
            Case::H4Unequal => "h4-unequal",
            Case::H5MaxPrinciple => "h5-max-principle",
            Case::V1Poiseuille => "v1-poiseuille",
            Case::V2Couette => "v2-couette",
            Case::V2Rheometer => "v2-rheometer",
            Case::V2GnfCouette => "v2-gnf-couette",
            Case::V4Bingham => "v4-bingham",
            Case::DiffusionRate => "diffusion-rate",
            Case::V10Rest => "v10-rest",
            Case::HeapAtRest => "heap-at-rest",
            Case::HeapSlump => "heap-slump",
            Case::Incline => "incline",
            Case::NusseltFilm => "nusselt-film",
            Case::HuppertCurrent => "huppert-current",
            Case::TwoDensityContact => "two-density-contact",
            Case::TwoLayerRest => "two-layer-rest",
            Case::Momentum => "momentum",
            Case::ContactMomentum => "contact-momentum",
            Case::AngularMomentum => "angular-momentum",
            Case::RigidRotation => "rigid-rotation",
            Case::Galilean => "galilean",
            Case::HeatConservation => "heat-conservation",
        }
    }

    /// What is compared, for the report.
    pub fn description(self) -> &'static str {
        match self {
            Case::H1Slab => "slab between walls at 80/20 °C, periodic in y, z ([domain]); u = T − T_R at Fo 0.01, 0.05, 0.1, 0.2 (the steady profile at Fo 1 is a metric)",
            Case::H2Cube => "cube cooling, faces at T_w (box collider); u = T − T_w at Fo 0.02, 0.05, 0.1",
            Case::H2Sphere => "sphere cooling, surface at T_w (particle shell 2 support radii thick); u = T − T_w at Fo 0.05, 0.1, 0.2",
            Case::H3Pulse => "Gaussian pulse, insulated box; u = T − T∞ at t = 112 s (σ² = 2σ0²)",
            Case::H4Equal => "blocks at 80/20 °C in contact, same material; u = T − T_i at t = 60 s",
            Case::H4Unequal => "blocks in contact, k2 = 4 k1 (T_i = 40 °C); u = T − T_i at t = 60 s",
            Case::H5MaxPrinciple => "H4 unequal: largest excursion outside [20, 80] °C after any step, / (T1 − T2)",
            Case::V1Poiseuille => "start-up Poiseuille, periodic in x, z ([domain]), held no-slip walls; u = v_x at t = 0.0225 … 0.99 s, / max|u_ref| at each time",
            Case::V2Couette => "start-up Couette, top wall moving at V0, periodic in x, z; u = v_x at t = 0.0225 … 0.99 s",
            Case::V4Bingham => "Bingham plug flow (H = 5 mm, τ0 = 5 Pa, μp = 1 Pa·s, G = 2000 Pa/m, y0 = H/2); u = v_x at t = 0.5 s, / plug speed; series per J",
            Case::V2Rheometer => "imposed shear γ̇ = 1e-3…1e3 1/s: interior stress η γ̇ against the GNF flow curve",
            Case::V2GnfCouette => "steady GNF Couette, top wall at V0 = γ̇ L (γ̇ = 1e-3…1e3 1/s): |τ / τ(V0/L) − 1| of the stress on the plate (the fluid's viscous drag on the top wall's particles over its area) against the flow curve; series per J",
            Case::DiffusionRate => "periodic sine waves, one explicit step: |measured rate / exact rate − 1| for the viscous shear wave and for heat (series)",
            Case::V10Rest => "column at rest, 0.8 s = 12.5 √(H/g): |dp/dz / (−ρ g) − 1| over the interior (2.5 spacings from floor and surface), dp/dz the time mean over the second half",
            Case::HeapAtRest => "yield-stress cylinder under its yield stress (τ0 = 600 Pa > ρ g H = 490 Pa, J = 1e6): the largest particle displacement from t = 0.5 s to 2 s, / spacing",
            Case::HeapSlump => "yield-stress slump (H = D = 5 cm, τ0 = 50 Pa, K = 1 Pa·s, J = 1e4, ground friction 0.5): |s' − s'_Pashias| at t = 2 s, s' = (H − h)/H with h the 98th percentile height within r < H/4; series \"rest\": the height change over the last second, / spacing",
            Case::Incline => "Bingham layer h = 5 mm (τ0 = 5 Pa, μp = 1 Pa·s) on a plane tilted along x, periodic in x, z: G = ρ g sin θ = 2 τ0/h, u = v_x at t = 0.6 s against the free-surface Bingham profile (plug τ0/G deep), / plug speed, series per J; series \"still\": G h = 0.8 τ0, the largest displacement after 0.2 s, / spacing",
            Case::NusseltFilm => "Newtonian film h = 2 cm (ν = 0.1 m²/s) on a no-slip ground collider (friction 1), periodic along it, gravity tilted along x (sin θ = 0.05), 0.5 s: |flux / Nusselt's G h³/(3μ) − 1|, h = the particles' count × spacing³ over the periodic area",
            Case::HuppertCurrent => "Newtonian cylinder R0 = H = 6.8 cm, ν = 0.1 m²/s, on a no-slip ground (friction 1), 6 s: |slope / 0.13591 g V³/ν − 1| of r_N⁸ against t over 2–6 s (Huppert 1982), r_N = √(7⟨r²⟩/3) from the particles' radial second moment (the r_N of Huppert's profile (1 − r²/r_N²)^⅓ with that moment), V the volume the particles fill (their count × spacing³); metrics: the same slope from the outermost particle and from the bottom layer's",
            Case::TwoDensityContact => "wax (900 kg/m³, 80 °C) and aluminium (2700 kg/m³, 20 °C) blocks 2 × 0.6 × 0.6 cm touching along a face, J = 1e8, no gravity, 2 s: the largest change of the gap between their faces, / spacing (metrics: the aluminium face layer against the contact temperature, the wax face layer against semi-infinite conduction from it)",
            Case::TwoLayerRest => "4 cm of a 3000 kg/m³ Newtonian liquid under 4 cm of a 1000 kg/m³ one in an open box, 0.8 s: the worse of the two layers' |dp/dz / (−ρ g) − 1| over their interiors (2.5 spacings from floor, interface and surface), each dp/dz the time mean over the second half",
            Case::Momentum => "|Σ m v − Σ m v0| / Σ m |v0| after 0.01 s of random velocities (0.1 m/s)",
            Case::ContactMomentum => "rigid aluminium cube (2700 kg/m³) driven at 0.1 m/s into a wax cube (900 kg/m³), frozen (rigid-rigid) or liquid (rigid-fluid), no gravity, 0.05 s: max |Σ m v − Σ m v0| / Σ m |v0|",
            Case::AngularMomentum => "|L − L0| / |L0| after 0.01 s of a ball spinning at 5 rad/s",
            Case::RigidRotation => "|KE − KE0| / KE0 after 0.01 s of rigid rotation at J = 1e6",
            Case::Galilean => "max |x − (x0 + v t)| / spacing after one frame of uniform translation",
            Case::HeatConservation => "|Σ m c T − Σ m c T0| / Σ m c T0 after 60 s (insulated)",
        }
    }

    /// Whether the error is round-off (a conservation law, the maximum principle, or an operator
    /// exact on its test field) rather than discretisation error.
    pub fn is_exactness_check(self) -> bool {
        matches!(
            self,
            Case::H5MaxPrinciple | Case::V2Rheometer | Case::Momentum | Case::ContactMomentum | Case::AngularMomentum | Case::RigidRotation | Case::Galilean | Case::HeatConservation
        )
    }

    /// The family the case belongs to: its panel in the validation plot.
    pub fn family(self) -> Family {
        match self {
            Case::H1Slab | Case::H2Cube | Case::H2Sphere | Case::H3Pulse | Case::H4Equal | Case::H4Unequal => Family::HeatConduction,
            Case::V1Poiseuille | Case::V2Couette | Case::DiffusionRate | Case::NusseltFilm | Case::HuppertCurrent => Family::NewtonianFlow,
            Case::V2GnfCouette | Case::V4Bingham | Case::Incline => Family::NonNewtonianFlow,
            Case::V10Rest | Case::HeapAtRest | Case::HeapSlump | Case::TwoDensityContact | Case::TwoLayerRest => Family::RestAndContact,
            Case::Momentum | Case::ContactMomentum | Case::AngularMomentum | Case::RigidRotation | Case::Galilean => Family::Conservation,
            Case::H5MaxPrinciple | Case::HeatConservation | Case::V2Rheometer => Family::HeatAndRheologyExactness,
        }
    }

    /// Particle spacings, m, coarsest first.
    pub fn spacings(self) -> Vec<f64> {
        match self {
            // 10, 15, 20 particles across the slab.
            Case::H1Slab => vec![0.002, 0.02 / 15.0, 0.001],
            // 9, 13, 19 particles along the side: a particle sits at the centre.
            Case::H2Cube => [9.0, 13.0, 19.0].iter().map(|n| CUBE_SIDE / n).collect(),
            // R = m spacings, m = 6, 9, 13.
            Case::H2Sphere => [6.0, 9.0, 13.0].iter().map(|m| SPHERE_RADIUS / m).collect(),
            // Odd counts over the 6 cm box: 21, 25, 31 particles per side, one at the centre.
            Case::H3Pulse => [21.0, 25.0, 31.0].iter().map(|n| 2.0 * PULSE_HALF_WIDTH / n).collect(),
            // They divide the 2 and 3 cm blocks.
            Case::H4Equal | Case::H4Unequal | Case::H5MaxPrinciple | Case::HeatConservation => vec![0.002, 0.00125, 0.001],
            Case::V2Rheometer => vec![0.004, 0.003, 0.002],
            // 10, 15, 20 particles across the channel.
            Case::V1Poiseuille | Case::V2Couette | Case::V2GnfCouette => vec![1e-4, 1e-3 / 15.0, 5e-5],
            Case::V4Bingham => vec![1e-3, 1e-2 / 15.0, 5e-4],
            Case::V10Rest => vec![0.004, 0.003333, 0.002857],
            // 10, 14 and 18 particles across H = 5 cm.
            Case::HeapAtRest | Case::HeapSlump => [10.0, 14.0, 18.0].iter().map(|n| HEAP_HEIGHT / n).collect(),
            // 6, 9 and 12 particles across the 6 mm blocks, 20, 30 and 40 along them.
            Case::TwoDensityContact => vec![0.001, 0.02 / 30.0, 0.0005],
            // 10, 15 and 20 particles across the 5 mm layer.
            Case::Incline => [10.0, 15.0, 20.0].iter().map(|n| INCLINE_DEPTH / n).collect(),
            Case::TwoLayerRest => vec![0.004, 0.003333, 0.002857],
            // 6, 9 and 12 layers.
            Case::NusseltFilm => [6.0, 9.0, 12.0].iter().map(|n| FILM_DEPTH / n).collect(),
            // 14, 19 and 24 particles across R0.
            Case::HuppertCurrent => [14.0, 19.0, HUPPERT_FINEST_ACROSS].iter().map(|n| HUPPERT_RADIUS / n).collect(),
            Case::DiffusionRate => vec![1e-4 / 16.0, 1e-4 / 24.0, 1e-4 / 32.0],
            Case::Momentum | Case::AngularMomentum | Case::RigidRotation => vec![0.006, 0.005, 0.004],
            // 6, 8 and 10 particles along the 6 mm cubes.
            Case::ContactMomentum => [6.0, 8.0, 10.0].iter().map(|n| CONTACT_BLOCK_SIDE / n).collect(),
            Case::Galilean => vec![0.008, 0.00667, 0.005],
        }
    }

    /// The solver variants that apply, each a series. DFSPH and implicit heat are added here
    /// when the solver has them.
    pub fn variants(self) -> Vec<Variant> {
        match self {
            Case::H1Slab | Case::H2Cube | Case::H2Sphere | Case::H3Pulse | Case::H4Equal | Case::H4Unequal | Case::H5MaxPrinciple | Case::HeatConservation => {
                vec![Variant::HEAT_EXPLICIT, Variant::HEAT_EXPLICIT_MOVING, Variant::HEAT_IMPLICIT, Variant::HEAT_IMPLICIT_LONG]
            }
            Case::V2Rheometer => vec![Variant::NONE],
            Case::V1Poiseuille | Case::V2Couette => vec![Variant::DFSPH_EXPLICIT, Variant::DFSPH_IMPLICIT, Variant::DFSPH_EXPLICIT_WEILER],
            Case::V4Bingham => vec![Variant::DFSPH_IMPLICIT, Variant::WCSPH_IMPLICIT, Variant::DFSPH_IMPLICIT_WEILER],
            Case::V2GnfCouette => vec![Variant::DFSPH_IMPLICIT],
            Case::DiffusionRate => vec![Variant::NONE],
            Case::V10Rest | Case::TwoLayerRest | Case::Momentum | Case::Galilean => {
                vec![Variant::WCSPH_EXPLICIT, Variant::WCSPH_IMPLICIT, Variant::DFSPH_EXPLICIT, Variant::DFSPH_IMPLICIT]
            }
            Case::AngularMomentum => {
                vec![Variant::WCSPH_EXPLICIT, Variant::WCSPH_IMPLICIT, Variant::DFSPH_EXPLICIT, Variant::DFSPH_IMPLICIT, Variant::DFSPH_EXPLICIT_WEILER]
            }
            Case::RigidRotation => vec![Variant::WCSPH_IMPLICIT, Variant::DFSPH_IMPLICIT],
            Case::HeapAtRest | Case::HeapSlump | Case::ContactMomentum => vec![Variant::DFSPH_IMPLICIT, Variant::WCSPH_IMPLICIT],
            // WCSPH's incline (the same numbers at 10 across, 8 times the wall time) is in the tests.
            Case::Incline => vec![Variant::DFSPH_IMPLICIT],
            // WCSPH's current is the suite's slowest row: 441 s at 14 across with nothing beside
            // it (33,634 steps against DFSPH's 1,725) and 3,554 s at 24 (58,093 steps).
            Case::HuppertCurrent => vec![Variant::DFSPH_IMPLICIT, Variant::WCSPH_IMPLICIT],
            Case::NusseltFilm => vec![Variant::DFSPH_IMPLICIT, Variant::WCSPH_IMPLICIT],
            Case::TwoDensityContact => vec![Variant::DFSPH_IMPLICIT, Variant::WCSPH_IMPLICIT],
        }
    }

    /// The bound on E2 at every resolution, and why (also the tests' tolerance); `huppert-current`
    /// scales it with the spacing below its finest resolution ([`huppert_bound`]).
    pub fn bound(self) -> (f64, &'static str) {
        match self {
            Case::H1Slab => (0.12, "the held wall layers (REFERENCES.md's set-up) act from the first wall layer, half a spacing outside the face: first order, measured E2 0.110 at 10 and 0.052 at 20 particles across (worst at Fo 0.01)"),
            Case::H2Cube => (0.012, "the collider wall with the mirrored wall temperature: second order, measured E2 6.5e-3, 3.3e-3, 1.5e-3 at 9, 13, 19 particles per side"),
            Case::H2Sphere => (0.05, "the lattice shell approximates the sphere to within a spacing, so the error depends on how the lattice meets the sphere and is not monotonic: measured E2 0.018, 0.046, 0.024 at R = 6, 9, 13 spacings"),
            Case::H3Pulse => (1e-3, "second order with the pair Laplacian normalised on the rest lattice: measured E2 6.4e-4, 5.0e-4, 3.2e-4 at σ0 = 1.75, 2.1, 2.6 spacings"),
            Case::H4Equal | Case::H4Unequal => (0.02, "measured E2 0.018, 0.011, 0.0096 (equal) and 0.013, 0.008, 0.007 (unequal) at 2, 1.25, 1 mm: about first order, from the contact face between two lattices; 3 particles across the blocks at the coarsest"),
            Case::H5MaxPrinciple => (1e-12, "round-off: the explicit step keeps dt Σ w ≤ 1"),
            Case::V1Poiseuille => (0.15, "held walls at rest act from the first wall layer, half a spacing outside the plate (first order), compared from t = 0.0225 s when u is 18 % of u_max"),
            Case::V2Couette => (0.15, "as V1: held walls, first order"),
            Case::V2GnfCouette => (0.1, "held walls act from about half a spacing outside the plates, so the shear on the plate reads low by up to dx/L (measured 8.6 % and 6.9 % at 10 and 15 particles across, J = 10: first order), 6.4 % at 20 across at every J (that spacing lost its profile under DFSPH while the viscous solve met the last step's pressure, withdrawn after it)"),
            Case::V4Bingham => (0.35, "first order: the held walls act from half a spacing outside the plates, and the strain rate is smoothed over a support radius at the plug edge, so at 10 particles across (2.5 spacings in each yielded layer) the plug runs slow: measured E2 0.29–0.30 at J ≥ 100 with DFSPH and WCSPH alike (centre line 0.71–0.73 of the plug speed), 0.15 and 0.10 at 15 and 20 across; the regularised GNF profile also differs from Bingham by O(1/J) near the plug edge"),
            Case::DiffusionRate => (0.03, "second order in k·dx: at 16 spacings per wavelength a consistent three-point difference gives 4 sin²(k dx/2)/(k dx)² = 0.987 (heat measured 0.987), and the strain operator's rotation term, from the corrected gradient, lags its Laplacian part (measured 1.025, 1.012, 1.006 at 16, 24, 32 spacings)"),
            Case::V2Rheometer => (1e-3, "the corrected gradient is exact for a linear field; f32 positions and velocities"),
            Case::V10Rest => (0.1, "both solvers' walls carry the pressure extrapolated from the fluid (Adami et al. 2012, sim::pressure::boundary_pressure; DFSPH's constant-density solve pushes with it, dfsph::WallPush): bottom layer 0.99–1.00 ρ g H (WCSPH) and 1.00–1.02 (DFSPH), interior gradient 5.1–5.6 % (WCSPH) and 4.4–4.9 % (DFSPH) steep at the three spacings, not traced further (the density summation and the extrapolation are one-sided within the floor's reach). With Akinci's term alone the bottom layer held the column at 1.83–1.87 ρ g H and the gradient read 19–31 % steep"),
            Case::HeapAtRest => (0.1, "the GNF plateau creeps at γ̇ = τ/η0 = 1e-6·ρ g H/Pa·s: a few µm over the interval, 1e-3 of a spacing; the bound is the issue's at-rest criterion"),
            Case::HeapSlump => (0.05, "5 % of H: the slump of the regularised model with the discrete free surface and the ground friction against the ideal Bingham slump of Pashias et al. 1996 (s' = 0.472 at τ' = τ0/(ρ g H) = 0.102); the \"rest\" series' bound is 0.1 spacing"),
            Case::Incline => (0.2, "as V4, first order: the held plane acts from half a spacing below the bed and the strain rate is smoothed at the plug edge (measured E2 0.13 at 10 particles across with DFSPH and with WCSPH, 0.06–0.08 finer); the still series' bound is 0.1 spacing"),
            Case::NusseltFilm => (0.1, "nominal: reported, not asserted, until the collider's drag is consistent with the operator. What it measures is the collider's no-slip drag as the default strain operator sees it. Its boundary pairs drag on the particle's whole velocity, mirrored (sim::no_slip), where its fluid pairs act on the velocity less the pair's rotation: in a shear that is the strain part only, so the ground carries about twice the wall stress, and the film flows as if its no-slip plane sat about half a spacing up (0.794, 0.846 and 0.870 of Nusselt's flux at 6, 9 and 12 layers with DFSPH, 0.803, 0.852 and 0.878 with WCSPH; giving the boundary pair the rotation of the flow's continuation through the wall, ½ n × vᵢ/d_i, brought DFSPH to 0.912 and 0.929 at 6 and 12 layers in a trial outside the suite). With Akinci's wall term alone a spreading current's bottom layer was driven harder than hydrostatics says (449 Pa against about 300 in that current at 8 across, WCSPH), which this drag offset in huppert-current: fixing the drag alone spread that current at 1.79 of Huppert's rate at 8 across then; both solvers' walls now carry the extrapolated pressure, and the drag fix has not been retried since"),
            Case::HuppertCurrent => (0.1, "issue 11's bound at 24 particles across, first order in the spacing below it (0.1 × 24/n at n across: 0.171 at 14, 0.126 at 19; cases::huppert_bound). The front is the r_N that Huppert's profile has for the particles' radial second moment, which every particle enters: the outermost particle's front reads when the nose rolls (the no-slip ground holds the bottom layer and the fluid above runs up to 2.8 spacings ahead of it, then lands), and r_N⁸'s slope multiplies a sub-spacing offset δ of it by 8δ/r_N (11 % for half a spacing at 14 across). So it read 1.027, 0.995 and 1.075 at 14, 19 and 24 across with DFSPH and 1.135, 1.162 and 1.311 with WCSPH, whose second moment reads 0.909, 0.981 and 1.041, where the two solvers' second-moment fronts differ by at most 0.39 mm (0.34 %) at any frame from 2 s (README: what huppert-current's front reads). The lubrication equation from the same cylinder gives the second moment Huppert's slope within 1 % over the window (exact::huppert_lubrication_fronts). The ground's boundary layer drags with Morris et al.'s no-slip mirror pair by pair (sim::no_slip: 1 + d_b/d_i with each particle's own height d_i); the walls carry the extrapolated pressure in both solvers (dfsph::WallPush)"),
            Case::TwoDensityContact => (0.1, "the issue's contact criterion: the number-density form (Solenthaler & Pajarola 2008) sees no interface pressure where the mass-weighted sum pushed the blocks apart (before it, at 1 mm, the gap grew by 7.5 mm in 1 s with DFSPH)"),
            Case::TwoLayerRest => (0.15, "V10's error in each layer (measured 0.058–0.068 with DFSPH and 0.063–0.079 with WCSPH; 0.19–0.36 with Akinci's term alone). WCSPH's column rings: its particles keep their start lattice and the acoustic modes are not damped at ν = 5e-5 m²/s, so a single step's gradient swings by ±0.4 about its time mean (the swing metric, 0.20–0.34, is what one snapshot reads on average). What the case checks first is the interface: each layer's own ρ g to that accuracy, no particle more than half a spacing across the interface, and rest"),
            Case::Momentum => (1e-5, "f32 round-off, as tests/conservation.rs"),
            Case::ContactMomentum => (1e-5, "f32 round-off, as the momentum case (the rigid-fluid series read 0.33 while the implicit viscosity solve gave the body no reaction to the fluid it drags)"),
            Case::AngularMomentum => (1e-4, "f32 positions and a CG tolerance of 1e-6, as tests/conservation.rs"),
            Case::RigidRotation => (1e-3, "centrifugal expansion at Mach ω R / c ≈ 0.015 and f32 round-off"),
            Case::Galilean => (1e-3, "f32 relative positions feed the stiff equation of state, as tests/conservation.rs"),
            Case::HeatConservation => (1e-12, "f64 round-off of the antisymmetric pair flux"),
        }
    }

    /// The bound that applies to `variant`'s series: the case's bound, except for the implicit
    /// heat series at a fixed long step on cases with discretisation error, which are a
    /// time-step study (backward Euler's first-order time error on top of the spatial error):
    /// reported, not asserted (infinite bound); so are the flow cases on the Weiler operator,
    /// kept as a comparison with the default (its lattice anisotropy is a property of the
    /// method), and the Nusselt film, which measures a known defect of the default operator at
    /// the colliders (its bound note). Their exactness checks (maximum principle, conservation)
    /// keep the bound.
    pub fn bound_for(self, variant: Variant) -> f64 {
        let comparison = variant.heat_step.is_some() || variant.operator == Some(ViscousOperator::Weiler) || self == Case::NusseltFilm;
        if comparison && !self.is_exactness_check() { f64::INFINITY } else { self.bound().0 }
    }

    /// Runs the case for `variant` at resolution `level` (an index into [`Case::spacings`]).
    pub fn run(self, variant: Variant, level: usize) -> Result<Vec<CaseResult>, ValidateError> {
        let spacing = self.spacings()[level];
        match self {
            Case::H1Slab => h1_slab(self, variant, level, spacing).map(|r| vec![r]),
            Case::H2Cube => h2_cube(self, variant, level, spacing).map(|r| vec![r]),
            Case::H2Sphere => h2_sphere(self, variant, level, spacing).map(|r| vec![r]),
            Case::H3Pulse => h3_pulse(self, variant, level, spacing).map(|r| vec![r]),
            Case::H4Equal => h4_contact(self, variant, level, spacing, false).map(|r| vec![r]),
            Case::H4Unequal => h4_contact(self, variant, level, spacing, true).map(|r| vec![r]),
            Case::H5MaxPrinciple => h5_max_principle(self, variant, level, spacing).map(|r| vec![r]),
            Case::V2Rheometer => v2_rheometer(self, variant, level, spacing),
            Case::V1Poiseuille => channel_startup(self, variant, level, spacing, false).map(|r| vec![r]),
            Case::V2Couette => channel_startup(self, variant, level, spacing, true).map(|r| vec![r]),
            Case::V2GnfCouette => v2_gnf_couette(self, variant, level, spacing),
            Case::V4Bingham => v4_bingham(self, variant, level, spacing),
            Case::DiffusionRate => diffusion_rate(self, variant, level, spacing),
            Case::V10Rest => v10_rest(self, variant, level, spacing).map(|r| vec![r]),
            Case::HeapAtRest => heap_at_rest(self, variant, level, spacing).map(|r| vec![r]),
            Case::HeapSlump => heap_slump(self, variant, level, spacing),
            Case::Incline => incline(self, variant, level, spacing),
            Case::NusseltFilm => nusselt_film(self, variant, level, spacing).map(|r| vec![r]),
            Case::HuppertCurrent => huppert_current(self, variant, level, spacing).map(|r| vec![r]),
            Case::TwoDensityContact => two_density_contact(self, variant, level, spacing).map(|r| vec![r]),
            Case::TwoLayerRest => two_layer_rest(self, variant, level, spacing).map(|r| vec![r]),
            Case::Momentum => momentum(self, variant, level, spacing).map(|r| vec![r]),
            Case::ContactMomentum => contact_momentum(self, variant, level, spacing),
            Case::AngularMomentum => angular_momentum(self, variant, level, spacing).map(|r| vec![r]),
            Case::RigidRotation => rigid_rotation(self, variant, level, spacing).map(|r| vec![r]),
            Case::Galilean => galilean(self, variant, level, spacing).map(|r| vec![r]),
            Case::HeatConservation => heat_conservation(self, variant, level, spacing).map(|r| vec![r]),
        }
    }
}

/// The families of reference cases: one panel each in the validation plot, in [`Family::ALL`]'s order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Family {
    /// H1–H4: conduction against the exact solutions.
    HeatConduction,
    /// V1, V2 Couette and the rate of the diffusion operators: Newtonian viscosity (and heat).
    NewtonianFlow,
    /// V2 GNF Couette, V4 Bingham and the incline: the GNF rheology in flow.
    NonNewtonianFlow,
    /// V10, the yield-stress heaps and the two-material cases: settling, rest and contact.
    RestAndContact,
    /// Linear momentum (alone and through contact), angular momentum, rigid rotation and Galilean
    /// invariance (round-off).
    Conservation,
    /// H5, heat conservation and the V2 rheometer: heat and rheology exact to round-off.
    HeatAndRheologyExactness,
}

impl Family {
    /// Every family, in panel order.
    pub const ALL: [Family; 6] = [
        Family::HeatConduction,
        Family::NewtonianFlow,
        Family::NonNewtonianFlow,
        Family::RestAndContact,
        Family::Conservation,
        Family::HeatAndRheologyExactness,
    ];

    /// The panel's title.
    pub fn title(self) -> &'static str {
        match self {
            Family::HeatConduction => "Heat conduction (H1–H4)",
            Family::NewtonianFlow => "Newtonian flow (V1, V2 Couette, Huppert) and diffusion rate",
            Family::NonNewtonianFlow => "Non-Newtonian flow (V2 GNF Couette, V4 Bingham, incline)",
            Family::RestAndContact => "At rest, yield stress and contact (V10, heaps, two materials)",
            Family::Conservation => "Momentum (alone and through contact), energy and Galilean invariance (round-off)",
            Family::HeatAndRheologyExactness => "Maximum principle, heat conservation and rheometer (round-off)",
        }
    }
}

const CUBE_SIDE: f64 = 0.02;
const SPHERE_RADIUS: f64 = 0.01;
const PULSE_HALF_WIDTH: f64 = 0.03;
const HOT: f64 = 80.0;
const COLD: f64 = 20.0;

/// A heat-only scene: particles frozen, insulated free surfaces, the test material as `a` and a
/// second material `b` of conductivity `conductivity_b`.
fn frozen_heat_scene(case: &'static str, spacing: f64, frame_interval: f64, frames: u32, conductivity_b: f64, body: &str) -> Result<Scene, ValidateError> {
    parse_scene(
        case,
        &format!(
            r#"
[scene]
particle_spacing = {spacing}
fps = {fps}
frames = {frames}
[solver]
motion = false
max_dt = 1.0e4
heat = "explicit"
[thermal]
ambient = {COLD}
surface_transfer = 0.0
[[material]]
name = "a"
density = 900.0
conductivity = 0.25
specific_heat = 2500.0
latent_heat = 0.0
[[material]]
name = "b"
density = 900.0
conductivity = {conductivity_b}
specific_heat = 2500.0
latent_heat = 0.0
{body}
"#,
            fps = 1.0 / frame_interval
        ),
    )
}

/// Time on the thermal clock (simulated time × thermal.time_scale), s.
fn thermal_time(sim: &Simulation) -> f64 {
    sim.clock().time * sim.settings().heat.as_ref().map_or(1.0, |heat| heat.time_scale)
}

fn point(p: Vec3) -> [f64; 3] {
    [f64::from(p.x), f64::from(p.y), f64::from(p.z)]
}

/// The particle nearest to `target`.
fn nearest(sim: &Simulation, target: Vec3) -> usize {
    let p = sim.particles();
    (0..p.len()).min_by(|&a, &b| (p.position[a] - target).length().total_cmp(&(p.position[b] - target).length())).unwrap_or(0)
}

fn h1_slab(case: Case, variant: Variant, level: usize, spacing: f64) -> Result<CaseResult, ValidateError> {
    let (length, left, right, initial) = (0.02f64, HOT, COLD, COLD);
    let wall = 3.0 * spacing;
    let width = 6.0 * spacing;
    let frame_fourier = 0.01;
    let body = format!(
        r#"
[domain]
min = [{lo}, 0.0, 0.0]
max = [{hi}, {width}, {width}]
periodic = ["Y", "Z"]
[[object]]
name = "slab"
material = "a"
primitive = {{ box = {{ min = [{lo}, 0.0, 0.0], max = [{hi}, {width}, {width}] }} }}
temperature = {{ uniform = {initial} }}
"#,
        lo = -wall,
        hi = length + wall
    );
    // Frames every Fo 0.01 up to 0.2, then one more frame to Fo 1.5 for the steady state.
    let interval = frame_fourier * length * length / TEST_DIFFUSIVITY;
    let scene = frozen_heat_scene(case.name(), spacing, interval, 101, 0.25, &body)?;
    let mut run = Runner::new(case.name(), scene, variant)?;
    let wall_temperature: Vec<Option<f64>> = run
        .sim
        .particles()
        .position
        .iter()
        .map(|x| if f64::from(x.x) < 0.0 { Some(left) } else if f64::from(x.x) > length { Some(right) } else { None })
        .collect();
    let mut hold = |sim: &mut Simulation| -> Result<(), SimError> {
        let p = sim.particles_mut();
        for i in 0..p.len() {
            if let Some(t) = wall_temperature[p.id[i] as usize] {
                p.temperature[i] = t;
            }
        }
        Ok(())
    };
    hold(&mut run.sim).map_err(|error| ValidateError::Sim { case: case.name(), error })?;
    let compare = |sim: &Simulation, fourier: f64| {
        let p = sim.particles();
        let free = (0..p.len()).filter(|&i| wall_temperature[p.id[i] as usize].is_none());
        ErrorNorms::of(free.map(|i| {
            let x = f64::from(p.position[i].x);
            (p.temperature[i] - right, exact::slab_temperature(x, length, fourier, initial, left, right) - right)
        }))
    };
    let mut error = ErrorNorms::default();
    let mut metrics = Vec::new();
    for frame in 1..=20u32 {
        run.frame_with(&mut hold)?;
        let fourier = f64::from(frame) * frame_fourier;
        if [1u32, 5, 10, 20].contains(&frame) {
            let norms = compare(&run.sim, fourier);
            metrics.push(Metric::measured(format!("E2 at Fo {fourier:.2}"), norms.e2));
            error = error.max(norms);
        }
    }
    // The steady state at Fo 1 (transient below 5e-5 of the step): the walls' error alone, a metric
    // beside E2.
    while !run.sim.finished() {
        run.frame_with(&mut hold)?;
    }
    let steady = compare(&run.sim, 1.0);
    metrics.push(Metric::against(format!("steady-state E2 at Fo {:.2}", thermal_time(&run.sim) * TEST_DIFFUSIVITY / (length * length)), steady.e2, 0.0));
    Ok(run.result(variant.label(), level, spacing, error, case.bound_for(variant), metrics))
}

fn h2_cube(case: Case, variant: Variant, level: usize, spacing: f64) -> Result<CaseResult, ValidateError> {
    let side = CUBE_SIDE;
    let frame_fourier = 0.01;
    let body = format!(
        r#"
[[object]]
name = "cube"
material = "a"
primitive = {{ box = {{ min = [0.0, 0.0, 0.0], max = [{side}, {side}, {side}] }} }}
temperature = {{ uniform = {HOT} }}
[[collider]]
box = {{ min = [0.0, 0.0, 0.0], max = [{side}, {side}, {side}], inside = true }}
temperature = {COLD}
"#
    );
    let interval = frame_fourier * side * side / TEST_DIFFUSIVITY;
    let scene = frozen_heat_scene(case.name(), spacing, interval, 11, 0.25, &body)?;
    let mut run = Runner::new(case.name(), scene, variant)?;
    let centre = nearest(&run.sim, Vec3::splat(0.5 * side as f32));
    let mut error = ErrorNorms::default();
    let mut metrics = Vec::new();
    for frame in 2..=11u32 {
        run.frame()?;
        let fourier = f64::from(frame - 1) * frame_fourier;
        if ![2u32, 5, 10].contains(&(frame - 1)) {
            continue;
        }
        let p = run.sim.particles();
        let theta = |i: usize| (p.temperature[i] - COLD) / (HOT - COLD);
        error = error.max(ErrorNorms::of((0..p.len()).map(|i| (theta(i), exact::cube_theta(point(p.position[i]), side, fourier)))));
        metrics.push(Metric::against(format!("centre θ at Fo {fourier:.2}"), theta(centre), exact::cube_theta(point(p.position[centre]), side, fourier)));
    }
    Ok(run.result(variant.label(), level, spacing, error, case.bound_for(variant), metrics))
}

fn h2_sphere(case: Case, variant: Variant, level: usize, spacing: f64) -> Result<CaseResult, ValidateError> {
    let radius = SPHERE_RADIUS;
    // Lattice points at integer multiples of the spacing (outer radius (m + 2.5) spacings): the
    // shell r ≥ R is two support radii thick and held at T_w after every step.
    let outer = radius + 2.5 * spacing;
    let frame_fourier = 0.05;
    let body = format!(
        r#"
[[object]]
name = "ball"
material = "a"
primitive = {{ sphere = {{ center = [0.0, 0.0, 0.0], radius = {outer} }} }}
temperature = {{ uniform = {HOT} }}
"#
    );
    let interval = frame_fourier * radius * radius / TEST_DIFFUSIVITY;
    let scene = frozen_heat_scene(case.name(), spacing, interval, 5, 0.25, &body)?;
    let mut run = Runner::new(case.name(), scene, variant)?;
    // Particles held at T_w are the Dirichlet boundary themselves, so the shell starts half a
    // spacing inside R: its first layer then straddles R (a shell starting at R would put the
    // effective surface about half a spacing outside, measured: centre 12 % too hot at Fo 0.1).
    let shell_from = (radius - 0.5 * spacing) as f32;
    let in_shell: Vec<bool> = run.sim.particles().position.iter().map(|x| x.length() >= shell_from).collect();
    let mut hold = |sim: &mut Simulation| -> Result<(), SimError> {
        // Particles may be reordered between steps only with motion on; they are frozen here, but
        // match by id to stay correct regardless.
        let p = sim.particles_mut();
        for i in 0..p.len() {
            if in_shell[p.id[i] as usize] {
                p.temperature[i] = COLD;
            }
        }
        Ok(())
    };
    hold(&mut run.sim).map_err(|error| ValidateError::Sim { case: case.name(), error })?;
    let centre = nearest(&run.sim, Vec3::ZERO);
    let mut error = ErrorNorms::default();
    let mut metrics = Vec::new();
    for frame in 2..=5u32 {
        run.frame_with(&mut hold)?;
        let fourier = f64::from(frame - 1) * frame_fourier;
        if frame == 4 {
            continue;
        }
        let p = run.sim.particles();
        let theta = |i: usize| (p.temperature[i] - COLD) / (HOT - COLD);
        let interior = (0..p.len()).filter(|&i| !in_shell[p.id[i] as usize]);
        error = error.max(ErrorNorms::of(interior.map(|i| (theta(i), exact::sphere_theta(f64::from(p.position[i].length()) / radius, fourier)))));
        metrics.push(Metric::against(format!("centre θ at Fo {fourier:.2}"), theta(centre), exact::sphere_theta(0.0, fourier)));
    }
    Ok(run.result(variant.label(), level, spacing, error, case.bound_for(variant), metrics))
}

/// Sets the H3 initial pulse; returns Σ m T (∝ the heat content, c_p uniform).
fn set_pulse(sim: &mut Simulation, sigma0: f64, amplitude: f64) -> f64 {
    let p = sim.particles_mut();
    for i in 0..p.len() {
        p.temperature[i] = exact::gaussian_pulse(f64::from(p.position[i].length_squared()), 0.0, TEST_DIFFUSIVITY, sigma0, amplitude, COLD);
    }
    heat_content(sim)
}

/// Σ m T (the heat content over c_p, which all test materials share).
fn heat_content(sim: &Simulation) -> f64 {
    let p = sim.particles();
    (0..p.len()).map(|i| f64::from(p.mass[i]) * p.temperature[i]).sum()
}

fn h3_pulse(case: Case, variant: Variant, level: usize, spacing: f64) -> Result<CaseResult, ValidateError> {
    let half = PULSE_HALF_WIDTH;
    let (sigma0, amplitude, duration) = (0.005, 60.0, 112.0);
    let body = format!(
        "[[object]]\nname = \"box\"\nmaterial = \"a\"\nprimitive = {{ box = {{ min = [{m}, {m}, {m}], max = [{half}, {half}, {half}] }} }}",
        m = -half
    );
    let scene = frozen_heat_scene(case.name(), spacing, duration, 2, 0.25, &body)?;
    let mut run = Runner::new(case.name(), scene, variant)?;
    let before = set_pulse(&mut run.sim, sigma0, amplitude);
    run.frame()?;
    let t = thermal_time(&run.sim);
    let p = run.sim.particles();
    let rise = |i: usize| p.temperature[i] - COLD;
    let exact_rise = |i: usize| exact::gaussian_pulse(f64::from(p.position[i].length_squared()), t, TEST_DIFFUSIVITY, sigma0, amplitude, COLD) - COLD;
    let error = ErrorNorms::of((0..p.len()).map(|i| (rise(i), exact_rise(i))));
    let centre = nearest(&run.sim, Vec3::ZERO);
    let drift = (heat_content(&run.sim) - before).abs() / before;
    let metrics = vec![
        Metric::against("peak ratio (T − T∞)/ΔT", rise(centre) / amplitude, exact_rise(centre) / amplitude),
        Metric::against("relative drift of Σ m c T", drift, 0.0),
    ];
    Ok(run.result(variant.label(), level, spacing, error, case.bound_for(variant), metrics))
}

const CONTACT_WIDTH: f64 = 0.006;

fn contact_scene(case: Case, spacing: f64, duration: f64, frames: u32, unequal: bool) -> Result<(Scene, HalfSpace, HalfSpace), ValidateError> {
    let wax = |temperature, conductivity| HalfSpace { temperature, conductivity, density: 900.0, specific_heat: 2500.0 };
    let (left, right, right_length) = if unequal { (wax(HOT, 0.25), wax(COLD, 1.0), 0.03) } else { (wax(HOT, 0.25), wax(COLD, 0.25), 0.02) };
    let w = CONTACT_WIDTH;
    let body = format!(
        r#"
[[object]]
name = "hot"
material = "a"
primitive = {{ box = {{ min = [-0.02, 0.0, 0.0], max = [0.0, {w}, {w}] }} }}
temperature = {{ uniform = {HOT} }}
[[object]]
name = "cold"
material = "b"
primitive = {{ box = {{ min = [0.0, 0.0, 0.0], max = [{right_length}, {w}, {w}] }} }}
temperature = {{ uniform = {COLD} }}
"#
    );
    let scene = frozen_heat_scene(case.name(), spacing, duration / f64::from(frames - 1), frames, right.conductivity, &body)?;
    Ok((scene, left, right))
}

fn h4_contact(case: Case, variant: Variant, level: usize, spacing: f64, unequal: bool) -> Result<CaseResult, ValidateError> {
    let (scene, left, right) = contact_scene(case, spacing, 60.0, 2, unequal)?;
    let mut run = Runner::new(case.name(), scene, variant)?;
    run.frame()?;
    let t = thermal_time(&run.sim);
    let interface = exact::contact_interface(left, right);
    let p = run.sim.particles();
    let x = |i: usize| f64::from(p.position[i].x);
    let error = ErrorNorms::of((0..p.len()).map(|i| (p.temperature[i] - interface, exact::contact_temperature(x(i), t, left, right) - interface)));
    // The two layers at ±spacing/2 around the interface.
    let layers: Vec<usize> = (0..p.len()).filter(|&i| x(i).abs() < 0.75 * spacing).collect();
    let measured = layers.iter().map(|&i| p.temperature[i]).sum::<f64>() / layers.len().max(1) as f64;
    let expected = layers.iter().map(|&i| exact::contact_temperature(x(i), t, left, right)).sum::<f64>() / layers.len().max(1) as f64;
    let metrics = vec![Metric::against("mean of the two interface layers, °C", measured, expected), Metric::against("T_i, °C", interface, interface)];
    Ok(run.result(variant.label(), level, spacing, error, case.bound_for(variant), metrics))
}

fn h5_max_principle(case: Case, variant: Variant, level: usize, spacing: f64) -> Result<CaseResult, ValidateError> {
    let (scene, _, _) = contact_scene(case, spacing, 60.0, 4, true)?;
    let mut run = Runner::new(case.name(), scene, variant)?;
    let worst = std::sync::Mutex::new(0.0f64);
    let mut check = |sim: &mut Simulation| -> Result<(), SimError> {
        let excursion = sim.particles().temperature.iter().map(|&t| (t - HOT).max(COLD - t).max(0.0)).fold(0.0, f64::max);
        let mut w = worst.lock().expect("not poisoned");
        *w = w.max(excursion);
        Ok(())
    };
    for _ in 0..3 {
        run.frame_with(&mut check)?;
    }
    let excursion = *worst.lock().expect("not poisoned") / (HOT - COLD);
    let metrics = vec![Metric::measured("steps checked", run.substeps as f64)];
    Ok(run.result(variant.label(), level, spacing, ErrorNorms::scalar(excursion), case.bound_for(variant), metrics))
}

fn heat_conservation(case: Case, variant: Variant, level: usize, spacing: f64) -> Result<CaseResult, ValidateError> {
    let (scene, _, _) = contact_scene(case, spacing, 60.0, 2, false)?;
    let mut run = Runner::new(case.name(), scene, variant)?;
    let before = heat_content(&run.sim);
    run.frame()?;
    let drift = (heat_content(&run.sim) - before).abs() / before;
    let residual = run.sim.frame_stats().energy_balance_residual;
    let metrics = vec![Metric::against("energy-balance residual, J", residual, 0.0)];
    Ok(run.result(variant.label(), level, spacing, ErrorNorms::scalar(drift), case.bound_for(variant), metrics))
}

/// The rheometer's jump numbers and strain rates.
const RHEOMETER_JUMPS: [f64; 4] = [0.0, 10.0, 1e3, 1e6];
const RHEOMETER_RATES: [f64; 7] = [1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0, 1e3];

fn v2_rheometer(case: Case, variant: Variant, level: usize, spacing: f64) -> Result<Vec<CaseResult>, ValidateError> {
    let side = 0.024;
    let (yield_stress, consistency) = (100.0, 0.5);
    let mut results = Vec::new();
    for jump in RHEOMETER_JUMPS {
        let text = format!(
            r#"
[scene]
particle_spacing = {spacing}
gravity = [0.0, 0.0, 0.0]
frames = 2
[solver]
motion = false
[[material]]
name = "gnf"
density = 900.0
yield_stress = {yield_stress}
consistency = {consistency}
power_index = 1.0
jump_solid = {jump}
jump_liquid = {jump}
[[object]]
name = "block"
material = "gnf"
primitive = {{ box = {{ min = [0.0, 0.0, 0.0], max = [{side}, {side}, {side}] }} }}
"#
        );
        let mut run = Runner::new(case.name(), parse_scene(case.name(), &text)?, variant)?;
        // Interior: a full support radius (2 spacings) from every face.
        let margin = 2.0 * spacing as f32 + 1e-6;
        let interior: Vec<usize> = (0..run.sim.particles().len())
            .filter(|&i| {
                let x = run.sim.particles().position[i];
                x.min_element() > margin && x.max_element() < side as f32 - margin
            })
            .collect();
        let mut error = ErrorNorms::default();
        let mut metrics = Vec::new();
        for rate in RHEOMETER_RATES {
            let p = run.sim.particles_mut();
            for i in 0..p.len() {
                p.velocity[i] = Vec3::new((rate * (f64::from(p.position[i].y) - 0.5 * side)) as f32, 0.0, 0.0);
            }
            run.step(1e-3)?;
            let reference = exact::gnf_stress(rate, yield_stress, consistency, 1.0, jump);
            let eta = run.sim.viscosity();
            // Relative stress error per particle (the flow curve spans nine decades).
            let norms = ErrorNorms::of(interior.iter().map(|&i| (f64::from(eta[i]) * rate / reference, 1.0)));
            error = error.max(norms);
            if rate == 1e-3 || rate == 1.0 || rate == 1e3 {
                let mean = interior.iter().map(|&i| f64::from(eta[i]) * rate).sum::<f64>() / interior.len().max(1) as f64;
                metrics.push(Metric::against(format!("τ at γ̇ = {rate:e} 1/s, Pa"), mean, reference));
            }
        }
        let series = format!("{} J={jump:e}", variant.label());
        results.push(run.result(series, level, spacing, error, case.bound_for(variant), metrics));
    }
    Ok(results)
}

/// The jump numbers and plate shear rates of the GNF Couette case.
const COUETTE_JUMPS: [f64; 3] = [10.0, 1e3, 1e6];
const COUETTE_RATES: [f64; 4] = [1e-3, 1e-1, 10.0, 1e3];

/// V2 with the moving plate, one series per J, one metric per shear rate.
fn v2_gnf_couette(case: Case, variant: Variant, level: usize, spacing: f64) -> Result<Vec<CaseResult>, ValidateError> {
    let (gap, density, yield_stress, consistency) = (1e-3f64, 900.0f64, 100.0f64, 0.5f64);
    let mut results = Vec::new();
    for jump in COUETTE_JUMPS {
        let material = format!("density = {density}\nyield_stress = {yield_stress}\nconsistency = {consistency}\npower_index = 1.0\njump_solid = {jump}\njump_liquid = {jump}");
        let mut error = ErrorNorms::default();
        let mut metrics = Vec::new();
        let (mut substeps, mut cg_iterations, mut wall_seconds) = (0, 0, 0.0);
        let mut last = None;
        for rate in COUETTE_RATES {
            let reference = exact::gnf_stress(rate, yield_stress, consistency, 1.0, jump);
            // Steady after several momentum-diffusion times L² ρ / η of the gap; the implicit
            // solve lags η, so each step is one fixed-point update of the nonlinear viscosity:
            // 200 frames, at least a step each.
            let diffusion_time = gap * gap * density * rate / reference;
            // At least 20 ms: a far shorter run would need steps so short that the pressure
            // solve's corrections, which scale as 1/dt, swamp the slow plate.
            let duration = (10.0 * diffusion_time).max(0.02);
            let frames = 200;
            let (mut run, wall, start) = channel(case, variant, Channel { spacing, gap, material: &material, gravity: [0.0; 3], free_surface: false, fps: f64::from(frames) / duration, frames })?;
            let plate_speed = (rate * gap) as f32;
            let mut hold = hold_walls(&wall, &start, plate_speed, (6.0 * spacing) as f32);
            hold(&mut run.sim).map_err(|error| ValidateError::Sim { case: case.name(), error })?;
            // Start at the steady state, v_x = γ̇ y: the run shows whether the discrete system
            // keeps it (a start from rest would take a fixed-point update of the lagged η per
            // step to reach it on the flow curve's yield plateau).
            {
                let p = run.sim.particles_mut();
                for i in 0..p.len() {
                    if wall[p.id[i] as usize].is_none() {
                        p.velocity[i] = Vec3::new((rate * f64::from(p.position[i].y)) as f32, 0.0, 0.0);
                    }
                }
            }
            while !run.sim.finished() {
                run.frame_with(&mut hold)?;
            }
            substeps += run.substeps;
            cg_iterations += run.cg_iterations;
            wall_seconds += run.wall_seconds;
            // Interior: a support radius (2 spacings) from each plate.
            let p = run.sim.particles();
            let interior: Vec<usize> = (0..p.len())
                .filter(|&i| wall[p.id[i] as usize].is_none() && f64::from(p.position[i].y) > 2.0 * spacing && f64::from(p.position[i].y) < gap - 2.0 * spacing)
                .collect();
            // The stress on the plate, as a rheometer reads it: the viscous drag of the fluid on
            // the top wall's particles (the pairs inside the wall cancel), over the plate's area.
            let viscous = run.sim.explicit_viscous_acceleration();
            let top = (0..p.len()).filter(|&i| wall[p.id[i] as usize].is_some_and(f32::is_nan));
            let drag: f64 = top.map(|i| f64::from(p.mass[i]) * f64::from(viscous[i].x)).sum();
            let stress = -drag / (6.0 * spacing).powi(2);
            error = error.max(ErrorNorms::scalar((stress / reference - 1.0).abs()));
            metrics.push(Metric::against(format!("plate τ / τ(V0/L) at γ̇ = {rate:e} 1/s"), stress / reference, 1.0));
            // The interior's mean η times the profile's slope: on the yield plateau, where the
            // flow curve is nearly flat, the profile need not be uniform shear.
            let eta = run.sim.viscosity();
            let slope = measured_rate(p, &interior);
            let interior_stress = interior.iter().map(|&i| f64::from(eta[i])).sum::<f64>() / interior.len().max(1) as f64 * slope;
            metrics.push(Metric::against(format!("interior mean η dv/dy / τ(V0/L) at γ̇ = {rate:e} 1/s"), interior_stress / reference, 1.0));
            metrics.push(Metric::against(format!("interior dv/dy / (V0/L) at γ̇ = {rate:e} 1/s"), slope / rate, 1.0));
            last = Some(run);
        }
        let run = last.expect("at least one shear rate");
        let mut result = run.result(format!("{} J={jump:e}", variant.label()), level, spacing, error, case.bound_for(variant), metrics);
        // The series' cost is that of all its shear rates.
        (result.substeps, result.cg_iterations, result.wall_seconds) = (substeps, cg_iterations, wall_seconds);
        results.push(result);
    }
    Ok(results)
}

/// The least-squares slope dv_x/dy over `particles`, 1/s.
fn measured_rate(p: &crate::sim::Particles, particles: &[usize]) -> f64 {
    let n = particles.len().max(1) as f64;
    let mean_y = particles.iter().map(|&i| f64::from(p.position[i].y)).sum::<f64>() / n;
    let mean_u = particles.iter().map(|&i| f64::from(p.velocity[i].x)).sum::<f64>() / n;
    let (mut covariance, mut variance) = (0.0, 0.0);
    for &i in particles {
        let dy = f64::from(p.position[i].y) - mean_y;
        covariance += dy * (f64::from(p.velocity[i].x) - mean_u);
        variance += dy * dy;
    }
    covariance / variance
}

fn v10_rest(case: Case, variant: Variant, level: usize, spacing: f64) -> Result<CaseResult, ValidateError> {
    let (height, g, density) = (0.04f64, 9.81f64, 1000.0f64);
    let text = format!(
        r#"
[scene]
particle_spacing = {spacing}
fps = 10
frames = 8
[[material]]
name = "water"
density = {density}
yield_stress = 0.0
consistency = 0.05
[[object]]
name = "column"
material = "water"
primitive = {{ box = {{ min = [0.0, 0.0, 0.0], max = [0.04, 0.04, {height}] }} }}
[[collider]]
box = {{ min = [0.0, 0.0, 0.0], max = [0.04, 0.04, 0.2] }}
friction = 1.0
"#
    );
    let mut run = Runner::new(case.name(), parse_scene(case.name(), &text)?, variant)?;
    let total_mass: f64 = run.sim.particles().mass.iter().map(|&m| f64::from(m)).sum();
    // Hydrostatics says dp/dz = −ρ g over the interior, 2.5 spacings from floor and surface.
    let [slope, bottom_pressure, swing] = run_to_end_with_time_mean(&mut run, |sim| {
        let p = sim.particles();
        let pressure = sim.pressure();
        let top = f64::from(p.position.iter().map(|x| x.z).fold(f32::MIN, f32::max)) + 0.5 * spacing;
        let slope = interior_pressure_slope(p, pressure, |_| true, (0.0, top), 2.5 * spacing) / (-density * g);
        let bottom: Vec<usize> = (0..p.len()).filter(|&i| f64::from(p.position[i].z) < spacing).collect();
        let bottom_pressure = bottom.iter().map(|&i| f64::from(pressure[i])).sum::<f64>() / bottom.len().max(1) as f64;
        [slope, bottom_pressure, (slope - 1.0).abs()]
    })?;
    let stats = run.sim.frame_stats().clone();
    let scale = density * g * height;
    let error = ErrorNorms::scalar((slope - 1.0).abs());
    let metrics = vec![
        Metric::against("dp/dz / (−ρ g)", slope, 1.0),
        Metric::against("time-mean |dp/dz / (−ρ g) − 1| of the steps", swing, 0.0),
        Metric::against("max|v| / √(gH)", stats.max_speed / (g * height).sqrt(), 0.0),
        Metric::against("KE / (M g H)", stats.kinetic_energy / (total_mass * g * height), 0.0),
        Metric::against("bottom-layer p / (ρ g H)", bottom_pressure / scale, 1.0 - 0.5 * spacing / height),
    ];
    Ok(run.result(variant.label(), level, spacing, error, case.bound_for(variant), metrics))
}

/// Height and diameter of the heap cases' cylinder, m.
const HEAP_HEIGHT: f64 = 0.05;
/// The heap cases' material density, kg/m³.
const HEAP_DENSITY: f64 = 1000.0;

/// The heap cases' scene: a cylinder H = D = [`HEAP_HEIGHT`] of a GNF paste (K = 1 Pa·s, n = 1) on
/// the ground (friction 0.5), 2 s at 24 fps.
fn heap_scene(case: Case, spacing: f64, yield_stress: f64, jump: f64) -> Result<Scene, ValidateError> {
    let material = format!(
        "density = {HEAP_DENSITY}\nyield_stress = {yield_stress}\nconsistency = 1.0\npower_index = 1.0\njump_solid = {jump}\njump_liquid = {jump}"
    );
    let cylinder = GroundCylinder { spacing, radius: 0.5 * HEAP_HEIGHT, height: HEAP_HEIGHT, fps: 24, frames: 48, material: &material, friction: 0.5 };
    parse_scene(case.name(), &cylinder.scene_text())
}

/// A cylinder of one material standing on the ground, axis along z: the heap and Huppert cases.
struct GroundCylinder<'a> {
    /// Particle spacing, m.
    spacing: f64,
    /// Radius and height, m.
    radius: f64,
    height: f64,
    /// Frame rate and frame count.
    fps: u32,
    frames: u32,
    /// The `[[material]]` fields.
    material: &'a str,
    /// The ground's friction.
    friction: f64,
}

impl GroundCylinder<'_> {
    /// The scene file's text.
    fn scene_text(&self) -> String {
        let GroundCylinder { spacing, radius, height, fps, frames, material, friction } = self;
        format!(
            r#"
[scene]
particle_spacing = {spacing}
fps = {fps}
frames = {frames}
[[material]]
name = "m"
{material}
[[object]]
name = "cylinder"
material = "m"
primitive = {{ cylinder = {{ base = [0.0, 0.0, 0.0], axis = "Z", radius = {radius}, height = {height} }} }}
[[collider]]
ground = {{ height = 0.0 }}
friction = {friction}
"#
        )
    }
}

/// The heap's height h: the 98th percentile of the particle heights within r < H/4 of the axis
/// (a percentile, so one particle on top does not decide it), m.
fn heap_height(p: &crate::sim::Particles) -> f64 {
    let core = 0.25 * HEAP_HEIGHT as f32;
    let mut heights: Vec<f32> = (0..p.len()).filter(|&i| p.position[i].truncate().length() < core).map(|i| p.position[i].z).collect();
    heights.sort_by(f32::total_cmp);
    heights.get((heights.len() as f64 * 0.98) as usize).or(heights.last()).map_or(f64::NAN, |&z| f64::from(z))
}

fn heap_at_rest(case: Case, variant: Variant, level: usize, spacing: f64) -> Result<CaseResult, ValidateError> {
    let mut run = Runner::new(case.name(), heap_scene(case, spacing, 600.0, 1e6)?, variant)?;
    let mut start = Vec::new();
    let mut moved = 0.0f64;
    while !run.sim.finished() {
        run.frame()?;
        let p = run.sim.particles();
        if start.is_empty() && run.sim.clock().time >= 0.5 - 1e-9 {
            // By id: the particles are reordered along the Morton curve as they move.
            start = vec![Vec3::ZERO; p.len()];
            (0..p.len()).for_each(|i| start[p.id[i] as usize] = p.position[i]);
        } else if !start.is_empty() {
            let largest = (0..p.len()).map(|i| p.position[i].distance(start[p.id[i] as usize])).fold(0.0f32, f32::max);
            moved = moved.max(f64::from(largest));
        }
    }
    let stats = run.sim.frame_stats().clone();
    let error = ErrorNorms::scalar(moved / spacing);
    let metrics = vec![Metric::against("largest displacement after 0.5 s / spacing", moved / spacing, 0.0), Metric::measured("max|v| at 2 s, m/s", stats.max_speed)];
    Ok(run.result(variant.label(), level, spacing, error, case.bound_for(variant), metrics))
}

fn heap_slump(case: Case, variant: Variant, level: usize, spacing: f64) -> Result<Vec<CaseResult>, ValidateError> {
    let yield_stress = 50.0;
    let mut run = Runner::new(case.name(), heap_scene(case, spacing, yield_stress, 1e4)?, variant)?;
    let mut height_at_one_second = f64::NAN;
    while !run.sim.finished() {
        run.frame()?;
        if height_at_one_second.is_nan() && run.sim.clock().time >= 1.0 - 1e-9 {
            height_at_one_second = heap_height(run.sim.particles());
        }
    }
    let height = heap_height(run.sim.particles());
    let slump = (HEAP_HEIGHT - height) / HEAP_HEIGHT;
    let reference = exact::pashias_slump(yield_stress / (HEAP_DENSITY * 9.81 * HEAP_HEIGHT));
    let stats = run.sim.frame_stats().clone();
    let change = (height - height_at_one_second).abs() / spacing;
    let metrics = vec![
        Metric::against("s' at 2 s", slump, reference),
        Metric::against("height change over the last second / spacing", change, 0.0),
        Metric::measured("max|v| at 2 s, m/s", stats.max_speed),
    ];
    let label = variant.label();
    let slump_result = run.result(label.clone(), level, spacing, ErrorNorms::scalar((slump - reference).abs()), case.bound_for(variant), metrics.clone());
    let rest_result = run.result(format!("{label}, rest"), level, spacing, ErrorNorms::scalar(change), HEAP_REST_BOUND, metrics);
    Ok(vec![slump_result, rest_result])
}

/// The radius and height of Huppert's released cylinder, m.
const HUPPERT_RADIUS: f64 = 0.068;
/// Its kinematic viscosity, m²/s (η = 100 Pa·s at 1000 kg/m³).
const HUPPERT_VISCOSITY: f64 = 0.1;
/// Sectors around the axis over which the front is found.
const HUPPERT_SECTORS: usize = 32;
/// Particles across R0 at the finest resolution, where the case's bound is issue 11's.
const HUPPERT_FINEST_ACROSS: f64 = 24.0;

/// The front r_N of an axisymmetric current: in each of [`HUPPERT_SECTORS`] sectors the
/// outermost particle's radius, the median over the sectors (so a stray particle does not
/// decide it), plus half a spacing (the particle's own extent), m. A percentile of all the radii
/// would read inside the front by a fraction the profile's shape sets: for Huppert's
/// h ∝ (1 − r²/r_N²)^⅓ the outer 1 % of the volume lies beyond 0.984 r_N, 12 % low in r_N⁸.
fn current_front(position: &[Vec3], spacing: f64) -> f64 {
    let mut outermost = [0.0f32; HUPPERT_SECTORS];
    for x in position {
        let angle = x.y.atan2(x.x) + std::f32::consts::PI;
        let sector = ((angle / std::f32::consts::TAU * HUPPERT_SECTORS as f32) as usize).min(HUPPERT_SECTORS - 1);
        outermost[sector] = outermost[sector].max(x.truncate().length());
    }
    outermost.sort_by(f32::total_cmp);
    let median = 0.5 * f64::from(outermost[HUPPERT_SECTORS / 2 - 1] + outermost[HUPPERT_SECTORS / 2]);
    median + 0.5 * spacing
}

/// The front r_N that the radial second moment of the particles gives under Huppert's
/// similarity profile h ∝ (1 − r²/r_N²)^⅓: ⟨r²⟩ = (3/7) r_N² (the ratio of ∫ξ³(1 − ξ²)^⅓ dξ
/// = 9/56 to ∫ξ(1 − ξ²)^⅓ dξ = 3/8), m. Every particle counts, so it does not hang on the front's
/// discretisation; it differs from [`current_front`] where the profile is not yet Huppert's.
fn moment_front(position: &[Vec3]) -> f64 {
    let mean_square = position.iter().map(|x| f64::from(x.truncate().length_squared())).sum::<f64>() / position.len().max(1) as f64;
    (7.0 / 3.0 * mean_square).sqrt()
}

/// The bound on huppert-current's E2 at `particles_across` particles across R0: the issue's 10 %
/// at 24 across, first order in the spacing below it (0.171 at 14 across, 0.126 at 19). The
/// current thins to 3–5 particles over its outer half at 14 across, where the no-slip ground's
/// boundary layer, a spacing thick, slows the bulk: its second moment reads 0.874, 0.940 and
/// 0.991 of Huppert's slope at 14, 19 and 24 across with DFSPH (0.909, 0.981 and 1.041 with
/// WCSPH), converging about as the spacing.
fn huppert_bound(bound_at_finest: f64, particles_across: f64) -> f64 {
    bound_at_finest * HUPPERT_FINEST_ACROSS / particles_across
}

fn huppert_current(case: Case, variant: Variant, level: usize, spacing: f64) -> Result<CaseResult, ValidateError> {
    let density = 1000.0;
    let material = format!("density = {density}\nyield_stress = 0.0\nconsistency = {}\npower_index = 1.0", HUPPERT_VISCOSITY * density);
    let cylinder = GroundCylinder { spacing, radius: HUPPERT_RADIUS, height: HUPPERT_RADIUS, fps: 4, frames: 24, material: &material, friction: 1.0 };
    let text = cylinder.scene_text();
    let mut run = Runner::new(case.name(), parse_scene(case.name(), &text)?, variant)?;
    // The volume the particles fill, one lattice cell each: r_N⁸ goes as V³, so the lattice's
    // departure from the cylinder would enter the rate three times over. Not Σ m/ρ0: the masses
    // are ρ0 over the kernel's lattice sum (the interior starts at rest density), 0.968 of
    // ρ0 spacing³ with this kernel, and the fluid keeps the lattice's number density, so Σ m/ρ0
    // reads the volume 3 % low and the rate 10 % high.
    let volume = run.sim.particles().len() as f64 * spacing.powi(3);
    let (mut moments, mut fronts, mut bottom_fronts) = (Vec::new(), Vec::new(), Vec::new());
    let mut bottom_layer = Vec::new();
    while !run.sim.finished() {
        run.frame()?;
        let t = run.sim.clock().time;
        if t >= 2.0 - 1e-9 {
            let position = &run.sim.particles().position;
            moments.push((t, moment_front(position).powi(8)));
            fronts.push((t, current_front(position, spacing).powi(8)));
            bottom_layer.clear();
            bottom_layer.extend(position.iter().filter(|x| f64::from(x.z) < spacing));
            bottom_fronts.push((t, current_front(&bottom_layer, spacing).powi(8)));
        }
    }
    let rate = exact::huppert_front_rate(9.81, volume, HUPPERT_VISCOSITY);
    let ratio = least_squares_slope(&moments) / rate;
    // The continuum's own answer for this window: the lubrication equation from the same
    // cylinder, at the frame times of the fit.
    let times: Vec<f64> = moments.iter().map(|&(t, _)| t).collect();
    let lubrication = exact::huppert_lubrication_fronts(9.81, HUPPERT_VISCOSITY, HUPPERT_RADIUS, HUPPERT_RADIUS, &times, 400);
    let lubrication_slope = |radius: &dyn Fn(&exact::LubricationFront) -> f64| {
        let points: Vec<(f64, f64)> = times.iter().zip(&lubrication).map(|(&t, f)| (t, radius(f).powi(8))).collect();
        least_squares_slope(&points)
    };
    let cylinder_volume = std::f64::consts::PI * HUPPERT_RADIUS.powi(3);
    let cylinder_rate = exact::huppert_front_rate(9.81, cylinder_volume, HUPPERT_VISCOSITY);
    let moment_at_end = moments.last().map_or(f64::NAN, |&(_, r8)| r8.powf(0.125));
    let metrics = vec![
        Metric::against("r_N⁸ slope over 2–6 s / 0.13591 g V³/ν, r_N = √(7⟨r²⟩/3)", ratio, 1.0),
        Metric::against("the same with r_N the outermost particle (sector median) plus half a spacing", least_squares_slope(&fronts) / rate, 1.0),
        Metric::against("the same with r_N the bottom layer's outermost particle (z < one spacing)", least_squares_slope(&bottom_fronts) / rate, 1.0),
        Metric::against("√(7⟨r²⟩/3) at 6 s, m (Huppert from t = 0)", moment_at_end, (rate * 6.0).powf(0.125)),
        Metric::against("lubrication equation from the same cylinder: its second-moment r_N⁸ slope / Huppert's", lubrication_slope(&|f| f.moment_front) / cylinder_rate, 1.0),
        Metric::against("the same for its front (1 % of the height on the axis)", lubrication_slope(&|f| f.front) / cylinder_rate, 1.0),
        Metric::against("volume the particles fill / cylinder volume", volume / cylinder_volume, 1.0),
    ];
    let bound = huppert_bound(case.bound_for(variant), HUPPERT_RADIUS / spacing);
    Ok(run.result(variant.label(), level, spacing, ErrorNorms::scalar((ratio - 1.0).abs()), bound, metrics))
}

/// The film's depth, m.
const FILM_DEPTH: f64 = 0.02;

fn nusselt_film(case: Case, variant: Variant, level: usize, spacing: f64) -> Result<CaseResult, ValidateError> {
    let (density, viscosity, g, sin_tilt) = (1000.0f64, 0.1f64, 9.81f64, 0.05f64);
    // Eight spacings along each periodic axis: more than two support radii.
    let length = 8.0 * spacing;
    let text = format!(
        r#"
[scene]
particle_spacing = {spacing}
fps = 10
frames = 6
gravity = [{gx}, 0.0, {gz}]
[domain]
min = [0.0, 0.0, -0.05]
max = [{length}, {length}, 0.1]
periodic = ["X", "Y"]
[[material]]
name = "m"
density = {density}
yield_stress = 0.0
consistency = {consistency}
power_index = 1.0
[[object]]
name = "film"
material = "m"
primitive = {{ box = {{ min = [0.0, 0.0, 0.0], max = [{length}, {length}, {FILM_DEPTH}] }} }}
[[collider]]
ground = {{ height = 0.0 }}
friction = 1.0
"#,
        gx = g * sin_tilt,
        gz = -g * (1.0 - sin_tilt * sin_tilt).sqrt(),
        consistency = viscosity * density,
    );
    let mut run = Runner::new(case.name(), parse_scene(case.name(), &text)?, variant)?;
    while !run.sim.finished() {
        run.frame()?;
    }
    let p = run.sim.particles();
    let n = p.len();
    // The depth the particles fill, one lattice cell each (as huppert-current's volume).
    let depth = n as f64 * spacing.powi(3) / (length * length);
    let (gradient, dynamic) = (density * g * sin_tilt, viscosity * density);
    let nusselt_mean = gradient * depth * depth / (3.0 * dynamic);
    let mean = p.velocity.iter().map(|v| f64::from(v.x)).sum::<f64>() / n.max(1) as f64;
    // The bottom and top layers' mean speed against Nusselt's at their mean height.
    let layer = |pick: &dyn Fn(f32) -> bool| {
        let members: Vec<usize> = (0..n).filter(|&i| pick(p.position[i].z)).collect();
        let count = members.len().max(1) as f64;
        let z = members.iter().map(|&i| f64::from(p.position[i].z)).sum::<f64>() / count;
        let u = members.iter().map(|&i| f64::from(p.velocity[i].x)).sum::<f64>() / count;
        u / (gradient / dynamic * (depth * z - 0.5 * z * z))
    };
    let spacing_f32 = spacing as f32;
    let top = p.position.iter().map(|x| x.z).fold(f32::MIN, f32::max);
    let metrics = vec![
        Metric::against("flux / Nusselt's G h³/(3μ)", mean / nusselt_mean, 1.0),
        Metric::against("bottom layer's speed / Nusselt's at its height", layer(&|z| z < spacing_f32), 1.0),
        Metric::against("top layer's speed / Nusselt's at its height", layer(&|z| z > top - 0.5 * spacing_f32), 1.0),
    ];
    Ok(run.result(variant.label(), level, spacing, ErrorNorms::scalar((mean / nusselt_mean - 1.0).abs()), case.bound_for(variant), metrics))
}

/// A stopped heap's height may change by at most this many spacings over the last second.
const HEAP_REST_BOUND: f64 = 0.1;

/// Thermal effusivity e = √(k ρ c), W s^½/(m² K).
fn effusivity(conductivity: f64, density: f64, specific_heat: f64) -> f64 {
    (conductivity * density * specific_heat).sqrt()
}

fn two_density_contact(case: Case, variant: Variant, level: usize, spacing: f64) -> Result<CaseResult, ValidateError> {
    // Paraffin wax as the preset, molten; aluminium (k = 237 W/(m·K), c = 897 J/(kg·K)), solid.
    let (wax_k, wax_rho, wax_c) = (0.25, 900.0, 2900.0);
    let (metal_k, metal_rho, metal_c) = (237.0, 2700.0, 897.0);
    let (wax_e, metal_e) = (effusivity(wax_k, wax_rho, wax_c), effusivity(metal_k, metal_rho, metal_c));
    let contact_temperature = (wax_e * 80.0 + metal_e * 20.0) / (wax_e + metal_e);
    // Semi-infinite wax against the contact temperature (the wax's diffusion length at 2 s,
    // 0.44 mm, is under a spacing: the layer half a spacing from the contact plane is compared).
    let wax_diffusivity = wax_k / (wax_rho * wax_c);
    let wax_layer_reference = contact_temperature + (80.0 - contact_temperature) * exact::erf(0.5 * spacing / (2.0 * (wax_diffusivity * 2.0f64).sqrt()));
    let text = format!(
        r#"
[scene]
particle_spacing = {spacing}
fps = 24
frames = 48
gravity = [0.0, 0.0, 0.0]
[[material]]
name = "wax"
density = {wax_rho}
conductivity = {wax_k}
specific_heat = {wax_c}
latent_heat = 0.0
jump_solid = 1e8
jump_liquid = 1e8
[[material]]
name = "aluminium"
density = {metal_rho}
conductivity = {metal_k}
specific_heat = {metal_c}
latent_heat = 0.0
solid_temperature = 640.0
liquid_temperature = 660.0
jump_solid = 1e8
jump_liquid = 1e8
[[object]]
name = "wax"
material = "wax"
primitive = {{ box = {{ min = [-0.02, -0.003, -0.003], max = [0.0, 0.003, 0.003] }} }}
temperature = {{ uniform = 80.0 }}
[[object]]
name = "aluminium"
material = "aluminium"
primitive = {{ box = {{ min = [0.0, -0.003, -0.003], max = [0.02, 0.003, 0.003] }} }}
temperature = {{ uniform = 20.0 }}
[thermal]
ambient = 20.0
surface_transfer = 0.0
"#
    );
    let mut run = Runner::new(case.name(), parse_scene(case.name(), &text)?, variant)?;
    // The faces: the largest x of the wax and the smallest of the aluminium.
    let faces = |p: &crate::sim::Particles| {
        (0..p.len()).fold((f32::MIN, f32::MAX), |(wax, metal), i| {
            if p.object[i] == 0 { (wax.max(p.position[i].x), metal) } else { (wax, metal.min(p.position[i].x)) }
        })
    };
    let (wax_face, metal_face) = faces(run.sim.particles());
    let gap0 = f64::from(metal_face - wax_face);
    let (mut gap_change, mut largest_scale, mut momentum) = (0.0f64, 0.0f64, 0.0f64);
    while !run.sim.finished() {
        run.frame()?;
        let p = run.sim.particles();
        let (wax_face, metal_face) = faces(p);
        gap_change = gap_change.max((f64::from(metal_face - wax_face) - gap0).abs());
        largest_scale = largest_scale.max(momentum_scale(p));
        momentum = momentum.max(linear_momentum(p).length());
    }
    let p = run.sim.particles();
    let (wax_face, metal_face) = faces(p);
    let layer_temperature = |object: u16, face: f32| {
        let layer: Vec<f64> = (0..p.len()).filter(|&i| p.object[i] == object && (p.position[i].x - face).abs() < 0.25 * spacing as f32).map(|i| p.temperature[i]).collect();
        layer.iter().sum::<f64>() / layer.len().max(1) as f64
    };
    let metrics = vec![
        Metric::against("gap change / spacing", gap_change / spacing, 0.0),
        Metric::against("max |Σ m v| / max Σ m |v|", momentum / largest_scale.max(f64::MIN_POSITIVE), 0.0),
        Metric::against("aluminium face layer T at 2 s, °C", layer_temperature(1, metal_face), contact_temperature),
        Metric::against("wax face layer T at 2 s, °C", layer_temperature(0, wax_face), wax_layer_reference),
    ];
    Ok(run.result(variant.label(), level, spacing, ErrorNorms::scalar(gap_change / spacing), case.bound_for(variant), metrics))
}

fn two_layer_rest(case: Case, variant: Variant, level: usize, spacing: f64) -> Result<CaseResult, ValidateError> {
    // Each layer as deep as V10's column, so each has V10's interior.
    let (depth, g) = (0.04f64, 9.81f64);
    let (heavy, light) = (3000.0f64, 1000.0f64);
    let text = format!(
        r#"
[scene]
particle_spacing = {spacing}
fps = 10
frames = 8
[[material]]
name = "heavy"
density = {heavy}
yield_stress = 0.0
consistency = 0.05
[[material]]
name = "light"
density = {light}
yield_stress = 0.0
consistency = 0.05
[[object]]
name = "bottom"
material = "heavy"
primitive = {{ box = {{ min = [0.0, 0.0, 0.0], max = [0.04, 0.04, {depth}] }} }}
[[object]]
name = "top"
material = "light"
primitive = {{ box = {{ min = [0.0, 0.0, {depth}], max = [0.04, 0.04, {top}] }} }}
[[collider]]
box = {{ min = [0.0, 0.0, 0.0], max = [0.04, 0.04, 0.2] }}
friction = 1.0
"#,
        top = 2.0 * depth
    );
    let mut run = Runner::new(case.name(), parse_scene(case.name(), &text)?, variant)?;
    let total_mass: f64 = run.sim.particles().mass.iter().map(|&m| f64::from(m)).sum();
    // Where the interface is at rest: the heavy layer's depth (its density error is 1e-3 or less).
    let interface = depth;
    let margin = 2.5 * spacing;
    let [heavy_slope, light_slope, swing] = run_to_end_with_time_mean(&mut run, |sim| {
        let p = sim.particles();
        let pressure = sim.pressure();
        let top = f64::from(p.position.iter().map(|x| x.z).fold(f32::MIN, f32::max)) + 0.5 * spacing;
        let heavy_slope = interior_pressure_slope(p, pressure, |i| p.object[i] == 0, (0.0, interface), margin) / (-heavy * g);
        let light_slope = interior_pressure_slope(p, pressure, |i| p.object[i] == 1, (interface, top), margin) / (-light * g);
        [heavy_slope, light_slope, (heavy_slope - 1.0).abs().max((light_slope - 1.0).abs())]
    })?;
    let stats = run.sim.frame_stats().clone();
    let p = run.sim.particles();
    let error = ErrorNorms::scalar((heavy_slope - 1.0).abs().max((light_slope - 1.0).abs()));
    // Mixing: the light particles more than half a spacing below the interface, the heavy ones
    // more than half a spacing above it.
    let mixed = (0..p.len())
        .filter(|&i| {
            let z = f64::from(p.position[i].z);
            if p.object[i] == 1 { z < interface - 0.5 * spacing } else { z > interface + 0.5 * spacing }
        })
        .count();
    let metrics = vec![
        Metric::against("heavy layer dp/dz / (−ρ g)", heavy_slope, 1.0),
        Metric::against("light layer dp/dz / (−ρ g)", light_slope, 1.0),
        Metric::against("time-mean of the steps' worse |dp/dz / (−ρ g) − 1|", swing, 0.0),
        Metric::against("particles on the wrong side of the interface", mixed as f64, 0.0),
        Metric::against("max|v| / √(gH)", stats.max_speed / (g * 2.0 * depth).sqrt(), 0.0),
        Metric::against("KE / (M g H)", stats.kinetic_energy / (total_mass * g * 2.0 * depth), 0.0),
    ];
    Ok(run.result(variant.label(), level, spacing, error, case.bound_for(variant), metrics))
}

/// Runs `run` to its end and returns the time mean of `measure` over the steps of the second
/// half (each step's value weighted by its dt). A weakly compressible column keeps ringing in
/// its acoustic modes (an undamped standing wave whose pressure swings by ρ c |v|, about 100 Pa
/// at 1 cm/s and c = 11.5 m/s), so one snapshot of p reads the wave as much as the balance;
/// the mean over many periods (4H/c, tens of ms) is the balance. The mean of the swing itself
/// is what a snapshot would read on average.
fn run_to_end_with_time_mean<const N: usize>(run: &mut Runner, measure: impl Fn(&Simulation) -> [f64; N] + Sync) -> Result<[f64; N], ValidateError> {
    let end = run.sim.frame_time(run.sim.settings().frames);
    let start = 0.5 * end;
    let (mut sums, mut weight, mut last) = ([0.0; N], 0.0, run.sim.clock().time);
    while !run.sim.finished() {
        run.frame_with(&mut |sim| {
            let time = sim.clock().time;
            if time > start {
                let dt = time - last.max(start);
                for (sum, value) in sums.iter_mut().zip(measure(sim)) {
                    *sum += dt * value;
                }
                weight += dt;
            }
            last = time;
            Ok(())
        })?;
    }
    Ok(sums.map(|sum| sum / weight))
}

/// dp/dz, Pa/m: the least-squares slope of p(z) over the particles `keep` selects whose height lies
/// in `layer` (m) more than `margin` (m) from either end, beyond the floor's kernel reach and the
/// clamped free-surface layers (the pointwise field is not compared: within the floor's reach the
/// summation density and the walls' extrapolated pressure are one-sided).
fn interior_pressure_slope(p: &crate::sim::Particles, pressure: &[f32], keep: impl Fn(usize) -> bool, layer: (f64, f64), margin: f64) -> f64 {
    let points: Vec<(f64, f64)> = (0..p.len())
        .filter(|&i| keep(i))
        .map(|i| (f64::from(p.position[i].z), f64::from(pressure[i])))
        .filter(|&(z, _)| z > layer.0 + margin && z < layer.1 - margin)
        .collect();
    least_squares_slope(&points)
}

/// Slope b of the least-squares line y = a + b x through `points` (NaN for fewer than two
/// distinct x, so that it can never pass a bound).
pub(crate) fn least_squares_slope(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    let (mean_x, mean_y) = points.iter().fold((0.0, 0.0), |(sx, sy), &(x, y)| (sx + x / n, sy + y / n));
    let (covariance, variance) = points.iter().fold((0.0, 0.0), |(c, v), &(x, y)| (c + (x - mean_x) * (y - mean_y), v + (x - mean_x) * (x - mean_x)));
    if variance > 0.0 { covariance / variance } else { f64::NAN }
}

/// The geometry, material and timing of a [`channel`] run.
#[derive(Clone, Copy)]
struct Channel<'a> {
    /// Particle spacing, m.
    spacing: f64,
    /// Wall separation, m.
    gap: f64,
    /// The `[[material]]` fields.
    material: &'a str,
    /// Gravity, m/s²: along x it drives the flow, along −y it loads the layer (the incline).
    gravity: [f64; 3],
    /// No top wall: the layer's top at y = `gap` is a free surface.
    free_surface: bool,
    /// Frame rate, 1/s.
    fps: f64,
    /// Frames.
    frames: u32,
}

/// A channel's runner, each particle's wall velocity by id (`None` for fluid) and start positions
/// by id.
type ChannelRun = (Runner, Vec<Option<f32>>, Vec<Vec3>);

/// A plane channel between walls at y = 0 and y = `gap` (or a layer on the wall at y = 0 with
/// a free surface at `gap`), periodic in x and z through `[domain]` (6 spacings each). Three
/// layers of particles beyond each wall are held ([`Simulation::hold`]) and reset to the wall's
/// velocity after every step (the bottom at rest, the top at `top_speed` along x, translating
/// with it): the fixed boundary particles of Morris et al. 1997. Returns the runner, each
/// particle's wall velocity by id (`None` for fluid) and start positions by id.
fn channel(case: Case, variant: Variant, spec: Channel<'_>) -> Result<ChannelRun, ValidateError> {
    let Channel { spacing, gap, material, gravity: [gx, gy, gz], free_surface, fps, frames } = spec;
    let wall = 3.0 * spacing;
    let width = 6.0 * spacing;
    let top = if free_surface { gap } else { gap + wall };
    let text = format!(
        r#"
[scene]
particle_spacing = {spacing}
gravity = [{gx}, {gy}, {gz}]
fps = {fps}
frames = {frames}
[solver]
rigid = "off"
viscosity_tolerance = 1e-6
[domain]
min = [0.0, {lo}, 0.0]
max = [{width}, {hi}, {width}]
periodic = ["X", "Z"]
[[material]]
name = "m"
{material}
[[object]]
name = "channel"
material = "m"
primitive = {{ box = {{ min = [0.0, {lo}, 0.0], max = [{width}, {top}, {width}] }} }}
"#,
        lo = -wall,
        hi = gap + wall
    );
    let mut run = Runner::new(case.name(), parse_scene(case.name(), &text)?, variant)?;
    let p = run.sim.particles();
    let wall_speed: Vec<Option<f32>> = p
        .position
        .iter()
        .map(|x| if f64::from(x.y) < 0.0 { Some(0.0f32) } else if !free_surface && f64::from(x.y) > gap { Some(f32::NAN) } else { None })
        .collect();
    let start = p.position.clone();
    let held = p.id.iter().map(|&id| wall_speed[id as usize].is_some()).collect();
    run.sim.hold(held).map_err(|error| ValidateError::Sim { case: case.name(), error })?;
    Ok((run, wall_speed, start))
}

/// The hook that holds the wall layers of [`channel`]: velocity (u, 0, 0), position the start
/// translated by u t (wrapped into the periodic length along x). NaN in `wall` means the top
/// wall, at `top_speed`.
fn hold_walls<'a>(wall: &'a [Option<f32>], start: &'a [Vec3], top_speed: f32, period: f32) -> impl FnMut(&mut Simulation) -> Result<(), SimError> + Send + 'a {
    move |sim: &mut Simulation| {
        let t = sim.clock().time as f32;
        let p = sim.particles_mut();
        for i in 0..p.len() {
            let id = p.id[i] as usize;
            if let Some(speed) = wall[id] {
                let u = if speed.is_nan() { top_speed } else { speed };
                let x0 = start[id];
                p.velocity[i] = Vec3::new(u, 0.0, 0.0);
                p.position[i] = Vec3::new((x0.x + u * t).rem_euclid(period), x0.y, x0.z);
            }
        }
        Ok(())
    }
}

/// V1 (`couette` false) and V2 (`couette` true) start-up flows.
fn channel_startup(case: Case, variant: Variant, level: usize, spacing: f64, couette: bool) -> Result<CaseResult, ValidateError> {
    let (gap, density, viscosity, force, plate_speed) = (1e-3f64, 1000.0f64, 1e-6f64, 2e-4f64, 2.5e-5f64);
    let material = format!("density = {density}\nyield_stress = 0.0\nconsistency = {}\npower_index = 1.0", viscosity * density);
    let interval = 0.0225;
    let body_force = if couette { 0.0 } else { force };
    let (mut run, wall, start) = channel(case, variant, Channel { spacing, gap, material: &material, gravity: [body_force, 0.0, 0.0], free_surface: false, fps: 1.0 / interval, frames: 45 })?;
    let top_speed = if couette { plate_speed as f32 } else { 0.0 };
    let mut hold = hold_walls(&wall, &start, top_speed, (6.0 * spacing) as f32);
    hold(&mut run.sim).map_err(|error| ValidateError::Sim { case: case.name(), error })?;
    let exact = |y: f64, t: f64| {
        if couette { exact::couette_velocity(y, t, gap, viscosity, plate_speed) } else { exact::poiseuille_velocity(y, t, gap, viscosity, force) }
    };
    let mut error = ErrorNorms::default();
    let mut metrics = Vec::new();
    for frame in 1..=44u32 {
        run.frame_with(&mut hold)?;
        if ![1u32, 2, 5, 10, 44].contains(&frame) {
            continue;
        }
        let t = run.sim.clock().time;
        let p = run.sim.particles();
        let fluid: Vec<usize> = (0..p.len()).filter(|&i| wall[p.id[i] as usize].is_none()).collect();
        let norms = ErrorNorms::of(fluid.iter().map(|&i| (f64::from(p.velocity[i].x), exact(f64::from(p.position[i].y), t))));
        error = error.max(norms);
        let centre: Vec<usize> = fluid.iter().copied().filter(|&i| (f64::from(p.position[i].y) - 0.5 * gap).abs() < 0.5 * spacing + 1e-9).collect();
        let scale = if couette { plate_speed } else { force * gap * gap / (8.0 * viscosity) };
        if !centre.is_empty() {
            let mean = centre.iter().map(|&i| f64::from(p.velocity[i].x)).sum::<f64>() / centre.len() as f64;
            let reference = centre.iter().map(|&i| exact(f64::from(p.position[i].y), t)).sum::<f64>() / centre.len() as f64;
            metrics.push(Metric::against(format!("centre u/{} at t = {t:.4} s", if couette { "V0" } else { "u_max" }), mean / scale, reference / scale));
        }
    }
    Ok(run.result(variant.label(), level, spacing, error, case.bound_for(variant), metrics))
}

/// One explicit step of a sine wave along y in a fully periodic box of one wavelength
/// (6 spacings across x and z; the wavelength is 1e-4 m at every spacing, so resolution is
/// what changes): the viscous shear wave u_x = U sin(k y) and the heat wave T = 20 + ΔT sin(k y).
fn diffusion_rate(case: Case, variant: Variant, level: usize, spacing: f64) -> Result<Vec<CaseResult>, ValidateError> {
    let wavelength = 1e-4f64;
    let wavenumber = 2.0 * std::f64::consts::PI / wavelength;
    let width = 6.0 * spacing;
    let mut results = Vec::new();
    // The viscous wave on both operators (Weiler as a comparison, not asserted), then heat.
    for (heat, operator) in [(false, ViscousOperator::Strain), (false, ViscousOperator::Weiler), (true, ViscousOperator::Strain)] {
        let (solver, thermal) = if heat {
            ("motion = false\nheat = \"explicit\"".to_owned(), "[thermal]\nsurface_transfer = 0.0\n")
        } else {
            let name = if operator == ViscousOperator::Weiler { "weiler" } else { "strain" };
            (format!("pressure = \"wcsph\"\nviscosity = \"explicit\"\nsound_speed = 0.01\nviscous_operator = \"{name}\""), "")
        };
        let text = format!(
            r#"
[scene]
particle_spacing = {spacing}
gravity = [0.0, 0.0, 0.0]
[solver]
rigid = "off"
{solver}
{thermal}
[domain]
min = [0.0, 0.0, 0.0]
max = [{width}, {wavelength}, {width}]
periodic = ["X", "Y", "Z"]
[[material]]
name = "m"
density = 1000.0
yield_stress = 0.0
consistency = 0.001
power_index = 1.0
conductivity = 0.25
specific_heat = 2500.0
latent_heat = 0.0
[[object]]
name = "box"
material = "m"
primitive = {{ box = {{ min = [0.0, 0.0, 0.0], max = [{width}, {wavelength}, {width}] }} }}
temperature = {{ uniform = 20.0 }}
"#
        );
        let mut run = Runner::new(case.name(), parse_scene(case.name(), &text)?, variant)?;
        let (amplitude, diffusivity) = if heat { (10.0, 0.25 / (1000.0 * 2500.0)) } else { (1e-5, 1e-6) };
        {
            let p = run.sim.particles_mut();
            for i in 0..p.len() {
                let wave = amplitude * (wavenumber * f64::from(p.position[i].y)).sin();
                if heat {
                    p.temperature[i] = 20.0 + wave;
                } else {
                    p.velocity[i] = Vec3::new(wave as f32, 0.0, 0.0);
                }
            }
        }
        let before: Vec<f64> = {
            let p = run.sim.particles();
            (0..p.len()).map(|i| if heat { p.temperature[i] - 20.0 } else { f64::from(p.velocity[i].x) }).collect()
        };
        let dt = 1e-3 * spacing * spacing / diffusivity;
        run.step(dt)?;
        let p = run.sim.particles();
        let pairs: Vec<(f64, f64)> = (0..p.len())
            .map(|i| {
                let original = before[p.id[i] as usize];
                let now = if heat { p.temperature[i] - 20.0 } else { f64::from(p.velocity[i].x) };
                ((now - original) / dt, -diffusivity * wavenumber * wavenumber * original)
            })
            .collect();
        let ratio = pairs.iter().map(|(m, e)| m * e).sum::<f64>() / pairs.iter().map(|(_, e)| e * e).sum::<f64>();
        let metrics = vec![Metric::against("measured rate / exact rate (least squares)", ratio, 1.0)];
        let (series, bound) = match (heat, operator) {
            (true, _) => ("heat wave", case.bound_for(variant)),
            (false, ViscousOperator::Strain) => ("viscous shear wave", case.bound_for(variant)),
            (false, ViscousOperator::Weiler) => ("viscous shear wave weiler", f64::INFINITY),
        };
        results.push(run.result(series.to_owned(), level, spacing, ErrorNorms::scalar((ratio - 1.0).abs()), bound, metrics));
    }
    Ok(results)
}

/// V4: one result per J.
fn v4_bingham(case: Case, variant: Variant, level: usize, spacing: f64) -> Result<Vec<CaseResult>, ValidateError> {
    let (half_width, density, plastic_viscosity, yield_stress, gradient) = (0.005f64, 1000.0f64, 1.0f64, 5.0f64, 2000.0f64);
    let plug_speed = exact::bingham_velocity(0.0, half_width, gradient, plastic_viscosity, yield_stress);
    let mut results = Vec::new();
    for jump in [10.0, 100.0, 1000.0] {
        let material = format!(
            "density = {density}\nyield_stress = {yield_stress}\nconsistency = {plastic_viscosity}\npower_index = 1.0\njump_solid = {jump}\njump_liquid = {jump}"
        );
        let (mut run, wall, start) = channel(case, variant, Channel {
            spacing,
            gap: 2.0 * half_width,
            material: &material,
            gravity: [gradient / density, 0.0, 0.0],
            free_surface: false,
            fps: 10.0,
            frames: 6,
        })?;
        let mut hold = hold_walls(&wall, &start, 0.0, (6.0 * spacing) as f32);
        hold(&mut run.sim).map_err(|error| ValidateError::Sim { case: case.name(), error })?;
        while !run.sim.finished() {
            run.frame_with(&mut hold)?;
        }
        let p = run.sim.particles();
        let fluid: Vec<usize> = (0..p.len()).filter(|&i| wall[p.id[i] as usize].is_none()).collect();
        let y = |i: usize| f64::from(p.position[i].y) - half_width;
        let error = ErrorNorms::of(fluid.iter().map(|&i| (f64::from(p.velocity[i].x), exact::bingham_velocity(y(i), half_width, gradient, plastic_viscosity, yield_stress))));
        let centre: Vec<usize> = fluid.iter().copied().filter(|&i| y(i).abs() < 0.5 * spacing + 1e-9).collect();
        let mean = centre.iter().map(|&i| f64::from(p.velocity[i].x)).sum::<f64>() / centre.len().max(1) as f64;
        let metrics = vec![Metric::against("centre-line speed / Bingham plug speed", mean / plug_speed, 1.0)];
        results.push(run.result(format!("{} J={jump:e}", variant.label()), level, spacing, error, case.bound_for(variant), metrics));
    }
    Ok(results)
}

/// The incline's layer depth h, m.
const INCLINE_DEPTH: f64 = 0.005;
/// The incline's jump numbers: one flowing series each.
const INCLINE_JUMPS: [f64; 2] = [1e3, 1e6];
/// The still layer's load: its stress on the plane, G h, as a fraction of τ0.
const INCLINE_STILL_LOAD: f64 = 0.8;

/// The incline: a Bingham layer h = 5 mm deep (ρ = 1000 kg/m³, τ0 = 5 Pa, K = μ_p = 1 Pa·s, n = 1)
/// on a plane of held particles, periodic in x and z, gravity tilted by θ along x. Flowing
/// (one series per J): G = ρ g sin θ = 2 τ0/h, so the plug is h/2 deep; v_x at t = 0.6 s against
/// the free-surface Bingham profile ([`exact::incline_bingham_velocity`]). Still (J = 1e3):
/// G h = 0.8 τ0, so no layer yields; the largest displacement from t = 0.2 s on, / spacing.
fn incline(case: Case, variant: Variant, level: usize, spacing: f64) -> Result<Vec<CaseResult>, ValidateError> {
    let (density, plastic_viscosity, yield_stress, g) = (1000.0f64, 1.0f64, 5.0f64, 9.81f64);
    let period = 6.0 * spacing;
    let series = INCLINE_JUMPS.iter().map(|&jump| (jump, false)).chain([(INCLINE_JUMPS[0], true)]);
    let mut results = Vec::new();
    for (jump, still) in series {
        let load = if still { INCLINE_STILL_LOAD } else { 2.0 };
        let gradient = load * yield_stress / INCLINE_DEPTH;
        let sin_tilt = gradient / (density * g);
        let gravity = [g * sin_tilt, -g * (1.0 - sin_tilt * sin_tilt).sqrt(), 0.0];
        let material = format!(
            "density = {density}\nyield_stress = {yield_stress}\nconsistency = {plastic_viscosity}\npower_index = 1.0\njump_solid = {jump}\njump_liquid = {jump}"
        );
        let spec = Channel { spacing, gap: INCLINE_DEPTH, material: &material, gravity, free_surface: true, fps: 10.0, frames: 6 };
        let (mut run, wall, start) = channel(case, variant, spec)?;
        let mut hold = hold_walls(&wall, &start, 0.0, period as f32);
        hold(&mut run.sim).map_err(|error| ValidateError::Sim { case: case.name(), error })?;
        // Positions by id from t = 0.2 s, when the start-up compression has settled.
        let mut settled: Vec<Vec3> = Vec::new();
        let mut moved = 0.0f64;
        while !run.sim.finished() {
            run.frame_with(&mut hold)?;
            let p = run.sim.particles();
            if settled.is_empty() && run.sim.clock().time >= 0.2 - 1e-9 {
                settled = vec![Vec3::ZERO; p.len()];
                (0..p.len()).for_each(|i| settled[p.id[i] as usize] = p.position[i]);
            } else if !settled.is_empty() {
                let displacement = |i: usize| {
                    let d = p.position[i] - settled[p.id[i] as usize];
                    // Across the periodic seam along x the shorter way round.
                    Vec3::new(d.x - period as f32 * (d.x / period as f32).round(), d.y, d.z).length()
                };
                moved = (0..p.len()).filter(|&i| wall[p.id[i] as usize].is_none()).map(displacement).fold(moved, |a, d| a.max(f64::from(d)));
            }
        }
        let p = run.sim.particles();
        let fluid: Vec<usize> = (0..p.len()).filter(|&i| wall[p.id[i] as usize].is_none()).collect();
        let label = variant.label();
        let plug_depth = yield_stress / gradient;
        let result = if still {
            let metrics = vec![
                Metric::against("largest displacement after 0.2 s / spacing", moved / spacing, 0.0),
                Metric::measured("max|v_x| at 0.6 s, m/s", fluid.iter().map(|&i| f64::from(p.velocity[i].x.abs())).fold(0.0, f64::max)),
            ];
            run.result(format!("{label} still J={jump:e}"), level, spacing, ErrorNorms::scalar(moved / spacing), INCLINE_REST_BOUND, metrics)
        } else {
            let exact = |i: usize| exact::incline_bingham_velocity(f64::from(p.position[i].y), INCLINE_DEPTH, gradient, plastic_viscosity, yield_stress);
            let error = ErrorNorms::of(fluid.iter().map(|&i| (f64::from(p.velocity[i].x), exact(i))));
            let plug_speed = exact::incline_bingham_velocity(INCLINE_DEPTH, INCLINE_DEPTH, gradient, plastic_viscosity, yield_stress);
            // The plug's particles: more than a spacing above its lower edge.
            let plug: Vec<usize> = fluid.iter().copied().filter(|&i| f64::from(p.position[i].y) > INCLINE_DEPTH - plug_depth + spacing).collect();
            let mean = plug.iter().map(|&i| f64::from(p.velocity[i].x)).sum::<f64>() / plug.len().max(1) as f64;
            let metrics = vec![Metric::against("plug speed / Bingham plug speed", mean / plug_speed, 1.0), Metric::measured("tilt θ, degrees", sin_tilt.asin().to_degrees())];
            run.result(format!("{label} J={jump:e}"), level, spacing, error, case.bound_for(variant), metrics)
        };
        results.push(result);
    }
    Ok(results)
}

/// A still layer's particles may move at most this many spacings (the heap's at-rest criterion).
const INCLINE_REST_BOUND: f64 = 0.1;

/// A ball of radius 3 cm in zero gravity, at jump number `jump` (Newtonian-like wax).
fn ball_scene(case: Case, spacing: f64, jump: f64) -> Result<Scene, ValidateError> {
    parse_scene(
        case.name(),
        &format!(
            r#"
[scene]
gravity = [0.0, 0.0, 0.0]
particle_spacing = {spacing}
fps = 100
frames = 2
[solver]
viscosity_tolerance = 1e-6
rigid = "off"
[[material]]
name = "m"
jump_solid = {jump}
jump_liquid = {jump}
[[object]]
name = "ball"
material = "m"
primitive = {{ sphere = {{ center = [0.0, 0.0, 0.0], radius = 0.03 }} }}
"#
        ),
    )
}

/// J for the spinning-ball cases: explicit viscosity at J = 1e6 would take ~1e5 steps per frame.
fn ball_jump(variant: Variant) -> f64 {
    if variant.viscosity == Some(crate::scene::ViscositySolver::Explicit) { 10.0 } else { 1e6 }
}

fn momentum(case: Case, variant: Variant, level: usize, spacing: f64) -> Result<CaseResult, ValidateError> {
    let mut run = Runner::new(case.name(), ball_scene(case, spacing, 10.0)?, variant)?;
    let mut seed = 7u64;
    for v in run.sim.particles_mut().velocity.iter_mut() {
        let mut r = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 40) as f32 / (1u64 << 24) as f32 - 0.5
        };
        *v = Vec3::new(r(), r(), r()) * 0.2;
    }
    let scale = momentum_scale(run.sim.particles());
    let before = linear_momentum(run.sim.particles());
    run.frame()?;
    let drift = (linear_momentum(run.sim.particles()) - before).length() / scale;
    Ok(run.result(variant.label(), level, spacing, ErrorNorms::scalar(drift), case.bound_for(variant), Vec::new()))
}

/// Σ m v, kg·m/s, in f64.
fn linear_momentum(p: &crate::sim::Particles) -> glam::DVec3 {
    (0..p.len()).map(|i| f64::from(p.mass[i]) * p.velocity[i].as_dvec3()).sum()
}

/// Σ m |v|, kg·m/s: the scale a momentum drift is measured against.
fn momentum_scale(p: &crate::sim::Particles) -> f64 {
    (0..p.len()).map(|i| f64::from(p.mass[i]) * f64::from(p.velocity[i].length())).sum()
}

/// The contact cases' block side, m.
const CONTACT_BLOCK_SIDE: f64 = 0.006;
/// Their closing speed, m/s.
const CONTACT_CLOSING_SPEED: f64 = 0.1;

/// Linear momentum through contact: a frozen aluminium cube (2700 kg/m³, J = 1e8, rigid by the
/// default `rigid = "auto"`) driven at a wax cube (900 kg/m³) at 0.1 m/s, no gravity and no
/// colliders, over 0.05 s, which closes the one-spacing gap and presses them together for most
/// of it. Series: the wax frozen too (rigid–rigid), and the wax a liquid (J = 10: rigid–fluid).
/// The error: the largest |Σ m v − Σ m v0| over the frames, / Σ m |v0|.
fn contact_momentum(case: Case, variant: Variant, level: usize, spacing: f64) -> Result<Vec<CaseResult>, ValidateError> {
    let side = CONTACT_BLOCK_SIDE;
    let half = 0.5 * side;
    let mut results = Vec::new();
    for (series, wax_jump) in [("rigid-rigid", 1e8), ("rigid-fluid", 10.0)] {
        let text = format!(
            r#"
[scene]
particle_spacing = {spacing}
fps = 100
frames = 5
gravity = [0.0, 0.0, 0.0]
[solver]
viscosity_tolerance = 1e-6
[[material]]
name = "wax"
density = 900.0
jump_solid = {wax_jump}
jump_liquid = {wax_jump}
[[material]]
name = "aluminium"
density = 2700.0
solid_temperature = 640.0
liquid_temperature = 660.0
jump_solid = 1e8
jump_liquid = 1e8
[[object]]
name = "aluminium"
material = "aluminium"
primitive = {{ box = {{ min = [{metal_min}, -{half}, -{half}], max = [-{spacing}, {half}, {half}] }} }}
temperature = {{ uniform = 20.0 }}
[[object]]
name = "wax"
material = "wax"
primitive = {{ box = {{ min = [0.0, -{half}, -{half}], max = [{side}, {half}, {half}] }} }}
temperature = {{ uniform = 20.0 }}
"#,
            metal_min = -spacing - side
        );
        let mut run = Runner::new(case.name(), parse_scene(case.name(), &text)?, variant)?;
        {
            let p = run.sim.particles_mut();
            for i in 0..p.len() {
                if p.object[i] == 0 {
                    p.velocity[i] = Vec3::new(CONTACT_CLOSING_SPEED as f32, 0.0, 0.0);
                }
            }
        }
        let scale = momentum_scale(run.sim.particles());
        let before = linear_momentum(run.sim.particles());
        let mut drift = 0.0f64;
        let mut slowest_metal = f64::INFINITY;
        while !run.sim.finished() {
            run.frame()?;
            drift = drift.max((linear_momentum(run.sim.particles()) - before).length() / scale);
            let p = run.sim.particles();
            let metal: Vec<usize> = (0..p.len()).filter(|&i| p.object[i] == 0).collect();
            let speed = metal.iter().map(|&i| f64::from(p.velocity[i].x)).sum::<f64>() / metal.len().max(1) as f64;
            slowest_metal = slowest_metal.min(speed / CONTACT_CLOSING_SPEED);
        }
        // The bodies did meet: the aluminium lost speed to the wax.
        let metrics = vec![Metric::measured("slowest mean aluminium speed / its start speed", slowest_metal)];
        results.push(run.result(format!("{} {series}", variant.label()), level, spacing, ErrorNorms::scalar(drift), case.bound_for(variant), metrics));
    }
    Ok(results)
}

fn spin(sim: &mut Simulation, omega: Vec3) {
    let p = sim.particles_mut();
    for (v, x) in p.velocity.iter_mut().zip(&p.position) {
        *v = omega.cross(*x);
    }
}

fn angular_momentum_of(sim: &Simulation) -> glam::DVec3 {
    let p = sim.particles();
    (0..p.len()).map(|i| f64::from(p.mass[i]) * p.position[i].as_dvec3().cross(p.velocity[i].as_dvec3())).sum()
}

fn kinetic_energy(sim: &Simulation) -> f64 {
    let p = sim.particles();
    (0..p.len()).map(|i| 0.5 * f64::from(p.mass[i]) * f64::from(p.velocity[i].length_squared())).sum()
}

fn angular_momentum(case: Case, variant: Variant, level: usize, spacing: f64) -> Result<CaseResult, ValidateError> {
    let mut run = Runner::new(case.name(), ball_scene(case, spacing, ball_jump(variant))?, variant)?;
    spin(&mut run.sim, Vec3::new(0.0, 0.0, 5.0));
    let before = angular_momentum_of(&run.sim);
    run.frame()?;
    let drift = (angular_momentum_of(&run.sim) - before).length() / before.length();
    let series = format!("{} J={:e}", variant.label(), ball_jump(variant));
    Ok(run.result(series, level, spacing, ErrorNorms::scalar(drift), case.bound_for(variant), Vec::new()))
}

fn rigid_rotation(case: Case, variant: Variant, level: usize, spacing: f64) -> Result<CaseResult, ValidateError> {
    let mut run = Runner::new(case.name(), ball_scene(case, spacing, 1e6)?, variant)?;
    spin(&mut run.sim, Vec3::new(0.3, -1.0, 2.0));
    let before = kinetic_energy(&run.sim);
    let momentum_before = angular_momentum_of(&run.sim);
    run.frame()?;
    let drift = (kinetic_energy(&run.sim) - before).abs() / before;
    let metrics = vec![Metric::against("|L − L0| / |L0|", (angular_momentum_of(&run.sim) - momentum_before).length() / momentum_before.length(), 0.0)];
    Ok(run.result(variant.label(), level, spacing, ErrorNorms::scalar(drift), case.bound_for(variant), metrics))
}

fn galilean(case: Case, variant: Variant, level: usize, spacing: f64) -> Result<CaseResult, ValidateError> {
    let text = format!(
        r#"
[scene]
gravity = [0.0, 0.0, 0.0]
particle_spacing = {spacing}
frames = 3
[[material]]
name = "m"
jump_solid = 10.0
jump_liquid = 10.0
[[object]]
name = "block"
material = "m"
velocity = [0.3, -0.1, 0.05]
primitive = {{ box = {{ min = [0.0, 0.0, 0.0], max = [0.04, 0.04, 0.04] }} }}
"#
    );
    let mut run = Runner::new(case.name(), parse_scene(case.name(), &text)?, variant)?;
    let start: Vec<Vec3> = run.sim.particles().position.clone();
    run.frame()?;
    let t = run.sim.clock().time as f32;
    let velocity = Vec3::new(0.3, -0.1, 0.05);
    let p = run.sim.particles();
    let mut worst_position = 0.0f32;
    let mut worst_velocity = 0.0f32;
    for i in 0..p.len() {
        let original = p.id[i] as usize;
        worst_position = worst_position.max((p.position[i] - (start[original] + velocity * t)).length());
        worst_velocity = worst_velocity.max((p.velocity[i] - velocity).length());
    }
    let metrics = vec![Metric::against("max |v − v0| / |v0|", f64::from(worst_velocity / velocity.length()), 0.0)];
    Ok(run.result(variant.label(), level, spacing, ErrorNorms::scalar(f64::from(worst_position) / spacing), case.bound_for(variant), metrics))
}
