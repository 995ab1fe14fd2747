//! The reference suite and the stress suite (`shared/REFERENCES.md`; issue 4): each reference
//! case builds a scene, runs it through the public API ([`Simulation`], `advance_frame`,
//! `particles()`, `frame_stats()`) at three or more particle spacings and for each solver
//! variant that applies, and measures its error against an exact solution ([`exact`]); the
//! stress cases ([`stress`]) run stiff and extreme inputs and check that nothing blows up.
//! [`report`] turns the results into a table, a CSV, a Markdown report and a PNG plot of error
//! against wall time. The CLI's `viscomelt validate` is a thin layer over [`run_suite`].
//!
//! Error norms (REFERENCES.md): E2 = sqrt(mean((u − u_ref)²)) / max|u_ref| and
//! Einf = max|u − u_ref| / max|u_ref|, over the particles a case compares, where u is the field
//! each case names in its doc (temperature rise, velocity, stress, ...). Where a case compares
//! at several times, E2 and Einf are the largest over those times. The observed order between
//! consecutive resolutions is p = log(E_coarse/E_fine) / log(dx_coarse/dx_fine) on E2.

pub mod cases;
pub mod exact;
pub mod report;
pub mod stability;
pub mod stress;

use std::path::PathBuf;
use std::time::Instant;

use crate::scene::{HeatSolver, PressureSolver, Scene, SceneError, SceneSource, ViscositySolver, ViscousOperator};
use crate::sim::{SimError, Simulation};

pub use cases::{Case, Family};
pub use stress::StressCase;

/// Parts of REFERENCES.md not in the suite, and why.
pub const NOT_RUN: [&str; 1] = [
    "H2 centre values at Fo 0.2 (cube) and 0.5 (sphere): the fields are compared at the three earlier Fourier numbers, where θ is large enough for a relative error to mean something",
];

/// A case's description by name, reference or stress (for the report).
pub fn describe(name: &str) -> String {
    if let Some(case) = Case::ALL.iter().find(|c| c.name() == name) {
        let (bound, why) = case.bound();
        return format!("{} Bound on E2: {bound:e} ({why}).", case.description());
    }
    if let Some(case) = StressCase::ALL.iter().find(|c| c.name() == name) {
        return format!("{} Error = the check's ratio to its bound (≤ 1 passes); every frame also checks for non-finite values, KE ≤ 1.05 max(0, KE0 + released PE + initial Tait elastic energy) + 1e-6 M g H, and temperatures inside their initial range plus the collider and ambient temperatures.", case.description());
    }
    String::new()
}

/// A reference case's family (its panel in the report's plot) by name; `None` for other names.
pub fn family_of(name: &str) -> Option<Family> {
    Case::ALL.iter().find(|c| c.name() == name).map(|c| c.family())
}

/// A reference case's bound on E2 by name ([`Case::bound`]), which the plot divides the
/// reported series (those with no bound of their own) by; `None` for other names.
pub fn nominal_bound(name: &str) -> Option<f64> {
    Case::ALL.iter().find(|c| c.name() == name).map(|c| c.bound().0)
}

/// Problems while running the suites or writing their report.
#[derive(Debug, thiserror::Error)]
pub enum ValidateError {
    /// A case's scene did not parse (a bug in the case).
    #[error("validate case {case}: {error}")]
    Scene { case: &'static str, error: SceneError },
    /// A case's simulation could not be set up or became unstable.
    #[error("validate case {case}: {error}")]
    Sim { case: &'static str, error: SimError },
    /// A report file could not be written.
    #[error("{}: cannot write the validation report: {message}", path.display())]
    Write { path: PathBuf, message: String },
}

/// Solver overrides of one series: the `[solver]` fields a case's scene runs with. `None`
/// leaves a field as the case's scene has it (the field does not matter to the case).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Variant {
    /// `solver.pressure`.
    pub pressure: Option<PressureSolver>,
    /// `solver.viscosity`.
    pub viscosity: Option<ViscositySolver>,
    /// `solver.heat`.
    pub heat: Option<HeatSolver>,
    /// `solver.max_dt` as a multiple of particle_spacing² / α of the heat cases' test material
    /// (the implicit heat series: its step is then this, not the explicit limit).
    pub heat_step: Option<f64>,
    /// `solver.viscous_operator`.
    pub operator: Option<ViscousOperator>,
    /// Heat cases with motion on ([`Variant::HEAT_EXPLICIT_MOVING`]).
    pub moving: bool,
}

/// J of every material in the moving heat series.
const MOVING_JUMP: f64 = 1e8;
/// thermal.time_scale of the moving heat series.
const MOVING_TIME_SCALE: f64 = 1e4;

impl Variant {
    /// Explicit heat, particles frozen (pressure and viscosity do not run).
    pub const HEAT_EXPLICIT: Variant = Variant { pressure: None, viscosity: None, heat: Some(HeatSolver::Explicit), heat_step: None, operator: None, moving: false };
    /// Implicit heat at dt = 0.5 spacing²/α: 1.6 times the measured explicit stability edge
    /// (0.307 spacing²/α with the Wendland kernel) and 3.7 times the explicit step.
    pub const HEAT_IMPLICIT: Variant = Variant { pressure: None, viscosity: None, heat: Some(HeatSolver::Implicit), heat_step: Some(0.5), operator: None, moving: false };
    /// Explicit heat with motion on (REFERENCES.md: heat cases frozen first, then moving with a
    /// rigid J): every material at J = 1e8 and no gravity, so the reference solutions still hold
    /// while the neighbour search and reordering, DFSPH, the rigid limit and the colliders run
    /// around the heat solve; thermal.time_scale = 1e4 runs the conduction on the thermal clock
    /// (frame times scale with it).
    pub const HEAT_EXPLICIT_MOVING: Variant = Variant { moving: true, ..Variant::HEAT_EXPLICIT };
    /// Implicit heat at dt = 2 spacing²/α, 15 times the explicit step.
    pub const HEAT_IMPLICIT_LONG: Variant = Variant { pressure: None, viscosity: None, heat: Some(HeatSolver::Implicit), heat_step: Some(2.0), operator: None, moving: false };
    /// WCSPH with explicit viscosity.
    pub const WCSPH_EXPLICIT: Variant =
        Variant { pressure: Some(PressureSolver::Wcsph), viscosity: Some(ViscositySolver::Explicit), heat: None, heat_step: None, operator: None, moving: false };
    /// WCSPH with implicit viscosity.
    pub const WCSPH_IMPLICIT: Variant =
        Variant { pressure: Some(PressureSolver::Wcsph), viscosity: Some(ViscositySolver::Implicit), heat: None, heat_step: None, operator: None, moving: false };
    /// DFSPH with explicit viscosity.
    pub const DFSPH_EXPLICIT: Variant =
        Variant { pressure: Some(PressureSolver::Dfsph), viscosity: Some(ViscositySolver::Explicit), heat: None, heat_step: None, operator: None, moving: false };
    /// DFSPH with implicit viscosity.
    pub const DFSPH_IMPLICIT: Variant =
        Variant { pressure: Some(PressureSolver::Dfsph), viscosity: Some(ViscositySolver::Implicit), heat: None, heat_step: None, operator: None, moving: false };
    /// DFSPH with explicit viscosity on the Weiler operator (for comparison with the default).
    pub const DFSPH_EXPLICIT_WEILER: Variant = Variant { operator: Some(ViscousOperator::Weiler), ..Variant::DFSPH_EXPLICIT };
    /// DFSPH with implicit viscosity on the Weiler operator.
    pub const DFSPH_IMPLICIT_WEILER: Variant = Variant { operator: Some(ViscousOperator::Weiler), ..Variant::DFSPH_IMPLICIT };
    /// No solver choice matters (the rheology evaluated on an imposed flow), or the scene's
    /// defaults (the stress cases).
    pub const NONE: Variant = Variant { pressure: None, viscosity: None, heat: None, heat_step: None, operator: None, moving: false };

    /// Writes the overrides into a scene.
    pub fn apply(&self, scene: &mut Scene) {
        if let Some(pressure) = self.pressure {
            scene.solver.pressure = pressure;
        }
        if let Some(viscosity) = self.viscosity {
            scene.solver.viscosity = viscosity;
        }
        if let Some(heat) = self.heat {
            scene.solver.heat = heat;
        }
        if let Some(operator) = self.operator {
            scene.solver.viscous_operator = operator;
        }
        if self.moving {
            scene.solver.motion = true;
            for material in &mut scene.materials {
                (material.jump_solid, material.jump_liquid) = (Some(MOVING_JUMP), Some(MOVING_JUMP));
            }
            let mut thermal = scene.thermal_or_default();
            thermal.time_scale = MOVING_TIME_SCALE;
            scene.thermal = Some(thermal);
            scene.scene.fps *= MOVING_TIME_SCALE;
            // Most of these bodies have no floor: under gravity they would fall away from the
            // reference solution's fixed frame.
            scene.scene.gravity = [0.0; 3];
        }
        if let Some(factor) = self.heat_step {
            let spacing = scene.scene.particle_spacing;
            scene.solver.max_dt = factor * spacing * spacing / cases::TEST_DIFFUSIVITY;
        }
    }

    /// A short label for tables and plot legends, e.g. `wcsph visc-implicit`.
    pub fn label(&self) -> String {
        let mut parts = Vec::new();
        if let Some(p) = self.pressure {
            parts.push(match p {
                PressureSolver::Wcsph => "wcsph".to_owned(),
                PressureSolver::Dfsph => "dfsph".to_owned(),
            });
        }
        if let Some(v) = self.viscosity {
            parts.push(
                match v {
                    ViscositySolver::Explicit => "visc-explicit",
                    ViscositySolver::Implicit => "visc-implicit",
                    ViscositySolver::Auto => "visc-auto",
                    ViscositySolver::Off => "visc-off",
                }
                .to_owned(),
            );
        }
        if let Some(h) = self.heat {
            parts.push(
                match h {
                    HeatSolver::Explicit => "heat-explicit",
                    HeatSolver::Implicit => "heat-implicit",
                    HeatSolver::Auto => "heat-auto",
                    HeatSolver::Off => "heat-off",
                }
                .to_owned(),
            );
        }
        if let Some(factor) = self.heat_step {
            parts.push(format!("dt={factor}h²/α"));
        }
        if let Some(operator) = self.operator {
            parts.push(
                match operator {
                    ViscousOperator::Strain => "strain",
                    ViscousOperator::Weiler => "weiler",
                }
                .to_owned(),
            );
        }
        if self.moving {
            parts.push("moving".to_owned());
        }
        if parts.is_empty() { "rheology".to_owned() } else { parts.join(" ") }
    }
}

/// E2 and Einf of a comparison (see the module doc).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ErrorNorms {
    /// sqrt(mean((u − u_ref)²)) / max|u_ref|.
    pub e2: f64,
    /// max|u − u_ref| / max|u_ref|.
    pub einf: f64,
}

impl ErrorNorms {
    /// The norms of `(u, u_ref)` pairs. An empty comparison or a zero reference gives NaN, so
    /// that it can never pass a bound.
    pub fn of(pairs: impl IntoIterator<Item = (f64, f64)>) -> Self {
        let (mut squared, mut worst, mut scale, mut count) = (0.0f64, 0.0f64, 0.0f64, 0usize);
        for (value, reference) in pairs {
            let difference = value - reference;
            squared += difference * difference;
            worst = worst.max(difference.abs());
            scale = scale.max(reference.abs());
            count += 1;
        }
        if count == 0 || scale == 0.0 {
            return Self { e2: f64::NAN, einf: f64::NAN };
        }
        Self { e2: (squared / count as f64).sqrt() / scale, einf: worst / scale }
    }

    /// The larger of two norms, component by component (several comparison times).
    pub fn max(self, other: Self) -> Self {
        Self { e2: self.e2.max(other.e2), einf: self.einf.max(other.einf) }
    }

    /// A measured quantity that is itself the error (a drift, an overshoot).
    pub fn scalar(value: f64) -> Self {
        Self { e2: value, einf: value }
    }
}

/// A named number a case measured beside its error, with the value it should have if known.
#[derive(Debug, Clone, PartialEq)]
pub struct Metric {
    /// What it is, with its unit or "(ratio)".
    pub name: String,
    /// Measured value.
    pub value: f64,
    /// The exact or published value, where there is one.
    pub reference: Option<f64>,
}

impl Metric {
    /// A metric with a reference value.
    pub fn against(name: impl Into<String>, value: f64, reference: f64) -> Self {
        Self { name: name.into(), value, reference: Some(reference) }
    }

    /// A metric without a reference value.
    pub fn measured(name: impl Into<String>, value: f64) -> Self {
        Self { name: name.into(), value, reference: None }
    }
}

/// The outcome of one case at one resolution for one series.
#[derive(Debug, Clone, PartialEq)]
pub struct CaseResult {
    /// The case's name (`h2-cube`, ..., or a stress case's name).
    pub case: &'static str,
    /// The series: the solver variant's label, plus a parameter where the case sweeps one.
    pub series: String,
    /// Resolution level, 0 = coarsest.
    pub level: usize,
    /// Simulated particles.
    pub particles: usize,
    /// Particle spacing, m.
    pub particle_spacing: f64,
    /// Steps taken.
    pub substeps: u64,
    /// Conjugate-gradient iterations of the implicit viscosity and heat solves, summed.
    pub cg_iterations: u64,
    /// Wall time of the stepping (setup and measurement excluded), s.
    pub wall_seconds: f64,
    /// The error against the reference.
    pub error: ErrorNorms,
    /// The bound E2 must stay under (stated with the case), so the report can say pass or fail.
    pub bound: f64,
    /// Other measured numbers.
    pub metrics: Vec<Metric>,
    /// Why the run stopped early, if the solver failed (a stress case that exposed a bug).
    pub failure: Option<String>,
}

impl CaseResult {
    /// Whether the run finished and E2 is inside its bound (NaN never is).
    pub fn passes(&self) -> bool {
        self.failure.is_none() && self.error.e2 <= self.bound
    }
}

/// Which cases and resolutions to run.
#[derive(Debug, Clone, Default)]
pub struct SuiteOptions {
    /// Only these reference cases (empty: all).
    pub cases: Vec<Case>,
    /// Only the coarsest resolution of each case (what the tests run).
    pub quick: bool,
}

/// Runs the reference cases: every variant at every resolution (or the coarsest with
/// `quick`), calling `progress` after each result.
pub fn run_suite(options: &SuiteOptions, progress: &mut dyn FnMut(&CaseResult)) -> Result<Vec<CaseResult>, ValidateError> {
    let cases: Vec<Case> = if options.cases.is_empty() { Case::ALL.to_vec() } else { options.cases.clone() };
    let mut results = Vec::new();
    for case in cases {
        let levels = if options.quick { 1 } else { case.spacings().len() };
        for variant in case.variants() {
            for level in 0..levels {
                for result in case.run(variant, level)? {
                    progress(&result);
                    results.push(result);
                }
            }
        }
    }
    Ok(results)
}

/// Runs the stress cases (`quick`: their tiny size), calling `progress` after each result.
pub fn run_stress(quick: bool, progress: &mut dyn FnMut(&CaseResult)) -> Result<Vec<CaseResult>, ValidateError> {
    let mut results = Vec::new();
    for case in StressCase::ALL {
        for result in case.run(quick)? {
            progress(&result);
            results.push(result);
        }
    }
    Ok(results)
}

/// Observed order p = log(E2_coarse/E2_fine)/log(dx_coarse/dx_fine) of `result` against the
/// next coarser level of the same case and series in `results`, if there is one.
pub fn observed_order(results: &[CaseResult], result: &CaseResult) -> Option<f64> {
    let coarser = results.iter().find(|r| r.case == result.case && r.series == result.series && r.level + 1 == result.level)?;
    let order = (coarser.error.e2 / result.error.e2).ln() / (coarser.particle_spacing / result.particle_spacing).ln();
    order.is_finite().then_some(order)
}

/// Parses a case's scene text.
pub(crate) fn parse_scene(case: &'static str, text: &str) -> Result<Scene, ValidateError> {
    crate::scene::from_toml_str(text, SceneSource::default()).map_err(|error| ValidateError::Scene { case, error })
}

/// A simulation being driven by a case, with the cost it has run up.
pub(crate) struct Runner {
    pub case: &'static str,
    pub sim: Simulation,
    pub substeps: u64,
    pub cg_iterations: u64,
    pub wall_seconds: f64,
}

impl Runner {
    /// Sets up `scene` with `variant` applied.
    pub fn new(case: &'static str, mut scene: Scene, variant: Variant) -> Result<Self, ValidateError> {
        variant.apply(&mut scene);
        let sim = Simulation::new(&scene).map_err(|error| ValidateError::Sim { case, error })?;
        Ok(Self { case, sim, substeps: 0, cg_iterations: 0, wall_seconds: 0.0 })
    }

    /// Advances one frame.
    pub fn frame(&mut self) -> Result<(), ValidateError> {
        self.frame_with(&mut |_| Ok(()))
    }

    /// Advances one frame, calling `after_step` after every step.
    pub fn frame_with(
        &mut self,
        after_step: &mut (dyn FnMut(&mut Simulation) -> Result<(), SimError> + Send),
    ) -> Result<(), ValidateError> {
        let started = Instant::now();
        let stats = self.sim.advance_frame_with(after_step).map_err(|error| ValidateError::Sim { case: self.case, error })?;
        self.substeps += u64::from(stats.substeps);
        self.cg_iterations += u64::from(stats.cg_iterations) + u64::from(stats.heat_iterations);
        self.wall_seconds += started.elapsed().as_secs_f64();
        Ok(())
    }

    /// One step of at most `remaining` seconds (outside a frame: for cases that count steps).
    pub fn step(&mut self, remaining: f64) -> Result<(), ValidateError> {
        let started = Instant::now();
        self.sim.step(remaining).map_err(|error| ValidateError::Sim { case: self.case, error })?;
        self.substeps += 1;
        self.wall_seconds += started.elapsed().as_secs_f64();
        Ok(())
    }

    /// The result of this run.
    pub fn result(&self, series: String, level: usize, particle_spacing: f64, error: ErrorNorms, bound: f64, metrics: Vec<Metric>) -> CaseResult {
        CaseResult {
            case: self.case,
            series,
            level,
            particles: self.sim.particles().len(),
            particle_spacing,
            substeps: self.substeps,
            cg_iterations: self.cg_iterations,
            wall_seconds: self.wall_seconds,
            error,
            bound,
            metrics,
            failure: None,
        }
    }
}
