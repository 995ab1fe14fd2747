//! Physical checks on a parsed scene: every error names the file, the table and the field.

use std::collections::HashSet;

use super::{PrimitiveSpec, Scene, SceneError, TemperatureSpec, ViscositySolver};

/// Most worker threads a scene may ask for: beyond it the number is a mistake, and starting that many
/// threads would itself take the machine down before failing.
const MAX_THREADS: usize = 4096;

/// Collects the location of a problem and builds the error.
struct Checker<'a> {
    file: &'a str,
}

impl Checker<'_> {
    fn fail(&self, table: &str, field: &str, message: impl Into<String>) -> SceneError {
        SceneError::Invalid {
            file: self.file.to_owned(),
            table: table.to_owned(),
            field: field.to_owned(),
            message: message.into(),
        }
    }

    fn finite(&self, table: &str, field: &str, value: f64) -> Result<(), SceneError> {
        if value.is_finite() { Ok(()) } else { Err(self.fail(table, field, format!("must be a finite number, got {value}"))) }
    }

    fn positive(&self, table: &str, field: &str, value: f64) -> Result<(), SceneError> {
        self.finite(table, field, value)?;
        if value > 0.0 { Ok(()) } else { Err(self.fail(table, field, format!("must be greater than 0, got {value}"))) }
    }

    fn non_negative(&self, table: &str, field: &str, value: f64) -> Result<(), SceneError> {
        self.finite(table, field, value)?;
        if value >= 0.0 { Ok(()) } else { Err(self.fail(table, field, format!("must be 0 or more, got {value}"))) }
    }

    fn finite3(&self, table: &str, field: &str, value: [f64; 3]) -> Result<(), SceneError> {
        value.iter().try_for_each(|&v| self.finite(table, field, v))
    }

    fn primitive(&self, table: &str, primitive: &PrimitiveSpec) -> Result<(), SceneError> {
        match primitive {
            PrimitiveSpec::Box { min, max } => {
                self.finite3(table, "box.min", *min)?;
                self.finite3(table, "box.max", *max)?;
                if (0..3).any(|k| max[k] <= min[k]) {
                    return Err(self.fail(table, "box.max", format!("must exceed box.min {min:?} on every axis, got {max:?}")));
                }
            }
            PrimitiveSpec::Sphere { center, radius } => {
                self.finite3(table, "sphere.center", *center)?;
                self.positive(table, "sphere.radius", *radius)?;
            }
            PrimitiveSpec::Cylinder { base, radius, height, .. } => {
                self.finite3(table, "cylinder.base", *base)?;
                self.positive(table, "cylinder.radius", *radius)?;
                self.positive(table, "cylinder.height", *height)?;
            }
        }
        Ok(())
    }
}

impl Scene {
    /// Checks every value for physical sense; the first problem is returned.
    pub fn validate(&self) -> Result<(), SceneError> {
        let file = self.source.display_name();
        let check = Checker { file: &file };
        let s = &self.scene;
        check.positive("[scene]", "fps", s.fps)?;
        if s.frames == 0 {
            return Err(check.fail("[scene]", "frames", "must be at least 1"));
        }
        check.finite3("[scene]", "gravity", s.gravity)?;
        check.positive("[scene]", "particle_spacing", s.particle_spacing)?;
        if let Some(domain) = &self.domain {
            domain.validate(&file, s.particle_spacing)?;
        }

        let solver = &self.solver;
        check.positive("[solver]", "cfl", solver.cfl)?;
        if solver.cfl > 1.0 {
            return Err(check.fail("[solver]", "cfl", format!("must be at most 1 for a stable step, got {}", solver.cfl)));
        }
        check.positive("[solver]", "max_dt", solver.max_dt)?;
        check.positive("[solver]", "viscosity_tolerance", solver.viscosity_tolerance)?;
        if solver.viscosity_max_iterations == 0 {
            return Err(check.fail("[solver]", "viscosity_max_iterations", "must be at least 1"));
        }
        if solver.viscosity == ViscositySolver::Off
            && let Some(material) = self.materials.iter().find(|m| !m.resolve().is_newtonian())
        {
            let message = format!("\"off\" leaves out the viscosity, but material {:?} is not Newtonian: its flow is its viscosity", material.name);
            return Err(check.fail("[solver]", "viscosity", message));
        }
        if let Some(c) = solver.sound_speed {
            check.positive("[solver]", "sound_speed", c)?;
        }
        check.positive("[solver]", "density_tolerance", solver.density_tolerance)?;
        check.positive("[solver]", "divergence_tolerance", solver.divergence_tolerance)?;
        if solver.pressure_max_iterations == 0 {
            return Err(check.fail("[solver]", "pressure_max_iterations", "must be at least 1"));
        }
        check.non_negative("[solver]", "rigid_creep_fraction", solver.rigid_creep_fraction)?;
        if solver.threads > MAX_THREADS {
            return Err(check.fail("[solver]", "threads", format!("at most {MAX_THREADS} (0 uses every core), got {}", solver.threads)));
        }

        let mut names = HashSet::new();
        for (i, spec) in self.materials.iter().enumerate() {
            let table = format!("[[material]] #{} ({:?})", i + 1, spec.name);
            if spec.name.trim().is_empty() {
                return Err(check.fail(&table, "name", "is required"));
            }
            if !names.insert(spec.name.as_str()) {
                return Err(check.fail(&table, "name", format!("{:?} is defined twice", spec.name)));
            }
            let m = spec.resolve();
            check.positive(&table, "density", m.density)?;
            check.non_negative(&table, "yield_stress", m.yield_stress)?;
            check.positive(&table, "consistency", m.consistency)?;
            check.positive(&table, "power_index", m.power_index)?;
            check.non_negative(&table, "jump_solid", m.jump_solid)?;
            check.non_negative(&table, "jump_liquid", m.jump_liquid)?;
            check.finite(&table, "solid_temperature", m.solid_temperature)?;
            check.finite(&table, "liquid_temperature", m.liquid_temperature)?;
            if m.liquid_temperature <= m.solid_temperature {
                return Err(check.fail(
                    &table,
                    "liquid_temperature",
                    format!("must be greater than solid_temperature ({}), got {}", m.solid_temperature, m.liquid_temperature),
                ));
            }
            check.non_negative(&table, "conductivity", m.conductivity)?;
            check.positive(&table, "specific_heat", m.specific_heat)?;
            check.non_negative(&table, "latent_heat", m.latent_heat)?;
        }

        if self.objects.is_empty() {
            return Err(check.fail("[[object]]", "name", "the scene has no objects: add at least one [[object]]"));
        }
        let mut object_names = HashSet::new();
        for (i, object) in self.objects.iter().enumerate() {
            let table = format!("[[object]] #{} ({:?})", i + 1, object.name);
            if object.name.trim().is_empty() {
                return Err(check.fail(&table, "name", "is required"));
            }
            if !object_names.insert(object.name.as_str()) {
                return Err(check.fail(&table, "name", format!("{:?} is used by two objects", object.name)));
            }
            match (&object.mesh, &object.primitive) {
                (None, None) => return Err(check.fail(&table, "mesh", "give either `mesh` or `primitive`")),
                (Some(_), Some(_)) => return Err(check.fail(&table, "primitive", "give `mesh` or `primitive`, not both")),
                (None, Some(p)) => check.primitive(&table, p)?,
                (Some(_), None) => {}
            }
            if object.material.is_empty() {
                return Err(check.fail(&table, "material", "is required"));
            }
            if self.material_index(&object.material).is_none() {
                let known: Vec<&str> = self.materials.iter().map(|m| m.name.as_str()).collect();
                return Err(check.fail(
                    &table,
                    "material",
                    format!("no [[material]] is named {:?} (defined: {known:?})", object.material),
                ));
            }
            if let Some(size) = object.fit_size {
                check.positive(&table, "fit_size", size)?;
            }
            check.finite3(&table, "translate", object.translate)?;
            check.finite3(&table, "rotate_deg", object.rotate_deg)?;
            check.finite3(&table, "velocity", object.velocity)?;
            match &object.temperature {
                Some(TemperatureSpec::Uniform(t)) => check.finite(&table, "temperature.uniform", *t)?,
                Some(TemperatureSpec::Gradient { from, to, .. }) => {
                    check.finite(&table, "temperature.gradient.from", *from)?;
                    check.finite(&table, "temperature.gradient.to", *to)?;
                }
                Some(TemperatureSpec::Vertex(true)) if object.mesh.is_none() => {
                    return Err(check.fail(&table, "temperature.vertex", "per-vertex temperatures need a `mesh`"));
                }
                Some(TemperatureSpec::Vertex(false)) => {
                    return Err(check.fail(&table, "temperature.vertex", "`vertex = false` means nothing: omit `temperature` or give a value"));
                }
                _ => {}
            }
        }

        for (i, collider) in self.colliders.iter().enumerate() {
            let table = format!("[[collider]] #{}", i + 1);
            let kinds = [collider.ground.is_some(), collider.box_walls.is_some(), collider.mesh.is_some()];
            if kinds.iter().filter(|&&k| k).count() != 1 {
                return Err(check.fail(&table, "ground", "give exactly one of `ground`, `box` and `mesh`"));
            }
            if let Some(ground) = &collider.ground {
                check.finite(&table, "ground.height", ground.height)?;
            }
            if let Some(walls) = &collider.box_walls {
                check.primitive(&table, &PrimitiveSpec::Box { min: walls.min, max: walls.max })?;
            }
            check.non_negative(&table, "friction", collider.friction)?;
            if collider.friction > 1.0 {
                return Err(check.fail(&table, "friction", format!("must be in [0, 1] (1 = no slip), got {}", collider.friction)));
            }
            if let Some(t) = collider.temperature {
                check.finite(&table, "temperature", t)?;
            }
        }

        if let Some(thermal) = &self.thermal {
            check.finite("[thermal]", "ambient", thermal.ambient)?;
            check.non_negative("[thermal]", "surface_transfer", thermal.surface_transfer)?;
            check.positive("[thermal]", "time_scale", thermal.time_scale)?;
            for (i, source) in thermal.sources.iter().enumerate() {
                let table = format!("[[thermal.source]] #{}", i + 1);
                check.primitive(&table, &source.region)?;
                check.finite(&table, "power_density", source.power_density)?;
            }
        }

        let output = &self.output;
        if output.usd.trim().is_empty() {
            return Err(check.fail("[output]", "usd", "needs a file name"));
        }
        if crate::usd::Encoding::for_file_name(&output.usd).is_none() || output.usd.starts_with('.') {
            return Err(check.fail("[output]", "usd", format!("needs a .usd or .usdc (crate) or .usda (text) file name, got {:?}", output.usd)));
        }
        if output.checkpoint_every == Some(0) {
            return Err(check.fail("[output]", "checkpoint_every", "must be at least 1 frame (leave it out for no checkpoints)"));
        }
        #[cfg(not(feature = "openvdb"))]
        {
            if output.vdb.is_some() {
                return Err(check.fail("[output]", "vdb", "OpenVDB level sets are not available in this build"));
            }
            if output.mesh.is_some() {
                return Err(check.fail("[output]", "mesh", "surface meshes need OpenVDB, which is not available in this build"));
            }
        }
        #[cfg(feature = "openvdb")]
        check.surface_outputs(output, self.scene.particle_spacing)?;
        Ok(())
    }
}

#[cfg(feature = "openvdb")]
impl super::OutputSettings {
    /// Checks `vdb` and `mesh` on their own, as `viscomelt surface` takes them (from a scene or from
    /// flags) for a cache of `particle_spacing`; errors name `file`.
    pub fn validate_surface_outputs(&self, particle_spacing: f64, file: &str) -> Result<(), SceneError> {
        Checker { file }.surface_outputs(self, particle_spacing)
    }
}

#[cfg(feature = "openvdb")]
impl Checker<'_> {
    /// `[output] vdb` and `[output] mesh`.
    fn surface_outputs(&self, output: &super::OutputSettings, particle_spacing: f64) -> Result<(), SceneError> {
        let spec = output.vdb.clone().unwrap_or_default();
        let table = "[output] vdb";
        if output.vdb.is_some() {
            let pattern = &spec.pattern;
            let runs = pattern.split(|c| c != '#').filter(|run| !run.is_empty()).count();
            if runs != 1 {
                return Err(self.fail(table, "pattern", format!("needs exactly one run of `#` for the frame number, got {pattern:?}")));
            }
            if !pattern.ends_with(".vdb") {
                return Err(self.fail(table, "pattern", format!("must end in .vdb, got {pattern:?}")));
            }
            let path = std::path::Path::new(pattern);
            if path.is_absolute() || path.components().any(|c| matches!(c, std::path::Component::ParentDir)) || pattern.contains('@') {
                return Err(self.fail(table, "pattern", format!("must be a relative path inside [output] dir without `..` or `@`, got {pattern:?}")));
            }
        }
        let voxel_size = spec.voxel_size.unwrap_or(0.5 * particle_spacing);
        if let Some(v) = spec.voxel_size {
            self.positive(table, "voxel_size", v)?;
            if v < particle_spacing / 20.0 {
                return Err(self.fail(table, "voxel_size", format!("{v} m is under 1/20 of the particle spacing {particle_spacing} m: the band would need thousands of voxels per particle")));
            }
        }
        let radius = spec.particle_radius.unwrap_or(particle_spacing);
        if let Some(r) = spec.particle_radius {
            self.positive(table, "particle_radius", r)?;
        }
        // A sphere under 1.5 voxels covers a handful of voxels or none: the zero crossing would follow
        // the voxels rather than the particles.
        if radius < 1.5 * voxel_size {
            return Err(self.fail(table, "particle_radius", format!("{radius} m is under 1.5 voxels ({} m at voxel_size {voxel_size} m); the grid cannot resolve spheres that small", 1.5 * voxel_size)));
        }
        if !(1..=8).contains(&spec.filter_width) {
            return Err(self.fail(table, "filter_width", format!("must be 1 to 8 voxels, got {}", spec.filter_width)));
        }
        if spec.smoothing > 100 {
            return Err(self.fail(table, "smoothing", format!("at most 100 passes, got {}", spec.smoothing)));
        }
        if let Some(mesh) = &output.mesh {
            let stem = |name: &str| name.rsplit_once('.').map_or(name.to_owned(), |(stem, _)| stem.to_owned());
            if crate::usd::Encoding::for_file_name(&mesh.file).is_none() || mesh.file.starts_with('.') || mesh.file.contains(['/', '\\', '@']) {
                return Err(self.fail("[output]", "mesh", format!("needs a .usd, .usdc or .usda file name inside [output] dir, got {:?}", mesh.file)));
            }
            if stem(&mesh.file) == stem(&output.usd) {
                return Err(self.fail("[output]", "mesh", format!("{:?} has the point cache's name ([output] usd = {:?}): their clips would share a folder", mesh.file, output.usd)));
            }
            self.finite("[output] mesh", "adaptivity", mesh.adaptivity)?;
            if !(0.0..=1.0).contains(&mesh.adaptivity) {
                return Err(self.fail("[output] mesh", "adaptivity", format!("must be in [0, 1], got {}", mesh.adaptivity)));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use crate::scene::{SceneSource, from_toml_str};

    fn error_of(extra: &str) -> String {
        let text = format!(
            "[scene]\nparticle_spacing = 0.01\nframes = 2\n[[material]]\nname = \"wax\"\n{extra}\n[[object]]\nname = \"b\"\nmaterial = \"wax\"\nprimitive = {{ box = {{ min = [0,0,0], max = [0.1,0.1,0.1] }} }}\n"
        );
        match from_toml_str(&text, SceneSource { file: Some("melt.toml".into()) }) {
            Ok(_) => String::new(),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn accepts_a_minimal_scene() {
        assert_eq!(error_of(""), "");
    }

    #[test]
    fn rejects_non_finite_and_zero_solver_controls() {
        for (extra, field) in [
            ("[solver]\ndensity_tolerance = nan", "density_tolerance"),
            ("[solver]\ndivergence_tolerance = -inf", "divergence_tolerance"),
            ("[solver]\npressure_max_iterations = 0", "pressure_max_iterations"),
            ("[solver]\nrigid_creep_fraction = nan", "rigid_creep_fraction"),
            ("[solver]\nthreads = 100000", "threads"),
        ] {
            let e = error_of(extra);
            assert!(e.starts_with(&format!("melt.toml: [solver] field `{field}`")), "{extra}: {e}");
        }
    }

    #[test]
    fn rejects_unphysical_materials_naming_file_table_and_field() {
        let e = error_of("density = -1.0");
        assert!(e.starts_with("melt.toml: [[material]] #1 (\"wax\") field `density`"), "{e}");
        let e = error_of("liquid_temperature = 40.0");
        assert!(e.contains("field `liquid_temperature`: must be greater than solid_temperature (45)"), "{e}");
        let e = error_of("jump_solid = -3.0");
        assert!(e.contains("field `jump_solid`"), "{e}");
    }
}
