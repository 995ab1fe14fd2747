//! Materials as the solver uses them: resolved properties, flow curve, rest density and the
//! mass of one lattice particle.

use crate::scene::JumpInterpolation;
use crate::scene::presets::MaterialProperties;

use super::rheology::{self, Gnf};

/// One material, resolved.
#[derive(Debug, Clone)]
pub struct Material {
    /// Name from the scene.
    pub name: String,
    /// All properties, SI units.
    pub properties: MaterialProperties,
    /// J(T) interpolation.
    pub jump_interpolation: JumpInterpolation,
    /// Flow curve.
    pub gnf: Gnf,
    /// Rest density, kg/m³.
    pub rest_density: f32,
    /// Mass of one particle sampled at the lattice spacing: ρ0 / Σ W over the lattice, so that a
    /// freshly sampled interior is exactly at rest density, kg.
    pub particle_mass: f32,
}

impl Material {
    /// Dynamic viscosity at `strain_rate` (1/s) and `temperature` (°C), Pa·s.
    #[inline]
    pub fn viscosity(&self, strain_rate: f64, temperature: f64) -> f64 {
        let jump = rheology::jump_number(&self.properties, self.jump_interpolation, temperature);
        self.gnf.viscosity(strain_rate, jump)
    }

    /// Apparent specific heat at `temperature`: c plus the latent heat spread evenly over the
    /// melting range, J/(kg·K).
    #[inline]
    pub fn apparent_specific_heat(&self, temperature: f64) -> f64 {
        let p = &self.properties;
        if p.latent_heat > 0.0 && temperature > p.solid_temperature && temperature < p.liquid_temperature {
            p.specific_heat + p.latent_heat / (p.liquid_temperature - p.solid_temperature)
        } else {
            p.specific_heat
        }
    }

    /// Thermal energy per kilogram relative to 0 °C, including the latent heat absorbed so far,
    /// J/kg.
    pub fn specific_enthalpy(&self, temperature: f64) -> f64 {
        let p = &self.properties;
        p.specific_heat * temperature + p.latent_heat * rheology::melt_fraction(p, temperature)
    }

    /// Melt fraction u ∈ [0, 1] at `temperature`.
    #[inline]
    pub fn melt_fraction(&self, temperature: f64) -> f64 {
        rheology::melt_fraction(&self.properties, temperature)
    }
}
