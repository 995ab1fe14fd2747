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

    /// The temperature after `heat` J/kg enters a particle at `temperature`: the T′ with
    /// h(T′) = h(T) + heat for the [`Material::specific_enthalpy`] h, which is linear in three pieces
    /// (solid, melting range, liquid). A step that stays within one piece is T + heat / c(T), as
    /// with the apparent specific heat; one that crosses the solidus or the liquidus pays (or gets
    /// back) exactly the latent heat of the part of the range it crosses, so heat is conserved.
    pub fn temperature_after(&self, temperature: f64, heat: f64) -> f64 {
        let p = &self.properties;
        let linear = temperature + heat / self.apparent_specific_heat(temperature);
        let piece = |t: f64| (t > p.solid_temperature) as u8 + (t >= p.liquid_temperature) as u8;
        if p.latent_heat <= 0.0 || piece(linear) == piece(temperature) {
            return linear;
        }
        let enthalpy = self.specific_enthalpy(temperature) + heat;
        let (solidus, liquidus) = (self.specific_enthalpy(p.solid_temperature), self.specific_enthalpy(p.liquid_temperature));
        if enthalpy <= solidus {
            p.solid_temperature - (solidus - enthalpy) / p.specific_heat
        } else if enthalpy >= liquidus {
            p.liquid_temperature + (enthalpy - liquidus) / p.specific_heat
        } else {
            p.solid_temperature + (enthalpy - solidus) / self.apparent_specific_heat(0.5 * (p.solid_temperature + p.liquid_temperature))
        }
    }

    /// Melt fraction u ∈ [0, 1] at `temperature`.
    #[inline]
    pub fn melt_fraction(&self, temperature: f64) -> f64 {
        rheology::melt_fraction(&self.properties, temperature)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wax() -> Material {
        let properties = crate::scene::presets::DEFAULT;
        Material { name: "wax".into(), properties, jump_interpolation: JumpInterpolation::Linear, gnf: Gnf::of(&properties), rest_density: 900.0, particle_mass: 1.0 }
    }

    #[test]
    fn heat_across_the_melting_range_pays_the_latent_heat() {
        let wax = wax();
        let p = wax.properties;
        // Into the range, over all of it, from inside it out, cooling across it, and within a phase.
        for (start, heat) in [(40.0, 3e4), (40.0, 3e5), (50.0, 5e5), (70.0, -4e5), (55.0, -3e4), (40.0, 100.0), (65.0, -100.0)] {
            let end = wax.temperature_after(start, heat);
            let gained = wax.specific_enthalpy(end) - wax.specific_enthalpy(start);
            assert!((gained - heat).abs() <= 1e-9 * heat.abs(), "{start} °C + {heat} J/kg: {end} °C gained {gained} J/kg");
        }
        assert!(wax.temperature_after(40.0, 3e5) > p.liquid_temperature, "enough heat melts it through");
        // Within one phase it is the apparent-heat update itself, to the bit.
        assert_eq!(wax.temperature_after(30.0, 100.0), 30.0 + 100.0 / p.specific_heat);
        let inside = wax.apparent_specific_heat(50.0);
        assert_eq!(wax.temperature_after(50.0, 100.0), 50.0 + 100.0 / inside);
    }
}
